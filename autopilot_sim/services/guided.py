"""GUIDED setpoints of one boat: SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT, as Rover's
`handle_set_position_target_local_ned` / `_global_int` turn them into GUIDED targets, and
SET_ATTITUDE_TARGET, as `handle_set_attitude_target` does (below).

A setpoint is silently ignored outside GUIDED, without a position estimate, or in a frame it
does not support (counted). Of its type_mask groups (position, velocity, acceleration, yaw,
yaw rate) a group is ignored if any of its bits is set. A position becomes a waypoint; else a
velocity (speed held to WP_SPEED/CRUISE_SPEED) and a heading or turn rate become a heading or
turn-rate target, which the vehicle stops once it is not refreshed within GUID_TIMEOUT.
Non-finite values are refused with a warning, and so is a setpoint that uses acceleration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.hull import wrap_pi
from autopilot_sim.modes import RoverMode
from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service, Vehicle
from bridge.geodesy import MAX_LAT_E7, MAX_LON_E7
from bridge.transport import PeerId

POS_IGNORE = 0x007
VEL_IGNORE = 0x038
ACC_IGNORE = 0x1C0
YAW_IGNORE = 0x400
YAW_RATE_IGNORE = 0x800
#: SET_ATTITUDE_TARGET's type_mask bits Rover reads (ATTITUDE_TARGET_TYPEMASK)
ATT_YAW_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATT_THRUST_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED,
                          M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED})
BODY_FRAMES = frozenset({M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED})
#: what planners stream (our GCS links, MAVProxy's `velocity`): velocity only, the rest ignored
VELOCITY_ONLY = POS_IGNORE | ACC_IGNORE | YAW_IGNORE | YAW_RATE_IGNORE
#: local frames in which a velocity is not turned by the boat's heading
UNTURNED_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT,
                           M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


class GuidedSetpoints(Service):
    """Turns setpoints into the vehicle's GUIDED targets; holds no state (the target's
    freshness is GUIDED mode's, on the vehicle)."""

    def _accepts(self, frame: int, frames: frozenset[int]) -> bool:
        """In GUIDED, with a position estimate (EKF origin), in one of `frames`."""
        v = self._vehicle
        if v.mode == RoverMode.GUIDED and v.position_ready() and frame in frames:
            return True
        v.counters.setpoints_ignored += 1
        return False

    def _on_local_ned(self, port: Port, peer: PeerId, msg: Any) -> None:
        """x/y from the EKF origin (LOCAL_NED), from the boat (LOCAL_OFFSET_NED) or along and
        across its heading (BODY_*), m; velocities and yaw of BODY_* frames relative to it."""
        if not self._accepts(msg.coordinate_frame, LOCAL_FRAMES):
            return
        v = self._vehicle
        mask = msg.type_mask
        body = msg.coordinate_frame in BODY_FRAMES
        yaw = v.yaw_rad if body else 0.0
        point = None
        if not mask & POS_IGNORE:
            x, y = msg.x, msg.y
            if not self._finite(x, y):
                return
            n, e = v.estimate_ne()
            if body:
                point = (n + x * math.cos(yaw) - y * math.sin(yaw), e + x * math.sin(yaw) + y * math.cos(yaw))
            elif msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                point = (n + x, e + y)
            else:
                point = (v.origin_n_m + x, v.origin_e_m + y)
            point = v.plane.on_globe(*point)  # as a Location holds it: any offset has a lat/lon
        self._guide(mask, point, msg.vx, msg.vy, msg.yaw, msg.yaw_rate, yaw, "SET_POSITION_TARGET_LOCAL_NED")

    def _on_global_int(self, port: Port, peer: PeerId, msg: Any) -> None:
        """lat_int/lon_int in degrees * 1e7 (out of range: refused, counted)."""
        if not self._accepts(msg.coordinate_frame, GLOBAL_FRAMES):
            return
        v = self._vehicle
        point = None
        if not msg.type_mask & POS_IGNORE:
            if abs(msg.lat_int) > MAX_LAT_E7 or abs(msg.lon_int) > MAX_LON_E7:
                v.counters.bad_setpoints += 1
                return
            n, e = v.plane.latlon_e7_to_ned(msg.lat_int, msg.lon_int)
            point = (float(n), float(e))
        self._guide(msg.type_mask, point, msg.vx, msg.vy, msg.yaw, msg.yaw_rate, 0.0,
                    "SET_POSITION_TARGET_GLOBAL_INT")

    def _finite(self, *values: float) -> bool:
        if all(math.isfinite(x) for x in values):
            return True
        v = self._vehicle
        v.counters.bad_setpoints += 1
        v.send_text(M.MAV_SEVERITY_WARNING, "Ignoring setpoint with NaN/inf value")
        return False

    def _guide(self, mask: int, point: tuple[float, float] | None, vx: float, vy: float,
               yaw_sp: float, yaw_rate_sp: float, yaw_offset_rad: float, name: str) -> None:
        """The target of a setpoint: `point` (fleet NE m) if it has one, else from its
        velocity (m/s), yaw (rad) and yaw rate (rad/s) as `mask` selects them. Velocity and
        yaw count from `yaw_offset_rad`: the boat's heading in body frames, else 0."""
        vel_ignore = bool(mask & VEL_IGNORE)
        yaw_ignore = bool(mask & YAW_IGNORE)
        rate_ignore = bool(mask & YAW_RATE_IGNORE)
        used = [x for x, ign in ((vx, vel_ignore), (vy, vel_ignore), (yaw_sp, yaw_ignore),
                                 (yaw_rate_sp, rate_ignore)) if not ign]
        if not self._finite(*used):
            return
        v = self._vehicle
        if not mask & ACC_IGNORE:
            v.send_text(M.MAV_SEVERITY_INFO, f"Ignoring {name}; set ACC_IGNORE in mask")
            return
        speed = heading = 0.0
        if not vel_ignore:
            speed, heading = _course(v, vx, vy, yaw_offset_rad)
        if not yaw_ignore:
            heading = yaw_sp + yaw_offset_rad
        if not vel_ignore and (not yaw_ignore or not rate_ignore) and vx < 0:
            speed = -speed
        heading = float(wrap_pi(heading))
        if point is not None:
            v.guide_to_location(*point)
        elif not vel_ignore and rate_ignore:
            v.guide_heading_and_speed(heading, speed)
        elif not vel_ignore and yaw_ignore and not rate_ignore:
            v.guide_turn_rate_and_speed(yaw_rate_sp, speed)
        elif vel_ignore and not yaw_ignore and rate_ignore:
            v.guide_heading_and_speed(heading, 0.0)
        elif vel_ignore and yaw_ignore and not rate_ignore:
            v.guide_turn_rate_and_speed(yaw_rate_sp, 0.0)
        else:
            v.counters.setpoints_ignored += 1

    def _on_attitude_target(self, port: Port, peer: PeerId, msg: Any) -> None:
        """Rover's reading of an attitude target: thrust (-1..1, clamped) is a fraction of
        WP_SPEED/CRUISE_SPEED, the quaternion's yaw a heading - or, unless the body yaw rate
        is masked out, that rate a turn rate. Only in GUIDED, with thrust not masked out (else
        ignored, counted); a heading or turn rate needs refreshing as a velocity does. No
        position estimate is needed: nothing in it is a place. Non-finite values are refused
        with the setpoints' warning (Rover would clamp a NaN thrust to 0 and flag an internal
        error)."""
        v = self._vehicle
        mask = msg.type_mask
        if v.mode != RoverMode.GUIDED or mask & ATT_THRUST_IGNORE:
            v.counters.setpoints_ignored += 1
            return
        use_rate = not mask & ATT_YAW_RATE_IGNORE
        if not self._finite(msg.thrust, *((msg.body_yaw_rate,) if use_rate else msg.q)):
            return
        speed = v.speed_default_mps() * min(max(msg.thrust, -1.0), 1.0)
        if use_rate:
            v.guide_turn_rate_and_speed(msg.body_yaw_rate, speed)
        else:
            w, x, y, z = msg.q
            v.guide_heading_and_speed(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)), speed)

    HANDLERS = {M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _on_local_ned,
                M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: _on_global_int,
                M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _on_attitude_target}


def plain_velocity_rows(columns: dict[str, np.ndarray]) -> np.ndarray:
    """Which SET_POSITION_TARGET_LOCAL_NED rows (decoded columns) are plain velocity
    setpoints: velocity only, finite, in a frame that does not turn it. In GUIDED with a
    position estimate, `_on_local_ned` makes each a heading-and-speed target and nothing
    else (no reply, no count): `velocity_courses`."""
    mask = columns["type_mask"].astype(np.int64)
    frame = columns["coordinate_frame"]
    unturned = frame == UNTURNED_FRAMES[0]
    for other in UNTURNED_FRAMES[1:]:  # a compare each: np.isin costs tens of microseconds
        unturned |= frame == other
    return (((mask & (VELOCITY_ONLY | VEL_IGNORE)) == VELOCITY_ONLY) & unturned
            & np.isfinite(columns["vx"]) & np.isfinite(columns["vy"]))


def _course(v: Vehicle, vx_mps: float, vy_mps: float, yaw_offset_rad: float) -> tuple[float, float]:
    """(speed, heading) of a velocity setpoint: its speed held to WP_SPEED/CRUISE_SPEED, its
    course counted from `yaw_offset_rad` (not wrapped yet)."""
    return min(math.hypot(vx_mps, vy_mps), v.speed_default_mps()), math.atan2(vy_mps, vx_mps) + yaw_offset_rad


def velocity_courses(vehicles: list[Vehicle], vx_mps: list[float], vy_mps: list[float]) -> tuple[list[float], list[float]]:
    """The (speeds, wrapped headings) of plain velocity setpoints (`plain_velocity_rows`),
    one per vehicle, as `_guide` makes them: each vehicle's `_course` in an unturned frame,
    the heading-and-speed target `guide_heading_and_speed` is given."""
    speeds, headings = [], []
    for v, vx, vy in zip(vehicles, vx_mps, vy_mps):
        speed, heading = _course(v, vx, vy, 0.0)
        speeds.append(speed)
        headings.append(float(wrap_pi(heading)))
    return speeds, headings
