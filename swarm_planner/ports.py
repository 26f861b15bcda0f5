"""What the planner needs from the outside world, as small interfaces.

A boat is a `BoatPort`: `bridge.mavlink_vehicle.MavlinkVehicle` implements it over MAVLink,
so a simulated boat and a real autopilot on TCP, UDP or serial look the same to the planner.
Target estimates come from a `TargetSource` (the tracker, or a test feeding them directly).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class BoatPort(Protocol):
    sysid: int
    north_m: float
    east_m: float
    vn_mps: float
    ve_mps: float
    heading_rad: float

    def alive(self, now_us: int) -> bool: ...

    @property
    def ready(self) -> bool: ...

    def command_velocity(self, vn_mps: float, ve_mps: float, now_us: int) -> None: ...


class TargetSource(Protocol):
    def estimates(self, now_us: int, viewer_sysid: int | None = None) -> np.ndarray:
        """Target position estimates (M, 2) m in the fleet frame, as `viewer_sysid` knows
        them (None: the central picture). Row j is target index j."""


@dataclass(frozen=True)
class BoatSpec:
    """What the planner is told about a boat: its speed limit (m/s) and sensing radius (m)."""

    sysid: int
    max_speed_mps: float
    radius_m: float
