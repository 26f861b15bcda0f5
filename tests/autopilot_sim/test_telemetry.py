"""Rover's status telemetry over real sockets, decoded by pymavlink: stream groups and rates,
EKF status, navigation output, GUIDED target echo, servo outputs, battery and its failsafe,
home and mission progress."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim import telemetry
from autopilot_sim.modes import RoverMode
from autopilot_sim.params import ParamTable, build_specs
from autopilot_sim.scenario import BoatConfig, EnvironmentConfig
from autopilot_sim.servo import ServoFunction, pwm_outputs
from bridge.geodesy import LocalTangentPlane
from bridge.mavlink_batch import FrameBlock
from bridge.mavlink_codec import MavlinkEncoder
from tests.autopilot_sim.conftest import Rig, make_host
from tests.autopilot_sim.helpers import (
    POS_ONLY,
    arm,
    command,
    fly,
    guided_armed,
    last,
    set_mode,
    texts,
    upload_mission,
)
from tests.mavclient import MavClient, run_until

EKF_READY = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS
             | M.EKF_PRED_POS_HORIZ_ABS)


def _rig(boats=(), **fleet) -> Rig:
    host = make_host(boats=boats, **fleet)
    return Rig(host, MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1])))


def _close(rig: Rig) -> None:
    rig.client.close()
    rig.host.close()


def _count(rig: Rig, seconds: float) -> dict[str, int]:
    rig.client.clear()
    rig.host.run_for(seconds)
    rig.client.poll()
    out: dict[str, int] = {}
    for m in rig.client.received:
        out[m.get_type()] = out.get(m.get_type(), 0) + 1
    return out


def _stream(rig: Rig, stream_id: int, rate_hz: int) -> None:
    c = rig.client
    c.send(c.mav.request_data_stream_encode(1, 1, stream_id, rate_hz, 1))
    rig.host.run_for(0.1)


def _param(rig: Rig, name: str, value: float) -> None:
    c = rig.client
    c.send(c.mav.param_set_encode(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    assert run_until(rig.host, [c], lambda: any(p.param_id == name and p.param_value == value
                                                for p in c.of_type("PARAM_VALUE")), 1.0)


def _goto(rig: Rig, north_m: float, east_m: float) -> None:
    c = rig.client
    c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, north_m,
                                                      east_m, 0, 0, 0, 0, 0, 0, 0, 0, 0))


def test_messages_arrive_in_their_groups_at_their_rates(tcp_rig):
    rig = tcp_rig
    counts = _count(rig, 5.0)
    for name in ("SYS_STATUS", "EKF_STATUS_REPORT", "BATTERY_STATUS", "SERVO_OUTPUT_RAW", "RC_CHANNELS"):
        assert 4 <= counts.get(name, 0) <= 6, (name, counts)  # Rover's default 1 Hz
    # Not navigating (MANUAL): no navigation output and no target, as Rover.
    assert "NAV_CONTROLLER_OUTPUT" not in counts and "POSITION_TARGET_GLOBAL_INT" not in counts
    assert "HOME_POSITION" not in counts and "POSITION_TARGET_LOCAL_NED" not in counts
    _stream(rig, M.MAV_DATA_STREAM_EXTRA3, 4)
    _stream(rig, M.MAV_DATA_STREAM_RC_CHANNELS, 5)
    counts = _count(rig, 5.0)
    for name, want in (("EKF_STATUS_REPORT", 20), ("BATTERY_STATUS", 20), ("SYSTEM_TIME", 20),
                       ("SERVO_OUTPUT_RAW", 25), ("RC_CHANNELS", 25), ("SYS_STATUS", 5)):
        assert abs(counts.get(name, 0) - want) <= 1, (name, counts)
    guided_armed(rig)
    _goto(rig, 200, 0)
    _stream(rig, M.MAV_DATA_STREAM_EXTENDED_STATUS, 2)
    counts = _count(rig, 5.0)
    for name in ("NAV_CONTROLLER_OUTPUT", "POSITION_TARGET_GLOBAL_INT", "SYS_STATUS", "GPS_RAW_INT"):
        assert abs(counts.get(name, 0) - 10) <= 1, (name, counts)
    rc = last(rig, "RC_CHANNELS")
    assert rc.chancount == 0 and rc.chan1_raw == 0 and rc.rssi == 255  # no RC receiver


def test_ekf_status_and_sensor_health_go_healthy_when_position_is_ready():
    rig = _rig(boats=[BoatConfig(position_ready_s=4.0)], gps_sigma_m=0.3)
    try:
        rig.host.run_for(2.0)
        ekf, sysst = last(rig, "EKF_STATUS_REPORT"), last(rig, "SYS_STATUS")
        assert ekf.flags & M.EKF_CONST_POS_MODE and not ekf.flags & M.EKF_POS_HORIZ_ABS
        assert ekf.pos_horiz_variance == 0.0
        gps_ahrs = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS
        assert sysst.onboard_control_sensors_present & gps_ahrs == gps_ahrs
        assert not sysst.onboard_control_sensors_health & gps_ahrs
        assert not sysst.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        assert run_until(rig.host, [rig.client], lambda: last(rig, "EKF_STATUS_REPORT").flags & EKF_READY
                         == EKF_READY, 4.0)
        assert rig.host.now_us >= 4_000_000
        rig.host.run_for(1.5)
        ekf, sysst = last(rig, "EKF_STATUS_REPORT"), last(rig, "SYS_STATUS")
        assert not ekf.flags & M.EKF_CONST_POS_MODE
        assert 0.0 < ekf.pos_horiz_variance < 1.0 and 0.0 <= ekf.velocity_variance < 1.0
        assert sysst.onboard_control_sensors_health & gps_ahrs == gps_ahrs
        assert sysst.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        # MANUAL: no heading or position control; GUIDED enables both.
        nav = M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        assert not sysst.onboard_control_sensors_enabled & nav
        assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
        rig.host.run_for(1.1)
        assert last(rig, "SYS_STATUS").onboard_control_sensors_health & nav == nav
    finally:
        _close(rig)


def test_nav_output_and_target_echo_while_driving_to_a_guided_position(tcp_rig):
    rig = tcp_rig
    guided_armed(rig)
    _stream(rig, M.MAV_DATA_STREAM_EXTENDED_STATUS, 5)
    command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 200_000)
    _goto(rig, 40, 30)
    rig.client.clear()
    rig.host.run_for(1.0)
    first = last(rig, "NAV_CONTROLLER_OUTPUT")
    assert abs(first.wp_dist - 50) <= 3 and abs(first.target_bearing - 37) <= 3
    assert abs(first.nav_bearing - first.target_bearing) <= 1 and abs(first.xtrack_error) < 1.0
    local = last(rig, "POSITION_TARGET_LOCAL_NED")
    assert (local.x, local.y, local.type_mask) == (40.0, 30.0, POS_ONLY)
    glob = last(rig, "POSITION_TARGET_GLOBAL_INT")
    assert glob.coordinate_frame == M.MAV_FRAME_GLOBAL and glob.type_mask & 0x0DF8 == 0x0DF8
    # The echoed global target is the setpoint: 40 m N, 30 m E of the boat's origin.
    pos = last(rig, "GLOBAL_POSITION_INT")
    lp = last(rig, "LOCAL_POSITION_NED")
    dn = (glob.lat_int - pos.lat) * 0.011131884502145034 + lp.x
    de = (glob.lon_int - pos.lon) * 0.011131884502145034 * math.cos(math.radians(pos.lat / 1e7)) + lp.y
    assert abs(dn - 40) < 0.5 and abs(de - 30) < 0.5
    rig.host.run_for(12.0)
    rig.client.poll()
    dists = [m.wp_dist for m in rig.client.of_type("NAV_CONTROLLER_OUTPUT")]
    # Shrinking all the way in; once inside WP_RADIUS the boat loiters at its stopping point,
    # a few metres on.
    arrived = next(k for k, d in enumerate(dists) if d <= 2)
    assert all(b <= a + 1 for a, b in zip(dists[:arrived], dists[1:arrived + 1]))
    assert dists[-1] <= 3 and max(dists[arrived:]) <= 6
    # Velocity setpoints: no destination (no global target), the local echo carries them.
    fly(rig, 1.0, 0.0, 2.0)
    rig.client.clear()
    fly(rig, 1.0, 0.0, 2.0)
    local = last(rig, "POSITION_TARGET_LOCAL_NED")
    assert abs(local.vx) < 1e-3 and abs(local.vy - 2.0) < 1e-3 and abs(local.yaw - math.pi / 2) < 1e-3
    assert not rig.client.of_type("POSITION_TARGET_GLOBAL_INT")
    assert abs(last(rig, "NAV_CONTROLLER_OUTPUT").nav_bearing - 90) <= 1


def test_crosstrack_error_is_positive_right_of_the_leg():
    rig = _rig(environment=EnvironmentConfig(current_east_mps=0.6))
    try:
        guided_armed(rig)
        _stream(rig, M.MAV_DATA_STREAM_EXTENDED_STATUS, 5)
        _goto(rig, 80, 0)  # a leg due north; the current sets the boat east, to its right
        rig.host.run_for(6.0)
        rig.client.poll()
        xtrack = [m.xtrack_error for m in rig.client.of_type("NAV_CONTROLLER_OUTPUT")]
        assert max(xtrack) > 0.3 and min(xtrack) > -0.1
    finally:
        _close(rig)


def test_servo_outputs_follow_throttle_and_steering_through_servo_functions(tcp_rig):
    rig = tcp_rig
    _stream(rig, M.MAV_DATA_STREAM_RC_CHANNELS, 10)
    _stream(rig, M.MAV_DATA_STREAM_EXTRA2, 10)
    rig.host.run_for(0.5)
    s = last(rig, "SERVO_OUTPUT_RAW")
    assert (s.servo1_raw, s.servo3_raw, s.servo2_raw, s.servo16_raw) == (1500, 1500, 0, 0)  # disarmed
    guided_armed(rig)
    throttles = []
    for _ in range(4):
        fly(rig, 0.5, 3.0, 0.0)
        throttles.append(last(rig, "SERVO_OUTPUT_RAW").servo3_raw)
    vfr = last(rig, "VFR_HUD")
    assert throttles[0] > 1550 and throttles[-1] <= 1900
    assert abs((throttles[-1] - 1500) / 400 * 100 - vfr.throttle) <= 3  # same throttle as VFR_HUD
    fly(rig, 0.6, 0.0, 3.0)  # turn to the east: right, steering above trim
    assert last(rig, "SERVO_OUTPUT_RAW").servo1_raw > 1600
    _param(rig, "SERVO3_REVERSED", 1)
    _param(rig, "SERVO5_FUNCTION", 70)
    fly(rig, 0.3, 0.0, 3.0)
    s = last(rig, "SERVO_OUTPUT_RAW")
    assert s.servo3_raw < 1500 and s.servo5_raw > 1500 and s.servo3_raw + s.servo5_raw == 3000
    # A skid-steer output the motorboat model does not provide is not driven.
    _param(rig, "SERVO1_FUNCTION", 73)
    rig.host.run_for(0.3)
    assert last(rig, "SERVO_OUTPUT_RAW").servo1_raw == 0


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.integers(800, 1400), st.integers(1600, 2200),
       st.booleans())
def test_pwm_mapping_stays_in_range_and_is_monotonic(left, right, lo, hi, reversed_):
    params = ParamTable(build_specs(1, {a: 1.0 for a in ("max_speed_mps", "thrust_accel_mps2",
                                                        "throttle_tau_s", "reverse_thrust_ratio",
                                                        "max_turn_rate_dps", "yaw_tau_s",
                                                        "min_turn_radius_m", "wind_drift_ratio")}, 0.0, 5.0))
    params.set("SERVO1_FUNCTION", ServoFunction.THROTTLE_LEFT)
    params.set("SERVO3_FUNCTION", ServoFunction.THROTTLE_RIGHT)
    params.set("SERVO3_MIN", lo)
    params.set("SERVO3_MAX", hi)
    params.set("SERVO3_REVERSED", int(reversed_))
    pwm = pwm_outputs(params, {ServoFunction.THROTTLE_LEFT: left, ServoFunction.THROTTLE_RIGHT: right})
    assert lo <= pwm[2] <= hi and 1100 <= pwm[0] <= 1900 and pwm[1] == 0
    more = pwm_outputs(params, {ServoFunction.THROTTLE_RIGHT: min(right + 0.1, 1.0)})[2]
    assert (more <= pwm[2]) if reversed_ else (more >= pwm[2])
    assert pwm_outputs(params, {ServoFunction.THROTTLE_RIGHT: 0.0})[2] == 1500


def test_battery_sags_under_throttle_recovers_at_rest_and_drains(tcp_rig):
    rig = tcp_rig
    _stream(rig, M.MAV_DATA_STREAM_EXTRA3, 5)
    rig.host.run_for(0.5)
    rest = last(rig, "BATTERY_STATUS")
    assert rest.battery_function == M.MAV_BATTERY_FUNCTION_UNKNOWN and rest.voltages[1] == 65535
    assert 12.5 < rest.voltages[0] / 1000 <= 12.6 and rest.battery_remaining == 100
    guided_armed(rig)
    fly(rig, 6.0, 5.0, 0.0)
    load = last(rig, "BATTERY_STATUS")
    assert load.current_battery > rest.current_battery + 1000  # > 10 A more, in cA
    assert load.voltages[0] < rest.voltages[0] - 200  # sagged by more than 0.2 V
    assert load.current_consumed > rest.current_consumed and load.energy_consumed > 0
    sysst = last(rig, "SYS_STATUS")
    assert abs(sysst.voltage_battery - load.voltages[0]) < 100 and sysst.battery_remaining <= 100
    assert sysst.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    set_mode(rig, 4)  # HOLD: motors off, the voltage recovers but the charge stays used
    rig.host.run_for(3.0)
    after = last(rig, "BATTERY_STATUS")
    assert after.voltages[0] > load.voltages[0] + 200 and after.voltages[0] < rest.voltages[0]
    assert after.current_consumed >= load.current_consumed


def test_capacity_drains_to_a_lower_remaining_percentage():
    rig = _rig(boats=[BoatConfig(params={"BATT_CAPACITY": 100})])
    try:
        guided_armed(rig)
        fly(rig, 6.0, 5.0, 0.0)
        bs = last(rig, "BATTERY_STATUS")
        assert 30 <= bs.current_consumed <= 70 and 30 <= bs.battery_remaining <= 70
        assert bs.battery_remaining == last(rig, "SYS_STATUS").battery_remaining
    finally:
        _close(rig)


def test_low_then_critical_battery_failsafe_takes_rovers_actions():
    params = {"BATT_CAPACITY": 60, "BATT_LOW_MAH": 50, "BATT_CRT_MAH": 40, "BATT_FS_LOW_ACT": 1,
              "BATT_FS_CRT_ACT": 2}
    rig = _rig(boats=[BoatConfig(params=params)])
    try:
        rig.host.run_for(20.0)  # idle current while disarmed: no failsafe when disarmed
        assert not any(t.startswith("Battery") for t in texts(rig))
        guided_armed(rig)
        fly(rig, 0.5, 5.0, 0.0)
        hb = lambda: rig.client.of_type("HEARTBEAT")  # noqa: E731
        assert run_until(rig.host, [rig.client], lambda: hb()[-1].custom_mode == 11, 10.0)
        low = [t for t in texts(rig) if t.startswith("Battery 1 is low")]
        assert len(low) == 1 and low[0].endswith(" mAh") and "V used " in low[0]
        rig.host.run_for(1.1)
        assert last(rig, "BATTERY_STATUS").charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
        assert not last(rig, "SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
        assert run_until(rig.host, [rig.client], lambda: hb()[-1].custom_mode == 4, 20.0)
        assert any(t.startswith("Battery 1 is critical") for t in texts(rig))
        rig.host.run_for(1.1)
        assert last(rig, "BATTERY_STATUS").charge_state == M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    finally:
        _close(rig)


def test_voltage_failsafe_waits_for_the_low_timer_and_can_use_resting_voltage():
    # 12.45 V is crossed only under load (sag ~0.5 V at full throttle), never at rest.
    params = {"BATT_LOW_VOLT": 12.45, "BATT_LOW_TIMER": 3, "BATT_FS_LOW_ACT": 2, "BATT_FS_VOLTSRC": 1}
    rig = _rig(boats=[BoatConfig(params=params)])
    try:
        guided_armed(rig)
        fly(rig, 6.0, 5.0, 0.0)
        assert not any(t.startswith("Battery") for t in texts(rig))  # resting voltage is high
        _param(rig, "BATT_FS_VOLTSRC", 0)
        start = rig.host.now_us
        fly(rig, 2.0, 5.0, 0.0)
        assert not any(t.startswith("Battery") for t in texts(rig))  # below, but not for 3 s
        hb = lambda: rig.client.of_type("HEARTBEAT")  # noqa: E731
        assert run_until(rig.host, [rig.client], lambda: hb()[-1].custom_mode == 4, 3.0)
        assert rig.host.now_us - start >= 3_000_000
        assert any(t.startswith("Battery 1 is low") for t in texts(rig))
    finally:
        _close(rig)


def test_home_position_on_request_streamed_by_interval_and_after_set_home(tcp_rig):
    rig = tcp_rig
    rig.host.run_for(3.0)
    rig.client.poll()
    assert not rig.client.of_type("HOME_POSITION")
    assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    home = last(rig, "HOME_POSITION")
    pos = last(rig, "GLOBAL_POSITION_INT")
    assert (home.latitude, home.longitude, home.x, home.y) == (pos.lat, pos.lon, 0.0, 0.0)
    assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION,
                   500_000).result == M.MAV_RESULT_ACCEPTED
    assert abs(_count(rig, 5.0).get("HOME_POSITION", 0) - 10) <= 1
    command(rig, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert last(rig, "MESSAGE_INTERVAL").interval_us == 500_000
    guided_armed(rig)
    fly(rig, 5.0, 0.0, 3.0)
    command(rig, M.MAV_CMD_DO_SET_HOME, 1)
    rig.client.poll()
    sent = len(rig.client.of_type("LOCAL_POSITION_NED"))
    rig.host.run_for(1.1)
    home, lp = last(rig, "HOME_POSITION"), rig.client.of_type("LOCAL_POSITION_NED")[sent]
    # both from the EKF origin (where the boat booted), which a new home does not move: the
    # boat, going on east at 3 m/s, is less than a second's way past its new home
    assert home.y > 10 and 0 <= lp.y - home.y < 3.5 and abs(home.x - lp.x) < 1


def test_mission_current_follows_the_mission(tcp_rig):
    rig = tcp_rig
    assert upload_mission(rig, [(15, 0), (15, 15)]) == M.MAV_MISSION_ACCEPTED
    rig.host.run_for(1.1)
    mc = last(rig, "MISSION_CURRENT")
    assert (mc.seq, mc.total, mc.mission_state, mc.mission_mode) == (1, 2, M.MISSION_STATE_NOT_STARTED, 0)
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED and set_mode(rig, 10).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(1.1)
    mc = last(rig, "MISSION_CURRENT")
    assert (mc.seq, mc.mission_state, mc.mission_mode) == (1, M.MISSION_STATE_ACTIVE, 1)
    c = rig.client
    assert run_until(rig.host, [c], lambda: c.of_type("MISSION_ITEM_REACHED"), 30.0)
    rig.host.run_for(0.05)
    assert last(rig, "MISSION_CURRENT").seq == 2  # sent at once on the change
    assert run_until(rig.host, [c], lambda: len(c.of_type("MISSION_ITEM_REACHED")) == 2, 30.0)
    rig.host.run_for(1.1)
    mc = last(rig, "MISSION_CURRENT")
    assert mc.mission_state == M.MISSION_STATE_COMPLETE and mc.mission_mode == 0  # HOLD


def test_a_lower_ranked_critical_action_does_not_undo_a_low_battery_hold():
    params = {"BATT_CAPACITY": 60, "BATT_LOW_MAH": 55, "BATT_CRT_MAH": 50, "BATT_FS_LOW_ACT": 2,
              "BATT_FS_CRT_ACT": 1}
    rig = _rig(boats=[BoatConfig(params=params)])
    try:
        guided_armed(rig)
        hb = lambda: rig.client.of_type("HEARTBEAT")  # noqa: E731
        fly(rig, 0.5, 5.0, 0.0)
        assert run_until(rig.host, [rig.client], lambda: hb()[-1].custom_mode == 4, 10.0)
        assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
        c = rig.client
        assert run_until(rig.host, [c], lambda: any(t.startswith("Battery 1 is critical") for t in texts(rig)),
                         30.0)
        rig.host.run_for(0.5)
        assert hb()[-1].custom_mode == 15  # RTL ranks below HOLD: not taken
    finally:
        _close(rig)


def test_battery_and_status_telemetry_are_deterministic():
    def run() -> list[tuple]:
        rig = _rig(gps_sigma_m=0.3)
        try:
            _stream(rig, M.MAV_DATA_STREAM_EXTRA3, 5)
            guided_armed(rig)
            fly(rig, 3.0, 4.0, 1.0)
            return [(m.get_type(), m.get_payload()) for m in rig.client.received
                    if m.get_type() in ("BATTERY_STATUS", "EKF_STATUS_REPORT", "SERVO_OUTPUT_RAW")]
        finally:
            _close(rig)
    first = run()
    assert len(first) > 20 and first == run()


def test_a_batch_gives_each_boat_the_frame_of_its_own_message():
    """Every message built for many boats at once (`telemetry.ROW_BUILDERS`) gives each boat
    of a mixed batch - HOLD, GUIDED and armed, a ground-rover frame, moving or not, its own
    epoch - the frame its own message encodes to, and pymavlink reads the boat's values back."""
    host = make_host(boats=(BoatConfig(), BoatConfig(params={"FRAME_CLASS": 1}), BoatConfig(east_m=30.0)))
    host.run_for(2.0)
    a, rover, b = host.boats
    assert b.set_mode(RoverMode.GUIDED) and b.arm(force=True)[0]
    b.guide_heading_and_speed(0.7, 1.5)
    host.run_for(3.0)
    now = host.now_us
    parser = M.MAVLink(None)
    for msgid, rows in telemetry.ROW_BUILDERS.items():
        seq, sysid = [7, 200, 255], [boat.sysid for boat in host.boats]
        batch = FrameBlock.encode(msgid, rows(host.boats, now), np.array(seq), np.array(sysid), 1).frames()
        for boat, s, frame in zip(host.boats, seq, batch):
            enc = MavlinkEncoder(boat.sysid, 1)
            enc.seq = s
            own = telemetry.message_of_row(msgid, rows([boat], now))
            assert frame == enc.encode(own), (msgid, boat.sysid)
            got = parser.parse_buffer(frame)[0]
            assert got.get_msgId() == msgid and got.to_dict() == own.to_dict()
    hb = [telemetry.BUILDERS[M.MAVLINK_MSG_ID_HEARTBEAT](x, now) for x in host.boats]
    assert [h.type for h in hb] == [M.MAV_TYPE_SURFACE_BOAT, M.MAV_TYPE_GROUND_ROVER, M.MAV_TYPE_SURFACE_BOAT]
    assert [h.custom_mode for h in hb] == [int(a.mode), int(rover.mode), int(RoverMode.GUIDED)]
    assert [bool(h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) for h in hb] == [False, False, True]
    st_ = telemetry.BUILDERS[M.MAVLINK_MSG_ID_SYSTEM_TIME](b, now)
    assert (st_.time_unix_usec, st_.time_boot_ms) == (int(b.epoch_unix_s * 1e6) + now, now // 1000)
    host.close()


_any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)  # its first call may load the compiled kernel
@given(st.lists(st.tuples(*[_any_float] * 5), min_size=1, max_size=12),
       st.floats(-89.9, 89.9), st.floats(-180, 180))
def test_the_position_rows_kernel_gives_numpy_s_array_expressions_to_the_bit(rows, origin_lat, origin_lon):
    """GLOBAL_POSITION_INT's compiled pass against the array expressions it replaced
    (`LocalTangentPlane.ned_to_latlon_e7`, rint, clip, degrees, mod): every value, NaN and
    infinities included, bit for bit, in an order the boats' indices pick."""
    north, east, yaw, vn, ve = (np.array(c) for c in zip(*rows))
    plane = LocalTangentPlane(origin_lat, origin_lon)
    idx = np.arange(len(rows))[::-1].copy()
    got = telemetry._position_rows(north, east, vn, ve, yaw, idx, *plane.e7_terms())
    with np.errstate(invalid="ignore", over="ignore"):  # huge and non-finite inputs are part of the test
        lat, lon = plane.ned_to_latlon_e7(north[idx], east[idx])
        want = (np.rint(lat), np.rint(lon), np.clip(np.rint(vn[idx] * 100.0), -32768, 32767),
                np.clip(np.rint(ve[idx] * 100.0), -32768, 32767), np.mod(np.rint(np.degrees(yaw[idx]) * 100.0), 36000))
    for g, w in zip(got, want):
        assert g.view(np.int64).tolist() == w.view(np.int64).tolist()
