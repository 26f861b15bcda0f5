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
    integrate_at,
    surge_after,
)
from bridge.jit import clamp, kernel, minimum, sign


class SkidMotorboatModel(BoatModel):
    name = "motorboat-skid"
    servo_functions = (THROTTLE_LEFT, THROTTLE_RIGHT)
    #: rover-skid.parm's values (servos, cruise, steering feed-forward); ATC_ACCEL_MAX is
    #: raised so the twin thrusters reach speed as quickly as ardurover's skid boat does.
    param_defaults = {"SERVO1_FUNCTION": THROTTLE_LEFT, "SERVO3_FUNCTION": THROTTLE_RIGHT,
                      "CRUISE_SPEED": 3.0, "CRUISE_THROTTLE": 75, "ATC_STR_RAT_FF": 0.2,
                      "ATC_ACCEL_MAX": 2.5}

    def __init__(self, rows: np.ndarray, hulls) -> None:
        super().__init__(rows, hulls)
        self.left = np.zeros(len(hulls))
        self.right = np.zeros(len(hulls))

    def step(self, dt_s: float, s: HullState, demand: Demand, current_ne_mps: tuple[float, float],
             wind_ne_mps: tuple[float, float]) -> None:
        drift_n, drift_e = self.drift_ne_mps(current_ne_mps, wind_ne_mps)
        _step(dt_s, self.rows, demand.throttle, demand.yaw_rate_rps, s.throttle, s.surge_mps, s.yaw_rate_rps,
              s.yaw_rad, s.vn_mps, s.ve_mps, s.north_m, s.east_m, self.accel_mps2, self.max_speed_mps,
              self.reverse_ratio, self.thr_tau_s, self.max_rate_rps, self.yaw_tau_s, drift_n, drift_e,
              self.left, self.right)
        self.outputs[THROTTLE_LEFT] = self.left.copy()
        self.outputs[THROTTLE_RIGHT] = self.right.copy()


@kernel
def _step(dt_s, rows, thr_demand, rate_demand, throttle, surge, yaw_rate, yaw, vn, ve, north, east,
          accel_mps2, max_speed_mps, reverse_ratio, thr_tau_s, max_rate_rps, yaw_tau_s, drift_n_mps, drift_e_mps,
          left, right):
    """The module's mixer and model for the fleet rows `rows` (its parameters and thruster
    states in the same order), the state arrays and thrusters stepped in place."""
    for k in range(len(rows)):
        b = rows[k]
        steer = clamp(rate_demand[b] / max_rate_rps[k], -1.0, 1.0)
        thr = clamp(thr_demand[b], -1.0, 1.0)
        if np.abs(thr) + np.abs(steer) > 1.0:  # steering keeps priority
            thr = sign(thr) * (1.0 - np.abs(steer))
        gain = minimum(dt_s / thr_tau_s[k], 1.0)
        left[k] += (thr + steer - left[k]) * gain
        right[k] += (thr - steer - right[k]) * gain
        mean = 0.5 * (left[k] + right[k])
        throttle[b] = mean
        u = surge_after(dt_s, surge[b], mean, accel_mps2[k], reverse_ratio[k], max_speed_mps[k])
        rate_cmd = 0.5 * (left[k] - right[k]) * max_rate_rps[k]
        rate = yaw_rate[b]
        rate = rate + (rate_cmd - rate) * minimum(dt_s / yaw_tau_s[k], 1.0)
        integrate_at(b, dt_s, u, rate, drift_n_mps[k], drift_e_mps[k], surge, yaw_rate, yaw, vn, ve, north, east)
