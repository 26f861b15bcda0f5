"""Parameters, message intervals, missions, failsafe, RTL and signing, over real sockets."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.scenario import BoatConfig
from tests.autopilot_sim.conftest import Rig, make_host
from tests.autopilot_sim.helpers import (
    DoItem,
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


def _param_list(rig) -> list:
    c = rig.client
    c.clear()
    c.send(c.mav.param_request_list_encode(1, 1))
    run_until(rig.host, [c], lambda: False, 0.5)
    return c.of_type("PARAM_VALUE")


def test_parameter_list_is_complete_and_set_is_echoed(rig):
    params = _param_list(rig)
    count = params[0].param_count
    assert len(params) == count and sorted(p.param_index for p in params) == list(range(count))
    names = {p.param_id for p in params}
    for name in ("SYSID_THISMAV", "FRAME_CLASS", "CRUISE_SPEED", "GUID_TIMEOUT", "FS_GCS_ENABLE",
                 "FS_GCS_TIMEOUT", "FS_ACTION", "SYSID_MYGCS", "SR0_POSITION", "SIM_HULL_SPD_MAX"):
        assert name in names
    assert next(p for p in params if p.param_id == "FRAME_CLASS").param_value == 2
    c = rig.client
    c.send(c.mav.param_set_encode(1, 1, b"CRUISE_SPEED", 3.5, M.MAV_PARAM_TYPE_REAL32))
    assert run_until(rig.host, [c], lambda: any(p.param_id == "CRUISE_SPEED" and p.param_value == 3.5
                                                for p in c.of_type("PARAM_VALUE")), 1.0)
    c.send(c.mav.param_request_read_encode(1, 1, b"CRUISE_SPEED", -1))
    c.send(c.mav.param_request_read_encode(1, 1, b"", 0))
    run_until(rig.host, [c], lambda: False, 0.2)
    reads = c.of_type("PARAM_VALUE")[-2:]
    assert reads[0].param_id == "CRUISE_SPEED" and reads[0].param_value == 3.5
    assert reads[1].param_index == 0


def test_47_spelling_listed_and_both_spellings_accepted(tcp_rig):
    host = make_host(param_spelling="4.7")
    client = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    rig = Rig(host, client)
    names = {p.param_id for p in _param_list(rig)}
    assert {"MAV_SYSID", "MAV_GCS_SYSID", "MAV1_POSITION"} <= names and "SYSID_THISMAV" not in names
    client.send(client.mav.param_set_encode(1, 1, b"SR0_POSITION", 5, M.MAV_PARAM_TYPE_INT16))
    run_until(host, [client], lambda: False, 0.2)
    assert client.of_type("PARAM_VALUE")[-1].param_id == "SR0_POSITION"
    client.send(client.mav.param_request_read_encode(1, 1, b"MAV1_POSITION", -1))
    run_until(host, [client], lambda: False, 0.2)
    assert client.of_type("PARAM_VALUE")[-1].param_value == 5
    client.clear()
    host.run_for(4.0)
    client.poll()
    assert 18 <= len(client.of_type("GLOBAL_POSITION_INT")) <= 22  # the set took effect
    client.close()
    host.close()


def _rate(rig, name: str, seconds: float = 5.0) -> float:
    rig.client.clear()
    rig.host.run_for(seconds)
    rig.client.poll()
    return len(rig.client.of_type(name)) / seconds


def test_message_intervals_change_measured_rates(rig):
    assert abs(_rate(rig, "GLOBAL_POSITION_INT") - 1.0) <= 0.2  # Rover's default 1 Hz
    ack = command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert abs(_rate(rig, "GLOBAL_POSITION_INT") - 20.0) <= 0.5
    c = rig.client
    command(rig, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert last(rig, "MESSAGE_INTERVAL").interval_us == 50_000
    command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)
    assert _rate(rig, "GLOBAL_POSITION_INT") == 0.0
    command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0)
    assert abs(_rate(rig, "GLOBAL_POSITION_INT") - 1.0) <= 0.2
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 4, 1))
    rig.host.run_for(0.1)
    assert abs(_rate(rig, "ATTITUDE") - 4.0) <= 0.4
    ack = command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_PARAM_VALUE, 1000)
    assert ack.result == M.MAV_RESULT_DENIED
    assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    av = last(rig, "AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and av.flight_sw_version >> 24 == 4


def test_mission_flown_in_auto_then_hold(rig):
    assert upload_mission(rig, [(20, 0), (20, 20), (0, 20)]) == M.MAV_MISSION_ACCEPTED
    c = rig.client
    c.clear()
    c.send(c.mav.mission_request_list_encode(1, 1, 0))
    run_until(rig.host, [c], lambda: c.of_type("MISSION_COUNT"), 1.0)
    assert c.of_type("MISSION_COUNT")[-1].count == 4
    assert set_mode(rig, 10).result == M.MAV_RESULT_ACCEPTED
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED
    assert run_until(rig.host, [c], lambda: "Mission Complete" in texts(rig), 120.0)
    assert [m.seq for m in c.of_type("MISSION_ITEM_REACHED")] == [1, 2, 3]
    assert any(t.startswith("Reached waypoint #1 dist") for t in texts(rig))
    rig.host.run_for(1.1)
    assert last(rig, "HEARTBEAT").custom_mode == 4  # MIS_DONE_BEHAVE 0: HOLD


def test_mission_do_set_reverse_backs_to_the_next_waypoints(rig):
    """A DO_SET_REVERSE item (`ModeAuto::do_set_reverse`) turns the navigator round for the
    waypoints after it: the boat reaches them stern first."""
    assert upload_mission(rig, [DoItem(M.MAV_CMD_DO_SET_REVERSE, 1, 0), (25, 0)]) == M.MAV_MISSION_ACCEPTED
    assert set_mode(rig, 10).result == M.MAV_RESULT_ACCEPTED
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED
    c = rig.client
    astern = []
    assert run_until(rig.host, [c], lambda: astern.append(float(rig.host.fleet.dyn.surge_mps[0])) or
                     "Mission Complete" in texts(rig), 120.0)
    assert min(astern) < -1.0 and max(astern) < 0.3  # all the way astern
    assert [m.seq for m in c.of_type("MISSION_ITEM_REACHED")] == [2]
    assert set_mode(rig, 4).result == M.MAV_RESULT_ACCEPTED  # HOLD, then AUTO again: it resumes, reversed
    assert bool(rig.host.fleet.ctl.reversed[0])
    assert set_mode(rig, 10).result == M.MAV_RESULT_ACCEPTED and bool(rig.host.fleet.ctl.reversed[0])


def test_mission_upload_of_fence_is_refused_and_lists_are_empty(rig):
    c = rig.client
    c.send(c.mav.mission_count_encode(1, 1, 3, M.MAV_MISSION_TYPE_FENCE))
    c.send(c.mav.mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_RALLY))
    run_until(rig.host, [c], lambda: c.of_type("MISSION_ACK") and c.of_type("MISSION_COUNT"), 1.0)
    assert c.of_type("MISSION_ACK")[-1].type == M.MAV_MISSION_UNSUPPORTED
    assert c.of_type("MISSION_COUNT")[-1].count == 0


def test_gcs_failsafe_fires_after_timeout(tcp_rig):
    rig = tcp_rig
    c = rig.client
    c.send(c.mav.param_set_encode(1, 1, b"FS_GCS_ENABLE", 1, M.MAV_PARAM_TYPE_INT8))
    guided_armed(rig)
    other = MavClient.tcp(rig.port_of(0), sysid=200)
    for _ in range(30):  # GCS heartbeats at 10 Hz for 3 s
        c.send(c.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        rig.host.run_for(0.1)
    t_lost = rig.host.now_us
    # Heartbeats from another system id do not count.
    def hb_other():
        other.send(other.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        return "GCS Failsafe" in texts(rig)
    assert run_until(rig.host, [c, other], hb_other, 10.0)
    elapsed = (rig.host.now_us - t_lost) / 1e6
    assert 6.4 <= elapsed <= 6.8  # FS_GCS_TIMEOUT 5 s + FS_TIMEOUT 1.5 s
    rig.host.run_for(1.1)
    hb = last(rig, "HEARTBEAT")
    assert hb.custom_mode == 4 and hb.system_status == M.MAV_STATE_CRITICAL  # FS_ACTION 2: HOLD
    c.send(c.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    assert run_until(rig.host, [c], lambda: "GCS Failsafe Cleared" in texts(rig), 1.0)
    other.close()


def test_no_failsafe_when_disabled_or_gcs_never_seen(tcp_rig):
    rig = tcp_rig
    c = rig.client
    guided_armed(rig)
    c.send(c.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    rig.host.run_for(10.0)
    assert "GCS Failsafe" not in texts(rig)  # FS_GCS_ENABLE defaults to 0


def test_rtl_returns_home_and_holds(rig):
    c = rig.client
    c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                     M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 2e5, 0, 0, 0, 0, 0))
    guided_armed(rig)
    fly(rig, 10.0, 2.0, 1.0)
    lp = last(rig, "LOCAL_POSITION_NED")
    assert math.hypot(lp.x, lp.y) > 15
    assert command(rig, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert run_until(rig.host, [c], lambda: math.hypot(last(rig, "LOCAL_POSITION_NED").x,
                                                       last(rig, "LOCAL_POSITION_NED").y) < 2.5, 60.0)
    rig.host.run_for(15.0)
    lp = last(rig, "LOCAL_POSITION_NED")
    assert math.hypot(lp.x, lp.y) < 3.0
    assert last(rig, "HEARTBEAT").custom_mode == 11


def test_position_estimate_readiness_gates_arming_and_setpoints():
    host = make_host(boats=[BoatConfig(position_ready_s=40.0)], gps_sigma_m=0.3, gps_velocity_sigma_mps=0.05)
    rig = Rig(host, MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1])))
    ack = arm(rig)
    assert ack.result == M.MAV_RESULT_FAILED and "PreArm: AHRS: waiting for home" in texts(rig)
    # disarmed, Mode::enter skips its position check; armed (forced), it does not
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED and set_mode(rig, 0).result == M.MAV_RESULT_ACCEPTED
    assert arm(rig, force=True).result == M.MAV_RESULT_ACCEPTED
    assert set_mode(rig, 15).result == M.MAV_RESULT_FAILED and "Flight mode change failed: requires position" in texts(rig)
    assert command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    waiting = last(rig, "GPS_RAW_INT")
    assert waiting is None or (waiting.fix_type, waiting.satellites_visible) == (M.GPS_FIX_TYPE_NO_FIX, 3)
    run_until(host, [rig.client], lambda: False, 40.5)
    gps = last(rig, "GPS_RAW_INT")  # SITL's u-blox: carrier solution fixed, 10 satellites, 0.3 m
    assert (gps.fix_type, gps.satellites_visible, gps.eph, gps.epv) == (M.GPS_FIX_TYPE_RTK_FIXED, 10, 121, 200)
    assert (gps.h_acc, gps.v_acc, gps.vel_acc, gps.alt_ellipsoid) == (300, 300, 71, gps.alt)  # 0.05 m/s a axis
    guided_armed(rig)
    rig.client.close()
    host.close()
