"""The mission a boat flies in AUTO: its stored items (item 0 is home, as in ArduPilot) and
the current item. `services.mission_protocol` loads and serves it over MAVLink.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.modes import RoverMode


@dataclass(frozen=True)
class MissionItem:
    """One stored item; x/y are degrees * 1e7 for global frames."""

    seq: int
    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    autocontinue: int = 1


class Mission:
    """Stored items and the current item."""

    def __init__(self) -> None:
        self.items: list[MissionItem] = []
        self.current_seq = 0

    def clear(self) -> None:
        self.items = []
        self.current_seq = 0

    def has_navigation(self) -> bool:
        return any(it.seq > 0 and it.command in NAV_COMMANDS for it in self.items)

    def state(self, mode: int) -> int:
        if len(self.items) <= 1:
            return M.MISSION_STATE_NO_MISSION
        if self.current_seq >= len(self.items):
            return M.MISSION_STATE_COMPLETE
        # AUTO runs the mission; leaving AUTO stops it (ModeAuto::_exit): NOT_STARTED, as
        # GCS_MAVLINK::mission_state reports a stopped mission (it never reports PAUSED)
        return M.MISSION_STATE_ACTIVE if mode == RoverMode.AUTO else M.MISSION_STATE_NOT_STARTED


NAV_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                          M.MAV_CMD_NAV_LOITER_UNLIM})

