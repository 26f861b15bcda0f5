"""Telemetry a boat streams, grouped like Rover's `SRn_*` streams, and the message builders.

Every message reports the boat's *estimate* (`Fleet.est_*`), never truth; only
EKF_STATUS_REPORT's test ratios measure the estimate's error against truth, as a filter's
innovations would. `time_boot_ms` is
sim time. HEARTBEAT is not in a stream group: it goes at 1 Hz and on each mode change.
A builder returns None when ArduPilot would send nothing (NAV_CONTROLLER_OUTPUT outside the
autopilot modes, POSITION_TARGET_* without a target, BATTERY_STATUS without a monitor).
Builders run only when their message is due, so a stream that is off costs nothing.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_sim.battery import BatteryFailsafe
from autopilot_sim.control import TargetKind
from autopilot_sim.hull import wrap_pi
from autopilot_sim.modes import AUTOPILOT_MODES, MANUAL_INPUT_MODES, RoverMode
from autopilot_sim.servo import pwm_outputs
from bridge.geodesy import latlon_e7
from bridge.jit import clamp, kernel
from bridge.mavlink_batch import batch_layout
from bridge.mavlink_codec import MESSAGE_CLASSES

if TYPE_CHECKING:
    from autopilot_sim.autopilot import RoverAutopilot

M = mavlink
HEARTBEAT_INTERVAL_US = 1_000_000

#: Streamed message id -> stream group (Rover's `ap_message` grouping).
STREAM_OF: dict[int, str] = {
    M.MAVLINK_MSG_ID_SYS_STATUS: "EXT_STAT",
    M.MAVLINK_MSG_ID_GPS_RAW_INT: "EXT_STAT",
    M.MAVLINK_MSG_ID_MISSION_CURRENT: "EXT_STAT",
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "POSITION",
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "POSITION",
    M.MAVLINK_MSG_ID_ATTITUDE: "EXTRA1",
    M.MAVLINK_MSG_ID_VFR_HUD: "EXTRA2",
    M.MAVLINK_MSG_ID_SYSTEM_TIME: "EXTRA3",
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: "EXT_STAT",
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: "EXT_STAT",
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "RC_CHAN",
    M.MAVLINK_MSG_ID_RC_CHANNELS: "RC_CHAN",
    M.MAVLINK_MSG_ID_BATTERY_STATUS: "EXTRA3",
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "EXTRA3",
}
#: Messages in no stream group that SET_MESSAGE_INTERVAL can still stream (off by default).
INTERVAL_ONLY = frozenset({M.MAVLINK_MSG_ID_HOME_POSITION,
                           M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                           M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                           M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                           M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION})
#: Every message a port can stream, in the order it sends what is due in one tick.
STREAMED = (M.MAVLINK_MSG_ID_HEARTBEAT, *STREAM_OF, *sorted(INTERVAL_ONLY))
#: MAV_DATA_STREAM ids of REQUEST_DATA_STREAM -> stream group.
DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    M.MAV_DATA_STREAM_ALL: ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION",
                            "EXTRA1", "EXTRA2", "EXTRA3"),
    M.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_SENS",),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("EXT_STAT",),
    M.MAV_DATA_STREAM_RC_CHANNELS: ("RC_CHAN",),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: ("RAW_CTRL",),
    M.MAV_DATA_STREAM_POSITION: ("POSITION",),
    M.MAV_DATA_STREAM_EXTRA1: ("EXTRA1",),
    M.MAV_DATA_STREAM_EXTRA2: ("EXTRA2",),
    M.MAV_DATA_STREAM_EXTRA3: ("EXTRA3",),
}
#: Every message a boat can stream or send once on MAV_CMD_REQUEST_MESSAGE.
REQUESTABLE = frozenset(STREAM_OF) | INTERVAL_ONLY | {M.MAVLINK_MSG_ID_HEARTBEAT,
                                                      M.MAVLINK_MSG_ID_AUTOPILOT_VERSION}

#: SYS_STATUS bits: the sensors every boat has (always healthy here), those healthy once the
#: position estimate is ready, and Rover's mode-dependent controllers
#: (`GCS_Rover::update_vehicle_sensor_status_flags`).
_ALWAYS_HEALTHY = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_NEED_POSITION = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS
_STABILISED = M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
_NAVIGATING = M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
#: Modes without heading control (`Mode::attitude_stabilized` false).
_UNSTABILISED_MODES = frozenset({RoverMode.MANUAL, RoverMode.HOLD, RoverMode.ACRO})
#: EKF_STATUS_REPORT flags: aligned with GPS (`EKF_ATTITUDE` ... `EKF_PRED_POS_HORIZ_ABS`), and
#: before, attitude and height only in constant-position mode.
_EKF_READY = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_HORIZ_REL
              | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS | M.EKF_PRED_POS_HORIZ_REL
              | M.EKF_PRED_POS_HORIZ_ABS)
_EKF_WAITING = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE
#: EKF3 innovation gates (5 sigma) and its nominal GPS noise (EK3_POSNE_M_NSE, EK3_VELNE_M_NSE).
_GATE_SIGMAS = 5.0
_EKF_POS_NOISE_M = 0.5
_EKF_VEL_NOISE_MPS = 0.3
#: POSITION_TARGET_GLOBAL_INT type_mask of a position-only target (Rover's echo: velocity,
#: acceleration, yaw and yaw rate ignored, and the upper nibble set).
_POSITION_ONLY_MASK = 0xFDF8
#: POSITION_TARGET_LOCAL_NED type_masks: position only; velocity + yaw; velocity + yaw rate.
_LOCAL_POSITION_MASK = 0x0DF8
_LOCAL_VEL_YAW_MASK = 0x09C7
_LOCAL_VEL_YAW_RATE_MASK = 0x05C7
_CHARGE_STATE = {BatteryFailsafe.NONE: M.MAV_BATTERY_CHARGE_STATE_OK,
                 BatteryFailsafe.LOW: M.MAV_BATTERY_CHARGE_STATE_LOW,
                 BatteryFailsafe.CRITICAL: M.MAV_BATTERY_CHARGE_STATE_CRITICAL}
#: The Rover release a boat presents itself as (major, minor, patch), official.
VERSION = (4, 6, 0)
#: ... as AUTOPILOT_VERSION encodes it.
FLIGHT_SW_VERSION = (VERSION[0] << 24) | (VERSION[1] << 16) | (VERSION[2] << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
#: Where ArduPilot puts the first 8 characters of its git hash (AUTOPILOT_VERSION's
#: flight_custom_version, the banner's parentheses): this simulator's name, so that a ground
#: station shows what it is talking to.
BUILD_HASH = "usvswarm"
FIRMWARE_STRING = f"ArduRover V{'.'.join(map(str, VERSION))} ({BUILD_HASH})"


def banner(sysid: int) -> tuple[str, ...]:
    """`GCS_MAVLINK::send_banner` on SITL: the firmware string and the system id (SITL reads
    the host's machine id; a boat here names itself, the same on every run)."""
    return FIRMWARE_STRING, f"usv-swarm SITL boat {sysid}"


CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_FTP)


def _heartbeat_fields(b: RoverAutopilot, now_us: int) -> tuple:
    """HEARTBEAT of one boat: its frame's type, Rover's base mode flags, the mode, and the system
    status its failsafes and mode give."""
    mode = b.mode
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode in MANUAL_INPUT_MODES:
        base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode in AUTOPILOT_MODES:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if b.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if b.gcs_failsafe.triggered or b.ekf_failsafe.active:  # GCS_MAVLINK_Rover::vehicle_system_status
        status = M.MAV_STATE_CRITICAL
    elif mode == RoverMode.HOLD:
        status = M.MAV_STATE_STANDBY
    else:
        status = M.MAV_STATE_ACTIVE
    mav_type = M.MAV_TYPE_SURFACE_BOAT if b.params.get("FRAME_CLASS") == 2 else M.MAV_TYPE_GROUND_ROVER
    return mav_type, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(mode), status, 3


def _heading_cdeg(yaw_rad: float) -> int:
    return int(round(math.degrees(yaw_rad) * 100.0)) % 36000


def _gps_raw_int_fields(b: RoverAutopilot, now_us: int) -> tuple:
    """As SITL's u-blox reaches `AP_GPS::send_mavlink_gps_raw`: an RTK-fixed solution (the
    simulated PVT says carrier solution fixed) with 10 satellites once locked, 3 before;
    HDOP 1.21 and VDOP 2.00; horizontal and vertical accuracy the position noise (SIM_GPS_NOISE,
    which SITL's SIM_GPS_ACC default equals: 300 mm); speed accuracy the velocity noise's,
    sigma per axis times sqrt 2 (SITL derives it from |SIM_GPS_VERR|, 0 by default, as its
    velocity has no noise then); the ellipsoid height the altitude (no undulation); no GPS
    yaw."""
    f, i = b.fleet, b.index
    lat, lon = b.plane.ned_to_latlon_e7(f.est_n_m[i], f.est_e_m[i])
    vn, ve = float(f.est_vn_mps[i]), float(f.est_ve_mps[i])
    cog = _heading_cdeg(math.atan2(ve, vn)) if math.hypot(vn, ve) > 0.1 else 0
    ready = b.position_ready(now_us)
    alt_mm = int(round(b.plane.origin_alt_m * 1000))
    acc_mm = int(round(b.params.get("SIM_GPS_NOISE") * 1000))
    vel_acc_mmps = int(round(math.hypot(b.gps_velocity_sigma_mps, b.gps_velocity_sigma_mps) * 1000))
    return (now_us, M.GPS_FIX_TYPE_RTK_FIXED if ready else M.GPS_FIX_TYPE_NO_FIX,
            int(round(float(lat))), int(round(float(lon))), alt_mm,
            121, 200, int(round(math.hypot(vn, ve) * 100)), cog, 10 if ready else 3,
            alt_mm, acc_mm, acc_mm, vel_acc_mmps, 0, 0)


def sensor_bits(b: RoverAutopilot, now_us: int) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health) as `GCS::update_sensor_status_flags` sets them
    for a rover: IMU, compass and motors always; GPS and AHRS healthy once the position is
    ready; the battery when BATT_MONITOR is set, unhealthy after its failsafe; pre-arm
    checks enabled with ARMING_CHECK, healthy when they pass; heading control in every mode
    but MANUAL/HOLD/ACRO, position control in the autopilot modes. The geofence is healthy
    (`AC_Fence::sys_status_failed` is false with no fence): a GCS reads a missing bit as a
    breach (MAVProxy says "fence breach")."""
    present = _ALWAYS_HEALTHY | _NEED_POSITION | _STABILISED | _NAVIGATING | M.MAV_SYS_STATUS_PREARM_CHECK
    enabled = _ALWAYS_HEALTHY | _NEED_POSITION
    health = _ALWAYS_HEALTHY | M.MAV_SYS_STATUS_GEOFENCE
    ready = b.position_ready(now_us)
    if ready:
        health |= _NEED_POSITION | M.MAV_SYS_STATUS_PREARM_CHECK
    if b.params.get("ARMING_CHECK") != 0:
        enabled |= M.MAV_SYS_STATUS_PREARM_CHECK
    if b.params.get("BATT_MONITOR") != 0:
        present |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        enabled |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        if b.battery_failsafe.monitor.level == BatteryFailsafe.NONE:
            health |= M.MAV_SYS_STATUS_SENSOR_BATTERY
    if b.mode not in _UNSTABILISED_MODES:
        enabled |= _STABILISED
        health |= _STABILISED
    if b.mode in AUTOPILOT_MODES:
        enabled |= _NAVIGATING
        health |= _NAVIGATING
    return present, enabled, health


def _sys_status_fields(b: RoverAutopilot, now_us: int) -> tuple:
    present, enabled, health = sensor_bits(b, now_us)
    voltage_mv, current_ca, remaining = 0, -1, -1
    if b.params.get("BATT_MONITOR") != 0:
        bat, i = b.fleet.battery, b.index
        voltage_mv = int(round(float(bat.voltage_v[i]) * 1000))
        current_ca = int(round(float(bat.current_a[i]) * 100))
        remaining = bat.remaining_pct(i)
    return (present, enabled, health, 0, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def battery_status(b: RoverAutopilot, now_us: int):
    """First battery as `GCS_MAVLINK::send_battery_status`: the whole pack voltage in cell 1
    (no cell monitoring), the others unused; current cA, consumed mAh and hJ; remaining %;
    charge state from the failsafe level."""
    if b.params.get("BATT_MONITOR") == 0:
        return None
    bat, i = b.fleet.battery, b.index
    cells = [min(int(round(float(bat.voltage_v[i]) * 1000)), 65534)] + [65535] * 9
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_UNKNOWN, M.MAV_BATTERY_TYPE_UNKNOWN, 32767, cells,
        int(round(float(bat.current_a[i]) * 100)), int(round(float(bat.consumed_mah[i]))),
        int(round(float(bat.consumed_wh[i]) * 36)), bat.remaining_pct(i), 0,
        _CHARGE_STATE[b.battery_failsafe.monitor.level], [0, 0, 0, 0], 0, 0)


def _ekf_status_report_fields(b: RoverAutopilot, now_us: int) -> tuple:
    """`NavEKF3_core::send_status_report`: flags, and the square roots of the innovation test
    ratios (1 = at the gate) for velocity and horizontal position, from the estimate's error
    against the EKF's nominal GPS noise; height and compass ratios are 0 (not modelled)."""
    f, i = b.fleet, b.index
    if not b.position_ready(now_us):
        return (_EKF_WAITING, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    d = f.dyn
    pos_err = math.hypot(float(f.est_n_m[i] - d.north_m[i]), float(f.est_e_m[i] - d.east_m[i]))
    vel_err = math.hypot(float(f.est_vn_mps[i] - d.vn_mps[i]), float(f.est_ve_mps[i] - d.ve_mps[i]))
    return (_EKF_READY, vel_err / (_GATE_SIGMAS * _EKF_VEL_NOISE_MPS), pos_err / (_GATE_SIGMAS * _EKF_POS_NOISE_M),
            0.0, 0.0, 0.0, 0.0)


def nav_controller_output(b: RoverAutopilot, now_us: int):
    """`GCS_MAVLINK_Rover::send_nav_controller_output`, sent only in the autopilot modes:
    nav_bearing = the heading the controller steers to, target_bearing = bearing to the
    destination (deg, 0..359 as `AR_WPNav` wraps them; a boat backing to it, DO_SET_REVERSE,
    reports the bearing for both, its bow pointing the other way), wp_dist (m), aspd_error = target speed
    - speed (m/s), xtrack_error = distance off the leg (m, + right of it); without a
    destination (`ModeGuided::nav_bearing`/`wp_bearing`) a heading target's nav_bearing is
    its heading (-180..180), everything else 0."""
    if b.mode not in AUTOPILOT_MODES:
        return None
    f, i = b.fleet, b.index
    ctl = f.ctl
    kind = int(ctl.kind[i])
    n, e = float(f.est_n_m[i]), float(f.est_e_m[i])
    speed_err = float(ctl.speed_slewed_mps[i] - f.dyn.surge_mps[i])
    if kind in (TargetKind.WAYPOINT, TargetKind.LOITER):
        dn, de = float(ctl.point_n_m[i]) - n, float(ctl.point_e_m[i]) - e
        bearing = math.degrees(math.atan2(de, dn))
        dist = math.hypot(dn, de)
        xtrack = b.crosstrack_m() if kind == TargetKind.WAYPOINT else 0.0
        bearing_deg = int(round(bearing)) % 360
        return M.MAVLink_nav_controller_output_message(0.0, 0.0, bearing_deg, bearing_deg,
                                                       min(int(round(dist)), 65535), 0.0, speed_err, xtrack)
    heading = 0
    if kind == TargetKind.HEADING_SPEED:
        heading = int(round(math.degrees(float(wrap_pi(ctl.heading_rad[i])))))
    return M.MAVLink_nav_controller_output_message(0.0, 0.0, heading, 0, 0, 0.0, speed_err, 0.0)


def position_target_global_int(b: RoverAutopilot, now_us: int):
    """The destination Rover's mode is driving to (`get_desired_location`: GUIDED or AUTO
    waypoint, RTL home, loiter point), MAV_FRAME_GLOBAL, altitude AMSL."""
    target = b.desired_location_ne()
    if target is None:
        return None
    lat, lon = b.plane.ned_to_latlon_e7(*target)
    return M.MAVLink_position_target_global_int_message(
        now_us // 1000, M.MAV_FRAME_GLOBAL, _POSITION_ONLY_MASK, int(round(float(lat))),
        int(round(float(lon))), b.home_alt_mm / 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def position_target_local_ned(b: RoverAutopilot, now_us: int):
    """The active GUIDED target in LOCAL_NED from the EKF origin: a position (velocity and
    yaw ignored), or a heading and speed (velocity along the heading, yaw), or a turn rate
    and speed (velocity along the current heading, yaw rate). None outside GUIDED."""
    if b.mode != RoverMode.GUIDED:
        return None
    f, i = b.fleet, b.index
    ctl = f.ctl
    kind = int(ctl.kind[i])
    if kind in (TargetKind.WAYPOINT, TargetKind.LOITER):
        return M.MAVLink_position_target_local_ned_message(
            now_us // 1000, M.MAV_FRAME_LOCAL_NED, _LOCAL_POSITION_MASK, float(ctl.point_n_m[i]) - b.origin_n_m,
            float(ctl.point_e_m[i]) - b.origin_e_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    speed = float(ctl.speed_mps[i])
    if kind == TargetKind.HEADING_SPEED:
        yaw = float(ctl.heading_rad[i])
        return M.MAVLink_position_target_local_ned_message(
            now_us // 1000, M.MAV_FRAME_LOCAL_NED, _LOCAL_VEL_YAW_MASK, 0.0, 0.0, 0.0, speed * math.cos(yaw),
            speed * math.sin(yaw), 0.0, 0.0, 0.0, 0.0, float(wrap_pi(yaw)), 0.0)
    if kind == TargetKind.TURN_RATE_SPEED:
        yaw = float(f.dyn.yaw_rad[i])
        return M.MAVLink_position_target_local_ned_message(
            now_us // 1000, M.MAV_FRAME_LOCAL_NED, _LOCAL_VEL_YAW_RATE_MASK, 0.0, 0.0, 0.0, speed * math.cos(yaw),
            speed * math.sin(yaw), 0.0, 0.0, 0.0, 0.0, 0.0, float(ctl.turn_rate_rps[i]))
    return None


def _servo_output_raw_fields(b: RoverAutopilot, now_us: int) -> tuple:
    """Outputs 1..16 (port 0) from the boat model's actuators through SERVOn_* (`servo`),
    and the outputs DO_SET_SERVO set."""
    pwm = pwm_outputs(b.params, b.fleet.actuator_outputs(b.index), b.servo_pwm)
    return (now_us & 0xFFFFFFFF, 0, *pwm)


def home_position(b: RoverAutopilot, now_us: int):
    """Home (lat, lon, alt AMSL) and its offset from the EKF origin (x, y, z NED, m)."""
    lat, lon = b.plane.ned_to_latlon_e7(b.home_n_m, b.home_e_m)
    return M.MAVLink_home_position_message(int(round(float(lat))), int(round(float(lon))),
                                           b.home_alt_mm, b.home_n_m - b.origin_n_m,
                                           b.home_e_m - b.origin_e_m, 0.0, [1.0, 0.0, 0.0, 0.0],
                                           0.0, 0.0, 0.0, now_us)


def gps_global_origin(b: RoverAutopilot, now_us: int):
    """The EKF origin (lat, lon, alt AMSL mm), once there is a position estimate (before,
    `send_gps_global_origin` has no origin and sends nothing)."""
    if not b.position_ready(now_us):
        return None
    lat, lon = b.plane.ned_to_latlon_e7(b.origin_n_m, b.origin_e_m)
    return M.MAVLink_gps_global_origin_message(int(round(float(lat))), int(round(float(lon))),
                                               int(round(b.plane.origin_alt_m * 1000)), now_us)


def extended_sys_state(b: RoverAutopilot, now_us: int):
    """Rover overrides neither `vtol_state` nor `landed_state`: both UNDEFINED."""
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, M.MAV_LANDED_STATE_UNDEFINED)


def attitude_quaternion(b: RoverAutopilot, now_us: int):
    """ATTITUDE as a quaternion (w, x, y, z): a level hull, turned by its yaw about down;
    body rates as ATTITUDE's; no representation offset (all zeros, as ArduPilot sends)."""
    i, d = b.index, b.fleet.dyn
    half_yaw = float(d.yaw_rad[i]) / 2
    return M.MAVLink_attitude_quaternion_message(now_us // 1000, math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw),
                                                 0.0, 0.0, float(d.yaw_rate_rps[i]), [0.0] * 4)


def autopilot_version(b: RoverAutopilot, now_us: int):
    return M.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0,
                                               list(BUILD_HASH.encode()), [0] * 8, [0] * 8, 0, 0,
                                               b.sysid, [0] * 18)


# ---------------------------------------------------------------------------------------
# Batched builders: the hot streams as columns for many boats at once (one numpy expression a
# field), encoded by `bridge.mavlink_batch`; a single message is a one-boat batch.


def _boat_index(boats: list[RoverAutopilot]) -> np.ndarray:
    return np.fromiter((b.index for b in boats), dtype=np.intp, count=len(boats))


def global_position_int_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    b0 = boats[0]
    f = b0.fleet
    lat, lon, vx, vy, hdg = _position_rows(f.est_n_m, f.est_e_m, f.est_vn_mps, f.est_ve_mps, f.dyn.yaw_rad,
                                           _boat_index(boats), *b0.plane.e7_terms())
    alt_mm = int(round(b0.plane.origin_alt_m * 1000))
    home_alt = np.fromiter((b.home_alt_mm for b in boats), dtype=np.int64, count=len(boats))
    return {"time_boot_ms": now_us // 1000, "lat": lat, "lon": lon, "alt": alt_mm, "relative_alt": alt_mm - home_alt,
            "vx": vx, "vy": vy, "vz": 0, "hdg": hdg}


@kernel
def _position_rows(est_n_m, est_e_m, est_vn_mps, est_ve_mps, yaw_rad, idx, lat_e7_0, lon_e7_0, lon_m):
    """GLOBAL_POSITION_INT's values of the boats `idx`, before the wire's casts, in one pass
    (the position stream's every tick): latitude and longitude (1e-7 deg, `latlon_e7`) and
    the velocity (cm/s, held to int16) rounded half to even, and the heading in centidegrees
    0..35999. The operations of numpy's array expressions for them, in the same order (a
    test holds them to the bit)."""
    n = len(idx)
    lat, lon, vx, vy, hdg = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        i = idx[k]
        la, lo = latlon_e7(est_n_m[i], est_e_m[i], lat_e7_0, lon_e7_0, lon_m)
        lat[k], lon[k] = np.rint(la), np.rint(lo)
        vx[k] = clamp(np.rint(est_vn_mps[i] * 100.0), -32768.0, 32767.0)
        vy[k] = clamp(np.rint(est_ve_mps[i] * 100.0), -32768.0, 32767.0)
        hdg[k] = np.rint(np.degrees(yaw_rad[i]) * 100.0) % 36000.0
    return lat, lon, vx, vy, hdg


def local_position_ned_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    """From the EKF origin (`send_local_position`: `get_relative_position_NED_origin`), which
    stays where the boat booted when a GCS moves home."""
    f, i = boats[0].fleet, _boat_index(boats)
    origin_n = np.fromiter((b.origin_n_m for b in boats), dtype=float, count=len(boats))
    origin_e = np.fromiter((b.origin_e_m for b in boats), dtype=float, count=len(boats))
    return {"time_boot_ms": now_us // 1000, "x": f.est_n_m[i] - origin_n, "y": f.est_e_m[i] - origin_e, "z": 0.0,
            "vx": f.est_vn_mps[i], "vy": f.est_ve_mps[i], "vz": 0.0}


def attitude_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    d, i = boats[0].fleet.dyn, _boat_index(boats)
    return {"time_boot_ms": now_us // 1000, "roll": 0.0, "pitch": 0.0, "yaw": d.yaw_rad[i], "rollspeed": 0.0,
            "pitchspeed": 0.0, "yawspeed": d.yaw_rate_rps[i]}


def vfr_hud_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    b0 = boats[0]
    f, i = b0.fleet, _boat_index(boats)
    gs = np.hypot(f.est_vn_mps[i], f.est_ve_mps[i])
    return {"airspeed": gs, "groundspeed": gs, "heading": np.mod(np.rint(np.degrees(f.dyn.yaw_rad[i])), 360),
            "throttle": np.rint(np.abs(f.dyn.throttle[i]) * 100), "alt": b0.plane.origin_alt_m, "climb": 0.0}


def mission_current_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    """`send_mission_current`: current item, total items excluding home, mission state, and
    mission_mode 1 while the mode flies the mission (AUTO)."""
    n = len(boats)
    return {"seq": np.fromiter((b.mission.current_seq for b in boats), dtype=np.int64, count=n),
            "total": np.fromiter((max(len(b.mission.items) - 1, 0) for b in boats), dtype=np.int64, count=n),
            "mission_state": np.fromiter((b.mission.state(b.mode) for b in boats), dtype=np.int64, count=n),
            "mission_mode": np.fromiter((b.mode == RoverMode.AUTO for b in boats), dtype=np.int64, count=n)}


def system_time_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    epoch_us = np.fromiter((int(b.epoch_unix_s * 1e6) for b in boats), dtype=np.int64, count=len(boats))
    return {"time_unix_usec": epoch_us + now_us, "time_boot_ms": now_us // 1000}


#: RC_CHANNELS as `send_rc_channels` fills it with no RC receiver: no valid channels, every
#: input 0, RSSI 255 (unknown). Boats are driven over MAVLink only.
_NO_RC = {"chancount": 0, **{f"chan{k}_raw": 0 for k in range(1, 19)}, "rssi": 255}


def rc_channels_rows(boats: list[RoverAutopilot], now_us: int) -> dict:
    return {"time_boot_ms": now_us // 1000, **_NO_RC}


def _per_boat(msgid: int, fields):
    """A row builder from `fields(boat, now_us)`, one boat's field values in the message's
    field order: for messages whose values take per-boat Python (branches, parameters,
    `math` on floats, which numpy's array functions need not round alike), still encoded
    for all boats at once, without a pymavlink object per boat."""
    names = MESSAGE_CLASSES[msgid].fieldnames

    def rows(boats: list[RoverAutopilot], now_us: int) -> dict:
        return {name: np.array(column) for name, column in zip(names, zip(*[fields(b, now_us) for b in boats]))}
    return rows


#: Streamed messages built for many boats at once (each also serves a single request).
ROW_BUILDERS = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int_rows,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned_rows,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude_rows,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud_rows,
    M.MAVLINK_MSG_ID_HEARTBEAT: _per_boat(M.MAVLINK_MSG_ID_HEARTBEAT, _heartbeat_fields),
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current_rows,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time_rows,
    M.MAVLINK_MSG_ID_RC_CHANNELS: rc_channels_rows,
    M.MAVLINK_MSG_ID_SYS_STATUS: _per_boat(M.MAVLINK_MSG_ID_SYS_STATUS, _sys_status_fields),
    M.MAVLINK_MSG_ID_GPS_RAW_INT: _per_boat(M.MAVLINK_MSG_ID_GPS_RAW_INT, _gps_raw_int_fields),
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: _per_boat(M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, _ekf_status_report_fields),
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _per_boat(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, _servo_output_raw_fields),
}


def message_of_row(msgid: int, columns: dict, row: int = 0):
    """The pymavlink message of one row of a batch (for a signed port or a single request)."""
    cls = MESSAGE_CLASSES[msgid]
    layout = batch_layout(msgid)
    values = {}
    for name in cls.fieldnames:
        v = np.asarray(columns[name])
        v = v[row] if v.ndim else v
        values[name] = np.asarray(v).astype(layout.dtype[name]).item()
    return cls(**values)


def _one(msgid: int):
    return lambda b, now_us: message_of_row(msgid, ROW_BUILDERS[msgid]([b], now_us))


BUILDERS = {
    **{msgid: _one(msgid) for msgid in ROW_BUILDERS},
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
}
