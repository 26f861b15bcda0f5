"""Rover navigation targets and the speed and steering controllers, for a whole fleet.

Each boat holds one navigation target of a kind (`TargetKind`), written by its autopilot when
a mode or a GUIDED setpoint says so, and turned here, on arrays, into throttle and yaw-rate
commands for `FleetDynamics`:

- speed: the target speed is slewed by `ATC_ACCEL_MAX` (m/s/s), then throttle =
  feed-forward (u_t / u_max)^2 (signed) + `ATC_SPEED_P` * error + `ATC_SPEED_I` * integral;
- steering: yaw-rate command from the heading error (less `TURN_LEAD_S` of the present turn)
  by ArduPilot's square-root controller (`ATC_STR_ANG_P`, `ATC_STR_ACC_MAX`), limited to
  `ATC_STR_RAT_MAX` and slewed by `ATC_STR_ACC_MAX` (deg/s/s), then limited by the hull;
- waypoints: heading to the point, speed limited so the boat can stop at it, arrival within
  `WP_RADIUS`; a boat `reversed` (MAV_CMD_DO_SET_REVERSE, `AR_WPNav::set_reversed`) backs to
  its waypoints: stern first, the heading the bearing plus 180 degrees and the speed negative;
  loiter: return at a speed growing with distance when outside `LOIT_RADIUS`.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from autopilot_sim.dynamics import FleetDynamics
from bridge.jit import clamp, kernel, maximum, minimum, sign, wrap_pi


class TargetKind(IntEnum):
    MOTORS_OFF = 0      # disarmed, HOLD, MANUAL without sticks: no thrust, the boat drifts
    STOP = 1            # actively brake to zero speed, heading held
    HEADING_SPEED = 2   # GUIDED velocity / heading setpoints
    TURN_RATE_SPEED = 3  # GUIDED velocity + yaw-rate setpoints
    WAYPOINT = 4        # drive to a point (GUIDED position, AUTO, RTL)
    LOITER = 5          # hold within LOIT_RADIUS of a point


# Plain ints for the compiled loop's comparisons (numba takes them as constants).
_HEADING_SPEED = int(TargetKind.HEADING_SPEED)
_LOITER = int(TargetKind.LOITER)
_MOTORS_OFF = int(TargetKind.MOTORS_OFF)
_STOP = int(TargetKind.STOP)
_TURN_RATE_SPEED = int(TargetKind.TURN_RATE_SPEED)
_WAYPOINT = int(TargetKind.WAYPOINT)
#: Rate damping of the heading loop: the error is taken as it will be this far ahead at the
#: present turn rate (s), so a hull that lags its turn-rate command does not overshoot.
TURN_LEAD_S = 0.2


class FleetController:
    """Per-boat navigation targets and controller state, as arrays of length N."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.kind = np.zeros(n, dtype=np.int8)
        self.speed_mps = np.zeros(n)
        self.heading_rad = np.zeros(n)
        self.turn_rate_rps = np.zeros(n)
        self.point_n_m = np.zeros(n)
        self.point_e_m = np.zeros(n)
        self.speed_max_mps = np.full(n, 5.0)
        self.accel_max_mps2 = np.full(n, 1.5)
        self.heading_p = np.full(n, 2.0)
        self.turn_rate_max_rps = np.full(n, math.radians(120.0))
        #: ATC_STR_ACC_MAX: the turn rate's own slew limit (rad/s/s; 0 = none).
        self.turn_accel_max_rps2 = np.full(n, math.radians(120.0))
        self.turn_rate_slewed_rps = np.zeros(n)
        self.speed_p = np.full(n, 0.8)
        self.speed_i = np.full(n, 0.3)
        self.wp_radius_m = np.full(n, 2.0)
        self.loiter_radius_m = np.full(n, 2.0)
        self.speed_slewed_mps = np.zeros(n)
        self.speed_integral = np.zeros(n)
        self.arrived = np.zeros(n, dtype=bool)
        #: Waypoint navigation drives backwards (DO_SET_REVERSE; `RoverAutopilot.set_reversed`).
        self.reversed = np.zeros(n, dtype=bool)

    def step(self, dyn: FleetDynamics, est_n_m, est_e_m, dt_s: float, armed=None) -> None:
        """Write every boat's `dyn.demand` (throttle, yaw-rate command); a disarmed
        boat (`armed` False) gets no thrust whatever its target."""
        kind = self.kind if armed is None else np.where(armed, self.kind, _MOTORS_OFF)
        dyn.demand.throttle, dyn.demand.yaw_rate_rps, self.arrived = _control(
            kind, dt_s, est_n_m, est_e_m, dyn.yaw_rad, dyn.yaw_rate_rps, dyn.surge_mps, dyn.max_speed_mps,
            dyn.reverse_ratio, self.speed_mps, self.speed_max_mps, self.heading_rad, self.turn_rate_rps,
            self.point_n_m, self.point_e_m, self.reversed, self.accel_max_mps2, self.heading_p,
            self.turn_rate_max_rps, self.turn_accel_max_rps2, self.speed_p, self.speed_i, self.wp_radius_m,
            self.loiter_radius_m, self.speed_slewed_mps, self.speed_integral, self.turn_rate_slewed_rps)


@kernel
def _control(kind, dt_s, est_n_m, est_e_m, yaw_rad, yaw_rate_rps, surge_mps, max_speed_mps, reverse_ratio, speed_mps,
             speed_max_mps, heading_rad, turn_rate_rps, point_n_m, point_e_m, reversed_, accel_max_mps2, heading_p,
             turn_rate_max_rps, turn_accel_max_rps2, speed_p, speed_i, wp_radius_m, loiter_radius_m, speed_slewed_mps,
             speed_integral, turn_rate_slewed_rps):
    """The module's controllers, boat by boat: (throttle, yaw-rate command, arrived), the
    slewed speed, speed integral and slewed turn rate updated in place."""
    n = len(kind)
    throttle, rate_out, arrived = np.empty(n), np.empty(n), np.zeros(n, np.bool_)
    for b in range(n):
        k, yaw = kind[b], yaw_rad[b]
        speed = clamp(speed_mps[b], -speed_max_mps[b], speed_max_mps[b]) \
            if k == _HEADING_SPEED or k == _TURN_RATE_SPEED else 0.0
        heading, loiter_in = heading_rad[b], False
        if k == _WAYPOINT or k == _LOITER:
            dn, de = point_n_m[b] - est_n_m[b], point_e_m[b] - est_e_m[b]
            dist, bearing = np.hypot(dn, de), np.arctan2(de, dn)
            backing = k == _WAYPOINT and reversed_[b]
            heading = wrap_pi(bearing + math.pi) if backing else bearing
            # Stop-at-the-point speed profile, and slowing for large heading errors.
            stopping = np.sqrt(2.0 * accel_max_mps2[b] * maximum(dist, 0.0))
            align = clamp(np.cos(wrap_pi(heading - yaw)), 0.1, 1.0)
            if k == _WAYPOINT:
                speed = minimum(speed_max_mps[b], stopping) * (-align if backing else align)
                arrived[b] = dist <= wp_radius_m[b]
            elif dist > loiter_radius_m[b]:
                speed = minimum(speed_max_mps[b], 0.5 * (dist - loiter_radius_m[b]) + 0.3) * align
            else:
                speed, loiter_in = 0.0, True

        step_max = accel_max_mps2[b] * dt_s
        speed_slewed_mps[b] += clamp(speed - speed_slewed_mps[b], -step_max, step_max)
        target = speed_slewed_mps[b]
        err = target - surge_mps[b]
        speed_integral[b] = clamp(speed_integral[b] + err * dt_s, -2.0, 2.0)
        ratio = target / max_speed_mps[b]
        ff = ratio * ratio if ratio >= 0 else -ratio * ratio / maximum(reverse_ratio[b], 1e-3)
        thr = ff + speed_p[b] * err + speed_i[b] * speed_integral[b]

        hold = yaw if k == _STOP else heading
        error_rad = wrap_pi(hold - yaw) - TURN_LEAD_S * yaw_rate_rps[b]
        limit = turn_rate_max_rps[b]
        rate = clamp(_turn_rate_for(error_rad, heading_p[b], turn_accel_max_rps2[b]), -limit, limit)
        if k == _TURN_RATE_SPEED:
            rate = clamp(turn_rate_rps[b], -limit, limit)
        if loiter_in:
            rate = 0.0
        # The turn rate itself is slewed by ATC_STR_ACC_MAX (AR_AttitudeControl's
        # get_steering_out_rate): what sets how long a boat takes to swing onto a new course.
        rate_step = turn_accel_max_rps2[b] * dt_s
        turn_rate_slewed_rps[b] += clamp(rate - turn_rate_slewed_rps[b], -rate_step, rate_step)
        if turn_accel_max_rps2[b] > 0:
            rate = turn_rate_slewed_rps[b]

        thr = clamp(thr, -1.0, 1.0)
        if k == _MOTORS_OFF:
            speed_integral[b], speed_slewed_mps[b], turn_rate_slewed_rps[b] = 0.0, surge_mps[b], yaw_rate_rps[b]
            thr, rate = 0.0, 0.0
        throttle[b], rate_out[b] = thr, rate
    return throttle, rate_out, arrived


@kernel(inline="always")
def _turn_rate_for(error_rad, p, accel):
    """ArduPilot's square-root controller (`sqrt_controller`, AP_Math/control.cpp): the
    turn rate P * e near the course, and sqrt(2 a (|e| - a / (2 P^2))) farther out, so
    the boat can stop turning at `ATC_STR_ACC_MAX` exactly on the new course."""
    mag = np.abs(error_rad)
    linear_rad = accel / maximum(p * p, 1e-9) if p > 0 else 0.0
    if accel > 0 and mag > linear_rad:
        return sign(error_rad) * np.sqrt(2.0 * accel * maximum(mag - 0.5 * linear_rad, 0.0))
    return p * error_rad
