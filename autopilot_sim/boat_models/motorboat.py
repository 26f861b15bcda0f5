"""`motorboat`: one thruster and a rudder (ArduPilot Rover FRAME_CLASS 2, `--model motorboat`).

Per boat: throttle follows its command with a first-order lag tau_thr; surge speed
du/dt = a_max T(thr) - k u|u| (`base.surge_after`); the yaw rate follows its command with a
first-order lag tau_yaw, the command limited by the maximum turn rate and by the turning
radius at speed, |r| <= max(|u|, u_pivot) / R_min (a rudder turns a boat only as it moves; the
outboard's thrust still swings it slowly at rest). Servo outputs: SERVO1 steering (26), the
command over the turn-rate limit, and SERVO3 throttle (70).
"""

from __future__ import annotations

import numpy as np

from autopilot_sim.boat_models.base import (
    GROUND_STEERING,
    THROTTLE,
    BoatModel,
    Demand,
    HullState,
    integrate_at,
    surge_after,
)
from bridge.jit import clamp, kernel, maximum, minimum

#: Below this speed a rudder boat still turns slowly (outboard thrust), so R_min cannot freeze it.
PIVOT_SPEED_MPS = 0.5


class MotorboatModel(BoatModel):
    name = "motorboat"
    servo_functions = (GROUND_STEERING, THROTTLE)
    param_defaults = {"SERVO1_FUNCTION": GROUND_STEERING, "SERVO3_FUNCTION": THROTTLE}

    def step(self, dt_s: float, s: HullState, demand: Demand, current_ne_mps: tuple[float, float],
             wind_ne_mps: tuple[float, float]) -> None:
        drift_n, drift_e = self.drift_ne_mps(current_ne_mps, wind_ne_mps)
        self.outputs[GROUND_STEERING], self.outputs[THROTTLE] = _step(
            dt_s, self.rows, demand.throttle, demand.yaw_rate_rps, s.throttle, s.surge_mps, s.yaw_rate_rps, s.yaw_rad,
            s.vn_mps, s.ve_mps, s.north_m, s.east_m, self.accel_mps2, self.max_speed_mps, self.reverse_ratio,
            self.thr_tau_s, self.max_rate_rps, self.min_radius_m, self.yaw_tau_s, drift_n, drift_e)


@kernel
def _step(dt_s, rows, thr_demand, rate_demand, throttle, surge, yaw_rate, yaw, vn, ve, north, east,
          accel_mps2, max_speed_mps, reverse_ratio, thr_tau_s, max_rate_rps, min_radius_m, yaw_tau_s,
          drift_n_mps, drift_e_mps):
    """The module's model for the fleet rows `rows` (its parameters in the same order), the
    state arrays stepped in place; returns the (steering, throttle) outputs."""
    steering, thr_out = np.empty(len(rows)), np.empty(len(rows))
    for k in range(len(rows)):
        b = rows[k]
        thr_cmd = clamp(thr_demand[b], -1.0, 1.0)
        thr = throttle[b]
        thr = thr + (thr_cmd - thr) * minimum(dt_s / thr_tau_s[k], 1.0)
        throttle[b] = thr
        u = surge_after(dt_s, surge[b], thr, accel_mps2[k], reverse_ratio[k], max_speed_mps[k])
        limit = minimum(max_rate_rps[k], maximum(np.abs(u), PIVOT_SPEED_MPS) / min_radius_m[k])
        rate_cmd = clamp(rate_demand[b], -limit, limit)
        rate = yaw_rate[b]
        rate = rate + (rate_cmd - rate) * minimum(dt_s / yaw_tau_s[k], 1.0)
        integrate_at(b, dt_s, u, rate, drift_n_mps[k], drift_e_mps[k], surge, yaw_rate, yaw, vn, ve, north, east)
        steering[k], thr_out[k] = rate_cmd / max_rate_rps[k], thr
    return steering, thr_out
