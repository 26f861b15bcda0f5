"""The boat-model contract: one hull type, stepped once per tick over the fleet's arrays.

As in ArduPilot's SITL (`libraries/SITL/SIM_Aircraft.cpp`: one `update(input)` per model over
a base that owns the state), `FleetDynamics` holds every boat's state in shared arrays (NED,
SI units) and each model steps the boats it was given (`rows`) from the controllers' demand,
keeping only its actuators' own state (thruster lags):

- `demand.throttle` (-1..1, + ahead), `demand.yaw_rate_rps` (+ clockwise seen from above);
- the model turns that into its actuators (`outputs`: ArduPilot's servo functions, normalised
  -1..1: 26 steering and 70 throttle for a rudder boat, 73/74 throttle left/right for a skid
  boat) and integrates surge speed, yaw rate, heading and position over `dt_s`.

Its parameters are the `SIM_HULL_*` values of `HullParams`, set per boat (`set_param`), and it
tells the controllers what they need to know of it: the speed full throttle settles at and the
astern thrust ratio (feed-forward), so nothing above re-derives the hull's constants.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from autopilot_sim.hull import HullParams
from autopilot_sim.servo import ServoFunction
from bridge.jit import kernel, wrap_pi

#: ArduPilot SERVOn_FUNCTION values a boat model drives.
GROUND_STEERING = int(ServoFunction.GROUND_STEERING)
THROTTLE = int(ServoFunction.THROTTLE)
THROTTLE_LEFT = int(ServoFunction.THROTTLE_LEFT)
THROTTLE_RIGHT = int(ServoFunction.THROTTLE_RIGHT)

#: SIM_* parameter -> HullParams field, with the bounds a set is clamped to.
SIM_PARAMS: dict[str, tuple[str, float, float]] = {
    "SIM_HULL_SPD_MAX": ("max_speed_mps", 0.1, 30.0),
    "SIM_HULL_ACCEL": ("thrust_accel_mps2", 0.01, 20.0),
    "SIM_HULL_THR_TC": ("throttle_tau_s", 0.01, 10.0),
    "SIM_HULL_REV": ("reverse_thrust_ratio", 0.0, 1.0),
    "SIM_HULL_TRN_MAX": ("max_turn_rate_dps", 1.0, 360.0),
    "SIM_HULL_YAW_TC": ("yaw_tau_s", 0.01, 10.0),
    "SIM_HULL_RADIUS": ("min_turn_radius_m", 0.01, 500.0),
    "SIM_WIND_DRIFT": ("wind_drift_ratio", 0.0, 1.0),
}


@dataclass
class Demand:
    """What the controllers ask of every hull this tick (arrays over the whole fleet)."""

    throttle: np.ndarray
    yaw_rate_rps: np.ndarray


class HullState:
    """Every boat's state, arrays of length N (index = boat index), NED frame, SI units:
    position `north_m`/`east_m`, `yaw_rad` (from north, clockwise), water-relative surge speed
    `surge_mps`, `yaw_rate_rps`, the lagged `throttle` (-1..1) and the velocity over ground
    `vn_mps`/`ve_mps`."""

    north_m: np.ndarray
    east_m: np.ndarray
    yaw_rad: np.ndarray
    surge_mps: np.ndarray
    yaw_rate_rps: np.ndarray
    throttle: np.ndarray
    vn_mps: np.ndarray
    ve_mps: np.ndarray


class BoatModel(ABC):
    """One hull type for the fleet's boats at `rows` (an index array), their HullParams in
    the same order."""

    #: The name a scenario selects it by (`fleet.boats[i].model`).
    name: ClassVar[str]
    #: The servo functions this model drives, in SERVO1.. order of ArduPilot's frame defaults.
    servo_functions: ClassVar[tuple[int, ...]]
    #: ArduPilot parameters whose defaults this frame changes (its `.parm` file's values).
    param_defaults: ClassVar[dict[str, float]] = {}

    def __init__(self, rows: np.ndarray, hulls: list[HullParams]) -> None:
        #: The fleet rows of this model's boats, in its order.
        self.rows = np.asarray(rows, dtype=np.int64)
        f = lambda name: np.array([getattr(h, name) for h in hulls], dtype=float)  # noqa: E731
        self.max_speed_mps = f("max_speed_mps")
        self.accel_mps2 = f("thrust_accel_mps2")
        self.thr_tau_s = f("throttle_tau_s")
        self.reverse_ratio = f("reverse_thrust_ratio")
        self.max_rate_rps = np.radians(f("max_turn_rate_dps"))
        self.yaw_tau_s = f("yaw_tau_s")
        self.min_radius_m = f("min_turn_radius_m")
        self.wind_ratio = f("wind_drift_ratio")
        #: The last `drift_ne_mps`: the current and wind it was for (as floats, whatever
        #: sequence brought them), and its arrays (a set of SIM_WIND_DRIFT drops it).
        self._drift: tuple[tuple, tuple[np.ndarray, np.ndarray]] | None = None
        #: Actuator outputs of the last step, by servo function (-1..1).
        self.outputs: dict[int, np.ndarray] = {fn: np.zeros(len(hulls)) for fn in self.servo_functions}

    def set_param(self, k: int, name: str, value: float) -> None:
        """Set SIM_* parameter `name` of this model's `k`-th boat, clamped to its bounds."""
        field, lo, hi = SIM_PARAMS[name]
        v = min(max(float(value), lo), hi)
        if field == "max_turn_rate_dps":
            self.max_rate_rps[k] = math.radians(v)
            return
        attr = {"max_speed_mps": "max_speed_mps", "thrust_accel_mps2": "accel_mps2",
                "throttle_tau_s": "thr_tau_s", "reverse_thrust_ratio": "reverse_ratio",
                "yaw_tau_s": "yaw_tau_s", "min_turn_radius_m": "min_radius_m",
                "wind_drift_ratio": "wind_ratio"}[field]
        getattr(self, attr)[k] = v
        self._drift = None

    @abstractmethod
    def step(self, dt_s: float, s: HullState, demand: Demand, current_ne_mps: tuple[float, float],
             wind_ne_mps: tuple[float, float]) -> None:
        """Advance this model's boats by `dt_s` under `demand`, drifting with the water
        current and `wind_ratio` of the wind (m/s, NED)."""

    def drift_ne_mps(self, current_ne_mps: tuple[float, float],
                     wind_ne_mps: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Per boat, the water current plus `wind_ratio` of the wind (m/s, north and east):
        the same arrays tick after tick while current, wind and ratios stay (four array
        operations a tick saved)."""
        key = (float(current_ne_mps[0]), float(current_ne_mps[1]), float(wind_ne_mps[0]), float(wind_ne_mps[1]))
        if self._drift is None or self._drift[0] != key:
            self._drift = (key, (current_ne_mps[0] + self.wind_ratio * wind_ne_mps[0],
                                 current_ne_mps[1] + self.wind_ratio * wind_ne_mps[1]))
        return self._drift[1]


# ---- shared pieces of hull physics, one boat at a time inside a model's compiled step

@kernel(inline="always")
def surge_after(dt_s, u, thrust_frac, accel_mps2, reverse_ratio, max_speed_mps):
    """du/dt = a_max T - k u|u|, T the (signed) thrust fraction, astern scaled by the
    reverse ratio, k = a_max / u_max^2 (full thrust balances drag at u_max); the new surge
    speed. Drag is stepped semi-implicitly, u' = (u + a_max T dt) / (1 + k |u| dt): the same
    equation to first order in dt with the same full-throttle speed, but stable for any
    a_max / u_max (the explicit step diverges once k |u| dt > 1, e.g. SIM_HULL_ACCEL 1000
    gave NaN speeds)."""
    thrust = accel_mps2 * (thrust_frac if thrust_frac >= 0.0 else thrust_frac * reverse_ratio)
    return (u + thrust * dt_s) / (1.0 + accel_mps2 / max_speed_mps ** 2 * np.abs(u) * dt_s)


@kernel(inline="always")
def integrate_at(b, dt_s, u, rate, drift_n_mps, drift_e_mps, surge, yaw_rate, yaw, vn, ve, north, east):
    """Boat `b`'s heading, velocity over ground (surge along the heading plus drift) and
    position, written into the fleet's state arrays."""
    heading = wrap_pi(yaw[b] + rate * dt_s)
    v_n = u * np.cos(heading) + drift_n_mps
    v_e = u * np.sin(heading) + drift_e_mps
    surge[b], yaw_rate[b], yaw[b], vn[b], ve[b] = u, rate, heading, v_n, v_e
    north[b] += v_n * dt_s
    east[b] += v_e * dt_s
