"""Conformance of a simulated boat with ArduPilot Rover (boat frame), driven by pymavlink
over real TCP and UDP sockets on 127.0.0.1, waiting in sim time."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from tests.autopilot_sim.helpers import (
    ACC_FREE_MASK,
    POS_ONLY,
    VEL_ONLY,
    arm,
    command,
    fly,
    guided_armed,
    last,
    set_mode,
    speed_heading,
    texts,
    velocity,
)
from tests.mavclient import run_until


def fast_position(rig, hz: float = 10.0):
    for msgid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE):
        ack = command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz)
        assert ack.result == M.MAV_RESULT_ACCEPTED


def test_heartbeat_fields(rig):
    c = rig.client
    assert run_until(rig.host, [c], lambda: c.of_type("HEARTBEAT"), 2.0)
    hb = c.of_type("HEARTBEAT")[0]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 0  # MANUAL at boot, like Rover's INITIAL_MODE
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.mavlink_version == 3
    c.clear()
    rig.host.run_for(10.0)
    c.poll()
    assert 9 <= len(c.of_type("HEARTBEAT")) <= 11  # 1 Hz


def test_mode_and_arm_acks_and_heartbeat_flags(rig):
    c = rig.client
    ack = set_mode(rig, 15)
    assert (ack.command, ack.result) == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED)
    assert ack.target_system == 255
    hb = last(rig, "HEARTBEAT")
    assert hb.custom_mode == 15 and hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED
    ack = arm(rig)
    assert (ack.command, ack.result) == (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED)
    rig.host.run_for(1.1)
    assert last(rig, "HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # SET_MODE (message 11) is acked with the message id as the command, as ArduPilot does.
    before = len(c.of_type("COMMAND_ACK"))
    c.send(c.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    run_until(rig.host, [c], lambda: len(c.of_type("COMMAND_ACK")) > before, 1.0)
    ack = c.of_type("COMMAND_ACK")[-1]
    assert (ack.command, ack.result) == (M.MAVLINK_MSG_ID_SET_MODE, M.MAV_RESULT_ACCEPTED)
    assert last(rig, "HEARTBEAT").system_status == M.MAV_STATE_STANDBY  # HOLD
    assert set_mode(rig, 99).result == M.MAV_RESULT_FAILED
    assert "No such mode 99" in texts(rig)
    assert command(rig, M.MAV_CMD_DO_SET_MODE, 0, 15).result == M.MAV_RESULT_DENIED  # no custom-mode flag
    assert command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 7).result == M.MAV_RESULT_UNSUPPORTED
    assert command(rig, M.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == M.MAV_RESULT_UNSUPPORTED
    assert set_mode(rig, 10).result == M.MAV_RESULT_FAILED  # AUTO without a mission


def test_velocity_setpoint_moves_boat_at_heading_and_speed(rig):
    fast_position(rig)
    guided_armed(rig)
    h = math.radians(30)
    fly(rig, 8.0, 2.0 * math.cos(h), 2.0 * math.sin(h))
    speed, heading = speed_heading(rig)
    assert abs(speed - 2.0) < 0.15
    assert abs(heading - 30.0) < 3.0
    assert abs(math.degrees(last(rig, "ATTITUDE").yaw) - 30.0) < 3.0
    lp = last(rig, "LOCAL_POSITION_NED")
    assert abs(math.degrees(math.atan2(lp.y, lp.x)) - 30.0) < 5.0
    assert 10.0 < math.hypot(lp.x, lp.y) < 16.5


def test_rise_time_like_ardurover_motorboat(tcp_rig):
    rig = tcp_rig
    fast_position(rig, 50)
    guided_armed(rig)
    rig.client.clear()
    fly(rig, 4.0, 2.0, 0.0, rate_hz=10)
    g = [m for m in rig.client.of_type("GLOBAL_POSITION_INT")]
    t0 = g[0].time_boot_ms
    t90 = next(m.time_boot_ms for m in g if m.vx >= 180) - t0
    assert 1000 <= t90 <= 2000  # ardurover motorboat: about 1.6 s
    assert max(m.vx for m in g) <= 240  # small overshoot (ardurover: about 2.2 m/s)


def test_speed_is_clamped_to_wp_speed(rig):
    fast_position(rig)
    guided_armed(rig)
    fly(rig, 10.0, 9.0, 0.0)
    assert abs(speed_heading(rig)[0] - 5.0) < 0.3


def test_guided_timeout_stops_with_statustext(rig):
    fast_position(rig)
    guided_armed(rig)
    fly(rig, 5.0, 0.0, 2.0)
    t_last = rig.host.now_us
    c = rig.client
    assert run_until(rig.host, [c], lambda: any("target not received" in t for t in texts(rig)), 5.0)
    elapsed = (rig.host.now_us - t_last) / 1e6
    assert 2.9 <= elapsed <= 3.4
    assert "target not received last 3secs, stopping" in texts(rig)
    t_stop = rig.host.now_us
    assert run_until(rig.host, [c], lambda: speed_heading(rig)[0] < 0.3, 3.0)
    assert (rig.host.now_us - t_stop) / 1e6 <= 2.0
    assert last(rig, "HEARTBEAT").custom_mode == 15


def test_guid_timeout_parameter_changes_timeout(tcp_rig):
    rig = tcp_rig
    c = rig.client
    c.send(c.mav.param_set_encode(1, 1, b"GUID_TIMEOUT", 1.0, M.MAV_PARAM_TYPE_REAL32))
    guided_armed(rig)
    fly(rig, 2.0, 1.0, 0.0)
    t_last = rig.host.now_us
    assert run_until(rig.host, [c], lambda: any("target not received" in t for t in texts(rig)), 3.0)
    assert (rig.host.now_us - t_last) / 1e6 < 1.5
    assert "target not received last 1secs, stopping" in texts(rig)


def test_acc_ignore_rejection(rig):
    fast_position(rig)
    guided_armed(rig)
    fly(rig, 3.0, 2.0, 0.0, mask=ACC_FREE_MASK)
    assert "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask" in texts(rig)
    assert speed_heading(rig)[0] < 0.05


def test_setpoints_ignored_outside_guided(rig):
    fast_position(rig)
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED  # MANUAL
    fly(rig, 3.0, 2.0, 0.0)
    assert speed_heading(rig)[0] < 0.05


def test_body_frame_rotates_by_current_yaw(rig):
    fast_position(rig)
    guided_armed(rig)
    fly(rig, 5.0, 0.0, 2.0)  # head east
    fly(rig, 5.0, 2.0, 0.0, frame=M.MAV_FRAME_BODY_NED)  # body forward: keep east
    assert abs(speed_heading(rig)[1] - 90.0) < 4.0
    # Body right, sent once: the heading is fixed when it arrives (yaw + 90 deg = south).
    # Re-sent, it would keep turning the boat, as it does ArduPilot's.
    velocity(rig, 0.0, 2.0, frame=M.MAV_FRAME_BODY_OFFSET_NED)
    rig.host.run_for(2.8)
    yaw = math.degrees(last(rig, "ATTITUDE").yaw)
    assert abs(abs(yaw) - 180.0) < 5.0


def test_velocity_with_yaw_and_reverse(rig):
    fast_position(rig)
    guided_armed(rig)
    from tests.autopilot_sim.helpers import VEL_YAW
    fly(rig, 6.0, 1.5, 0.0, mask=VEL_YAW, yaw=math.radians(90))
    assert abs(math.degrees(last(rig, "ATTITUDE").yaw) - 90) < 3
    fly(rig, 6.0, -1.0, 0.0, mask=VEL_YAW, yaw=math.radians(90))  # negative vx: astern
    speed, course = speed_heading(rig)
    assert abs(abs(course) - 90) < 10 and course < 0  # moving west while facing east
    assert abs(math.degrees(last(rig, "ATTITUDE").yaw) - 90) < 5


def test_position_target_reached_and_held(rig):
    fast_position(rig)
    guided_armed(rig)
    c = rig.client
    c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                      30.0, 20.0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    done = lambda: (lp := last(rig, "LOCAL_POSITION_NED")) and math.hypot(lp.x - 30, lp.y - 20) < 2.5  # noqa: E731
    assert run_until(rig.host, [c], done, 40.0)
    rig.host.run_for(10.0)
    lp = last(rig, "LOCAL_POSITION_NED")
    assert math.hypot(lp.x - 30, lp.y - 20) < 3.0
    assert not any("target not received" in t for t in texts(rig))


def test_global_int_velocity_and_position(rig):
    fast_position(rig)
    guided_armed(rig)
    c = rig.client
    for _ in range(50):
        c.send(c.mav.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_GLOBAL_INT, VEL_ONLY,
                                                           0, 0, 0, -1.5, 0.0, 0, 0, 0, 0, 0, 0))
        rig.host.run_for(0.1)
    speed, heading = speed_heading(rig)
    assert abs(speed - 1.5) < 0.15 and abs(abs(heading) - 180) < 4
    g = last(rig, "GLOBAL_POSITION_INT")
    target_lat = g.lat + int(25 / 0.011131884502145034)
    c.send(c.mav.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_GLOBAL_INT, POS_ONLY,
                                                       target_lat, g.lon, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert run_until(rig.host, [c], lambda: abs(last(rig, "GLOBAL_POSITION_INT").lat - target_lat) * 0.0111 < 2.5, 60.0)


def test_global_and_local_positions_agree(rig):
    fast_position(rig)
    c = rig.client
    c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                     M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5, 0, 0, 0, 0, 0))
    guided_armed(rig)
    fly(rig, 10.0, 1.0, 1.5)
    # Stopped (guided timeout), so the two streams' phases against the 5 Hz GPS fix cannot matter.
    rig.host.run_for(8.0)
    c.poll()
    g, lp = last(rig, "GLOBAL_POSITION_INT"), last(rig, "LOCAL_POSITION_NED")
    assert math.hypot(lp.x, lp.y) > 10
    home = command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert home.result == M.MAV_RESULT_ACCEPTED
    hp = last(rig, "HOME_POSITION")
    dn = (g.lat - hp.latitude) * 0.011131884502145034
    de = (g.lon - hp.longitude) * 0.011131884502145034 * math.cos(math.radians(hp.latitude / 1e7))
    assert abs(dn - lp.x) < 0.3 and abs(de - lp.y) < 0.3
