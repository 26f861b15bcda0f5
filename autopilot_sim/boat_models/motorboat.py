"""`motorboat`: one thruster and a rudder (ArduPilot Rover FRAME_CLASS 2, `--model motorboat`).

Per boat: throttle follows its command with a first-order lag tau_thr; surge speed
du/dt = a_max T(thr) - k u|u| (`BoatModel._surge`); the yaw rate follows its command with a
first-order lag tau_yaw, the command limited by the maximum turn rate and by the turning
radius at speed, |r| <= max(|u|, u_pivot) / R_min (a rudder turns a boat only as it moves; the
outboard's thrust still swings it slowly at rest). Servo outputs: SERVO1 steering (26), the
command over the turn-rate limit, and SERVO3 throttle (70).
"""

from __future__ import annotations

import numpy as np

from autopilot_sim.boat_models.base import GROUND_STEERING, THROTTLE, BoatModel, Demand, HullState
from autopilot_sim.hull import clamp

#: Below this speed a rudder boat still turns slowly (outboard thrust), so R_min cannot freeze it.
PIVOT_SPEED_MPS = 0.5


class MotorboatModel(BoatModel):
    name = "motorboat"
    servo_functions = (GROUND_STEERING, THROTTLE)
    param_defaults = {"SERVO1_FUNCTION": GROUND_STEERING, "SERVO3_FUNCTION": THROTTLE}

    def step(self, dt_s: float, s: HullState, demand: Demand, current_ne_mps: tuple[float, float],
             wind_ne_mps: tuple[float, float]) -> None:
        i = self.idx
        thr_cmd = clamp(demand.throttle[i], -1.0, 1.0)
        thr = s.throttle[i]
        thr = thr + (thr_cmd - thr) * np.minimum(dt_s / self.thr_tau_s, 1.0)
        s.throttle[i] = thr
        u = self._surge(dt_s, s, i, thr)
        limit = np.minimum(self.max_rate_rps, np.maximum(np.abs(u), PIVOT_SPEED_MPS) / self.min_radius_m)
        rate_cmd = clamp(demand.yaw_rate_rps[i], -limit, limit)
        rate = s.yaw_rate_rps[i]
        rate = rate + (rate_cmd - rate) * np.minimum(dt_s / self.yaw_tau_s, 1.0)
        self._integrate(dt_s, s, i, u, rate, current_ne_mps, wind_ne_mps)
        self.outputs[GROUND_STEERING] = rate_cmd / self.max_rate_rps
        self.outputs[THROTTLE] = thr
