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
from autopilot_sim.hull import clamp, wrap_pi


class TargetKind(IntEnum):
    MOTORS_OFF = 0      # disarmed, HOLD, MANUAL without sticks: no thrust, the boat drifts
    STOP = 1            # actively brake to zero speed, heading held
    HEADING_SPEED = 2   # GUIDED velocity / heading setpoints
    TURN_RATE_SPEED = 3  # GUIDED velocity + yaw-rate setpoints
    WAYPOINT = 4        # drive to a point (GUIDED position, AUTO, RTL)
    LOITER = 5          # hold within LOIT_RADIUS of a point


# Plain ints for the vectorised comparisons (IntEnum attribute lookups cost in a 50 Hz loop).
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

    def _turn_rate_for(self, error_rad: np.ndarray) -> np.ndarray:
        """ArduPilot's square-root controller (`sqrt_controller`, AP_Math/control.cpp): the
        turn rate P * e near the course, and sqrt(2 a (|e| - a / (2 P^2))) farther out, so
        the boat can stop turning at `ATC_STR_ACC_MAX` exactly on the new course."""
        p, accel = self.heading_p, self.turn_accel_max_rps2
        mag = np.abs(error_rad)
        linear_rad = np.where(p > 0, accel / np.maximum(p * p, 1e-9), 0.0)
        far = (accel > 0) & (mag > linear_rad)
        root = np.sqrt(2.0 * accel * np.maximum(mag - 0.5 * linear_rad, 0.0))
        return np.where(far, np.sign(error_rad) * root, p * error_rad)

    def step(self, dyn: FleetDynamics, est_n_m, est_e_m, dt_s: float, armed=None) -> None:
        """Write every boat's `dyn.demand` (throttle, yaw-rate command); a disarmed
        boat (`armed` False) gets no thrust whatever its target."""
        kind = self.kind if armed is None else np.where(armed, self.kind, _MOTORS_OFF)
        # Which kinds are present this tick: the terms of absent kinds are skipped, not
        # computed and then masked away (a GUIDED velocity swarm has no point to go to).
        present = np.bincount(kind, minlength=6).tolist()
        yaw = dyn.yaw_rad
        guided = (kind == _HEADING_SPEED) | (kind == _TURN_RATE_SPEED)
        speed = np.where(guided, clamp(self.speed_mps, -self.speed_max_mps, self.speed_max_mps), 0.0)
        if present[_WAYPOINT] or present[_LOITER]:
            dn = self.point_n_m - est_n_m
            de = self.point_e_m - est_e_m
            dist = np.hypot(dn, de)
            bearing = np.arctan2(de, dn)
            to_point = (kind == _WAYPOINT) | (kind == _LOITER)
            backing = (kind == _WAYPOINT) & self.reversed
            course = np.where(backing, wrap_pi(bearing + math.pi), bearing) if backing.any() else bearing
            heading = np.where(to_point, course, self.heading_rad)
            # Stop-at-the-point speed profile, and slowing for large heading errors.
            stopping = np.sqrt(2.0 * self.accel_max_mps2 * np.maximum(dist, 0.0))
            align = clamp(np.cos(wrap_pi(course - yaw)), 0.1, 1.0)
            wp_speed = np.minimum(self.speed_max_mps, stopping) * np.where(backing, -align, align)
            loiter_out = dist > self.loiter_radius_m
            loiter_speed = np.where(loiter_out, np.minimum(self.speed_max_mps,
                                                           0.5 * (dist - self.loiter_radius_m) + 0.3) * align, 0.0)
            speed = np.where(kind == _WAYPOINT, wp_speed, np.where(kind == _LOITER, loiter_speed, speed))
            self.arrived = (kind == _WAYPOINT) & (dist <= self.wp_radius_m)
            loiter_in = (kind == _LOITER) & ~loiter_out
        else:
            heading = self.heading_rad
            self.arrived = np.zeros(self.n, dtype=bool)
            loiter_in = None

        step_max = self.accel_max_mps2 * dt_s
        self.speed_slewed_mps += clamp(speed - self.speed_slewed_mps, -step_max, step_max)
        target = self.speed_slewed_mps
        err = target - dyn.surge_mps
        self.speed_integral = clamp(self.speed_integral + err * dt_s, -2.0, 2.0)
        ratio = target / dyn.max_speed_mps
        ff = np.where(ratio >= 0, ratio * ratio, -ratio * ratio / np.maximum(dyn.reverse_ratio, 1e-3))
        thr = ff + self.speed_p * err + self.speed_i * self.speed_integral

        hold_heading = np.where(kind == _STOP, yaw, heading) if present[_STOP] else heading
        rate = clamp(self._turn_rate_for(wrap_pi(hold_heading - yaw) - TURN_LEAD_S * dyn.yaw_rate_rps),
                     -self.turn_rate_max_rps, self.turn_rate_max_rps)
        if present[_TURN_RATE_SPEED]:
            rate = np.where(kind == _TURN_RATE_SPEED,
                            clamp(self.turn_rate_rps, -self.turn_rate_max_rps, self.turn_rate_max_rps), rate)
        if loiter_in is not None:
            rate = np.where(loiter_in, 0.0, rate)
        # The turn rate itself is slewed by ATC_STR_ACC_MAX (AR_AttitudeControl's
        # get_steering_out_rate): what sets how long a boat takes to swing onto a new course.
        rate_step = self.turn_accel_max_rps2 * dt_s
        self.turn_rate_slewed_rps += clamp(rate - self.turn_rate_slewed_rps, -rate_step, rate_step)
        rate = np.where(self.turn_accel_max_rps2 > 0, self.turn_rate_slewed_rps, rate)

        thr = clamp(thr, -1.0, 1.0)
        if present[_MOTORS_OFF]:
            off = kind == _MOTORS_OFF
            self.speed_integral[off] = 0.0
            self.speed_slewed_mps[off] = dyn.surge_mps[off]
            self.turn_rate_slewed_rps[off] = dyn.yaw_rate_rps[off]
            thr = np.where(off, 0.0, thr)
            rate = np.where(off, 0.0, rate)
        dyn.demand.throttle = thr
        dyn.demand.yaw_rate_rps = rate
