"""Hull and propulsion parameters of a boat (`SIM_HULL_*`), the named presets, and angles.

Every boat model (`autopilot_sim.boat_models`) reads its boats' `HullParams`:

- throttle (or each thruster) follows its command with a first-order lag tau_thr;
- surge speed u (m/s, water-relative, + forward): du/dt = a_max * T - k_drag * u * |u|, with
  T the thrust fraction (astern scaled by reverse_thrust_ratio) and k_drag = a_max / u_max^2 so
  full throttle settles at u_max;
- yaw rate follows its command with a first-order lag tau_yaw, limited by the maximum turn
  rate (and, for a rudder boat, by the turning radius at speed);
- velocity over ground = u * (cos psi, sin psi) + water current + wind_drift_ratio * wind.

The same physics as ArduPilot's SITL boat in spirit (`SIM_Sailboat.cpp` motorboat variants:
kinematic turning circle, quadratic hull drag), tuned so each model's default responds like
ardurover's SITL of that frame (`docs/autopilot.md` has the measured figures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bridge.config import bounds


@dataclass(frozen=True)
class HullParams:
    """One boat's hull and propulsion (units in names)."""

    max_speed_mps: float = field(default=6.0, metadata=bounds(gt=0))
    thrust_accel_mps2: float = field(default=2.5, metadata=bounds(gt=0))
    throttle_tau_s: float = field(default=0.25, metadata=bounds(gt=0))
    reverse_thrust_ratio: float = field(default=0.8, metadata=bounds(ge=0, le=1))
    max_turn_rate_dps: float = field(default=120.0, metadata=bounds(gt=0))
    yaw_tau_s: float = field(default=0.4, metadata=bounds(gt=0))
    min_turn_radius_m: float = field(default=0.8, metadata=bounds(gt=0))
    wind_drift_ratio: float = field(default=0.03, metadata=bounds(ge=0, le=1))


#: Named presets; `motorboat` and `motorboat-skid` (each boat model's default) match
#: ardurover's SITL of that frame within 10 % (`docs/autopilot.md`, `autopilot_sim.response`).
HULL_PRESETS: dict[str, HullParams] = {
    "motorboat": HullParams(),
    "motorboat-skid": HullParams(thrust_accel_mps2=4.5, throttle_tau_s=0.2, reverse_thrust_ratio=1.0,
                                 yaw_tau_s=0.25),
    "workboat": HullParams(max_speed_mps=3.5, thrust_accel_mps2=0.8, throttle_tau_s=0.6,
                           max_turn_rate_dps=30.0, yaw_tau_s=0.8, min_turn_radius_m=6.0,
                           wind_drift_ratio=0.02),
    "heavy_usv": HullParams(max_speed_mps=2.5, thrust_accel_mps2=0.3, throttle_tau_s=1.0,
                            max_turn_rate_dps=12.0, yaw_tau_s=1.5, min_turn_radius_m=15.0,
                            wind_drift_ratio=0.015),
}


def clamp(x, lo, hi):
    """np.clip(x, lo, hi) - the same values, NaN kept - as two ufunc calls: np.clip passes
    through four Python-level layers, several microseconds a call on small arrays (the
    compiled loops use `bridge.jit.clamp`, its rule for one value)."""
    return np.minimum(np.maximum(x, lo), hi)


def wrap_pi(angle_rad):
    """Wrap to [-pi, pi). A Python float is wrapped in Python (a float back, ten times
    cheaper than through numpy): Python's float % and numpy's remainder are the same fmod
    and sign fix-up, so both give the same bits."""
    if type(angle_rad) is float:
        return (angle_rad + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(angle_rad) + math.pi) % (2 * math.pi) - math.pi
