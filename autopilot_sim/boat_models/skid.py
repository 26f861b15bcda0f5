"""`motorboat-skid`: twin thrusters steering by the difference of their thrust (ArduPilot
Rover `--model motorboat-skid`, `SERVO1_FUNCTION 73` throttle left, `SERVO3_FUNCTION 74`
throttle right).

The controllers' demand is mixed as ArduPilot's skid-steering mixer does
(`AP_MotorsUGV::output_skid_steering`): steering s = r_cmd / r_max (-1..1) and throttle t give
left = t + s, right = t - s, steering keeping priority when |t| + |s| > 1 (the throttle is
scaled down to fit). Each thruster follows its output with the lag tau_thr. Surge thrust is
the mean of the two; the yaw rate follows (left - right) / 2 * r_max with the lag tau_yaw and
no turning-radius limit, so the boat pivots at rest.
"""

from __future__ import annotations

import numpy as np

from autopilot_sim.boat_models.base import (
    THROTTLE_LEFT,
    THROTTLE_RIGHT,
    BoatModel,
    Demand,
    HullState,
)
from autopilot_sim.hull import clamp


class SkidMotorboatModel(BoatModel):
    name = "motorboat-skid"
    servo_functions = (THROTTLE_LEFT, THROTTLE_RIGHT)
    #: rover-skid.parm's values (servos, cruise, steering feed-forward); ATC_ACCEL_MAX is
    #: raised so the twin thrusters reach speed as quickly as ardurover's skid boat does.
    param_defaults = {"SERVO1_FUNCTION": THROTTLE_LEFT, "SERVO3_FUNCTION": THROTTLE_RIGHT,
                      "CRUISE_SPEED": 3.0, "CRUISE_THROTTLE": 75, "ATC_STR_RAT_FF": 0.2,
                      "ATC_ACCEL_MAX": 2.5}

    def __init__(self, idx: np.ndarray, hulls) -> None:
        super().__init__(idx, hulls)
        self.left = np.zeros(len(hulls))
        self.right = np.zeros(len(hulls))

    def step(self, dt_s: float, s: HullState, demand: Demand, current_ne_mps: tuple[float, float],
             wind_ne_mps: tuple[float, float]) -> None:
        i = self.idx
        steer = clamp(demand.yaw_rate_rps[i] / self.max_rate_rps, -1.0, 1.0)
        thr = clamp(demand.throttle[i], -1.0, 1.0)
        over = np.abs(thr) + np.abs(steer)
        thr = np.where(over > 1.0, np.sign(thr) * (1.0 - np.abs(steer)), thr)
        gain = np.minimum(dt_s / self.thr_tau_s, 1.0)
        self.left += (thr + steer - self.left) * gain
        self.right += (thr - steer - self.right) * gain
        mean = 0.5 * (self.left + self.right)
        s.throttle[i] = mean
        u = self._surge(dt_s, s, i, mean)
        rate_cmd = 0.5 * (self.left - self.right) * self.max_rate_rps
        rate = s.yaw_rate_rps[i]
        rate = rate + (rate_cmd - rate) * np.minimum(dt_s / self.yaw_tau_s, 1.0)
        self._integrate(dt_s, s, i, u, rate, current_ne_mps, wind_ne_mps)
        self.outputs[THROTTLE_LEFT] = self.left.copy()
        self.outputs[THROTTLE_RIGHT] = self.right.copy()
