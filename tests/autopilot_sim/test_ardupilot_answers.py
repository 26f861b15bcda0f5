"""What a ground station hears back from a boat, as ArduPilot Rover answers it: TIMESYNC
(`GCS_MAVLINK::handle_timesync`), QGroundControl's "go to location" (DO_REPOSITION,
`handle_command_int_do_reposition`), DO_SET_HOME (`handle_command_do_set_home`), the
results of requests for messages, guided "fly to" items and an upload kept from other hands
(`MissionItemProtocol`), over real sockets."""

from __future__ import annotations

import itertools
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.autopilot_sim.helpers import arm, command, last, set_mode, texts, velocity
from tests.mavclient import run_until

GLOBAL_INT = M.MAV_FRAME_GLOBAL_INT
CHANGE_MODE = M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE


def command_int(rig, cmd: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, frame=GLOBAL_INT):
    """Send COMMAND_INT and return its COMMAND_ACK (or None)."""
    c = rig.client
    before = len(c.of_type("COMMAND_ACK"))
    c.send(c.mav.command_int_encode(1, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z))
    run_until(rig.host, [c], lambda: len(c.of_type("COMMAND_ACK")) > before, 2.0)
    acks = c.of_type("COMMAND_ACK")[before:]
    return acks[0] if acks else None


def here(rig):
    rig.host.run_for(0.3)
    return last(rig, "GLOBAL_POSITION_INT")


def test_timesync_is_echoed_with_the_boats_time_in_nanoseconds(rig):
    c = rig.client
    rig.host.run_for(2.0)
    c.send(c.mav.timesync_encode(0, 123456789))
    c.send(c.mav.timesync_encode(55, 987654321))  # a reply to a request the boat never sent
    run_until(rig.host, [c], lambda: c.of_type("TIMESYNC"), 1.0)
    rig.host.run_for(0.2)
    c.poll()
    replies = c.of_type("TIMESYNC")
    assert [r.ts1 for r in replies] == [123456789]
    assert abs(replies[0].tc1 - 2_000_000_000) <= 50_000_000  # ~2 s since boot, in ns


def test_reposition_is_qgcs_go_to_location(rig):
    """QGroundControl sends DO_REPOSITION as COMMAND_INT, speed -1 and yaw NaN; Rover denies it
    outside GUIDED unless asked to change mode, then drives to the point."""
    pos = here(rig)
    lat, lon = pos.lat + 2000, pos.lon  # about 22 m north
    ack = command_int(rig, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, 0.0)
    assert ack.result == M.MAV_RESULT_DENIED and last(rig, "HEARTBEAT").custom_mode == 0
    assert command_int(rig, M.MAV_CMD_DO_REPOSITION, -1, CHANGE_MODE, 0, math.nan, 0, 0).result == M.MAV_RESULT_DENIED
    assert command_int(rig, M.MAV_CMD_DO_REPOSITION, -1, CHANGE_MODE, 0, math.nan, lat, lon,
                       frame=M.MAV_FRAME_LOCAL_NED).result == M.MAV_RESULT_DENIED
    assert command(rig, M.MAV_CMD_DO_REPOSITION, -1, CHANGE_MODE, 0, 0, lat / 1e7, lon / 1e7).result \
        == M.MAV_RESULT_COMMAND_INT_ONLY
    ack = command_int(rig, M.MAV_CMD_DO_REPOSITION, -1, CHANGE_MODE, 0, math.nan, lat, lon, 0.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(1.1)
    assert last(rig, "HEARTBEAT").custom_mode == 15
    target = last(rig, "POSITION_TARGET_GLOBAL_INT")
    assert abs(target.lat_int - lat) <= 1 and abs(target.lon_int - lon) <= 1
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED
    c = rig.client
    assert run_until(rig.host, [c], lambda: abs(last(rig, "GLOBAL_POSITION_INT").lat - lat) < 300, 30.0)


def test_reposition_speed_needs_a_point_to_drive_to(rig):
    """`ModeGuided::set_desired_speed` has no speed to set under a velocity target: FAILED."""
    pos = here(rig)
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED and arm(rig).result == M.MAV_RESULT_ACCEPTED
    velocity(rig, 1.0, 0.0)
    rig.host.run_for(0.2)
    ack = command_int(rig, M.MAV_CMD_DO_REPOSITION, 1.5, 0, 0, math.nan, pos.lat + 2000, pos.lon)
    assert ack.result == M.MAV_RESULT_FAILED
    assert command_int(rig, M.MAV_CMD_DO_REPOSITION, math.nan, 0, 0, math.nan, pos.lat + 2000,
                       pos.lon).result == M.MAV_RESULT_ACCEPTED  # no speed asked: to the point
    assert command_int(rig, M.MAV_CMD_DO_REPOSITION, 1.5, 0, 0, math.nan, pos.lat + 4000,
                       pos.lon).result == M.MAV_RESULT_ACCEPTED  # now it has one


def _home(rig):
    assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(0.1)
    return last(rig, "HOME_POSITION")


def test_set_home_as_rover_takes_it(rig):
    pos = here(rig)
    home0 = _home(rig)
    lat, lon = pos.lat + 10_000, pos.lon - 10_000
    # COMMAND_LONG: degrees, altitude AMSL
    assert command(rig, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat / 1e7, lon / 1e7, 612.5).result == M.MAV_RESULT_ACCEPTED
    home = _home(rig)  # within a float32's precision of the degrees sent (4e-6 degrees)
    assert (abs(home.latitude - lat) <= 80, abs(home.longitude - lon) <= 80, home.altitude) == (True, True, 612_500)
    # COMMAND_INT, relative altitude: above the home there is
    assert command_int(rig, M.MAV_CMD_DO_SET_HOME, 0, x=lat, y=lon, z=-2.5,
                       frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).result == M.MAV_RESULT_ACCEPTED
    assert _home(rig).altitude == 610_000
    # latitude and longitude 0 (Null Island) mean "where the boat is", whatever param1 says
    assert command(rig, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0.0, 0.0, 0.0).result == M.MAV_RESULT_ACCEPTED
    home = _home(rig)
    assert (abs(home.latitude - pos.lat) < 50, abs(home.longitude - pos.lon) < 50) == (True, True)
    assert home.altitude == home0.altitude
    refused = [command(rig, M.MAV_CMD_DO_SET_HOME, 2, 0, 0, 0, lat / 1e7, lon / 1e7, 0.0).result,
               command_int(rig, M.MAV_CMD_DO_SET_HOME, 0, x=lat, y=lon, frame=M.MAV_FRAME_LOCAL_NED).result,
               command(rig, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat / 1e7, lon / 1e7, math.nan).result,
               command(rig, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 95.0, lon / 1e7, 0.0).result]
    assert refused == [M.MAV_RESULT_FAILED, M.MAV_RESULT_DENIED, M.MAV_RESULT_DENIED, M.MAV_RESULT_DENIED]
    assert abs(_home(rig).latitude - pos.lat) < 50  # none of them moved it
    results = [command_int(rig, M.MAV_CMD_DO_SET_HOME, 0, x=lat, y=lon, z=80_000.0,
                           frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).result for _ in range(3)]
    assert results == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_DENIED]  # 160 km up: no
    assert _home(rig).altitude == home0.altitude + 80_000_000


@pytest.mark.parametrize("request_id, param1, result", [
    (M.MAV_CMD_REQUEST_MESSAGE, 9999, M.MAV_RESULT_FAILED),  # a message the boat does not know
    (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, M.MAV_RESULT_FAILED),
    (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, M.MAV_RESULT_ACCEPTED)])
def test_requests_for_messages_answer_as_gcs_mavlink(rig, request_id, param1, result):
    c = rig.client
    before = len(c.of_type("AUTOPILOT_VERSION"))
    assert command(rig, request_id, param1).result == result
    rig.host.run_for(0.1)
    c.poll()
    sent = len(c.of_type("AUTOPILOT_VERSION")) - before
    assert sent == (1 if request_id == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and result == M.MAV_RESULT_ACCEPTED else 0)


def _item(c, seq: int, lat: int, lon: int, current: int = 0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
          command=M.MAV_CMD_NAV_WAYPOINT):
    return c.mav.mission_item_int_encode(1, 1, seq, frame, command, current, 1, 0, 0, 0, 0, lat, lon, 0, 0)


def _acks(rig, before: int) -> list[int]:
    rig.host.run_for(0.2)
    rig.client.poll()
    return [a.type for a in rig.client.of_type("MISSION_ACK")[before:]]


def test_a_guided_fly_to_item_drives_there_in_guided_only(rig):
    """MAVProxy's `guided` and QGroundControl's fallback: MISSION_ITEM_INT with current 2."""
    c = rig.client
    pos = here(rig)
    lat, lon = pos.lat + 3000, pos.lon
    c.send(_item(c, 0, lat, lon, current=2))
    assert _acks(rig, 0) == [M.MAV_MISSION_ERROR]  # MANUAL: not in GUIDED
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
    for bad in (_item(c, 0, lat, lon, current=2, frame=M.MAV_FRAME_LOCAL_NED), _item(c, 0, 950_000_000, lon, current=2)):
        c.send(bad)
    c.send(_item(c, 0, lat, lon, current=3))  # change altitude: nothing to change on a boat
    c.send(_item(c, 0, lat, lon, current=2))
    assert _acks(rig, 1) == [M.MAV_MISSION_UNSUPPORTED_FRAME, M.MAV_MISSION_INVALID_PARAM5_X,
                             M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_ACCEPTED]
    rig.host.run_for(1.1)
    target = last(rig, "POSITION_TARGET_GLOBAL_INT")
    assert abs(target.lat_int - lat) <= 1 and abs(target.lon_int - lon) <= 1
    c.send(c.mav.mission_request_list_encode(1, 1, 0))
    run_until(rig.host, [c], lambda: c.of_type("MISSION_COUNT"), 1.0)
    assert c.of_type("MISSION_COUNT")[-1].count == 1  # home alone: the stored mission is not touched


def test_an_upload_in_progress_is_kept_from_other_hands(rig):
    """MissionItemProtocol: another GCS's count and any download DENIED, a clear-all an
    ERROR, an item out of sequence INVALID_SEQUENCE; the upload goes on and completes."""
    c = rig.client
    pos = here(rig)
    c.send(c.mav.mission_item_int_encode(1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                         pos.lat, pos.lon, 0, 0))
    assert _acks(rig, 0) == [M.MAV_MISSION_ERROR]  # no upload running
    c.send(c.mav.mission_count_encode(1, 1, 2, 0))
    rig.host.run_for(0.1)
    other = c.mav.srcSystem
    c.mav.srcSystem = 250  # a second ground station on the same link
    c.send(c.mav.mission_count_encode(1, 1, 5, 0))
    c.mav.srcSystem = other
    c.send(c.mav.mission_request_list_encode(1, 1, 0))
    c.send(c.mav.mission_clear_all_encode(1, 1, 0))
    c.send(_item(c, 1, pos.lat, pos.lon))
    c.send(_item(c, 0, 2_140_000_000, pos.lon))  # latitude 214 degrees
    assert _acks(rig, 1) == [M.MAV_MISSION_DENIED, M.MAV_MISSION_DENIED, M.MAV_MISSION_ERROR,
                             M.MAV_MISSION_INVALID_SEQUENCE, M.MAV_MISSION_INVALID_PARAM5_X]
    c.send(c.mav.mission_count_encode(1, 1, 2, 0))  # the refused item ended it: start again
    rig.host.run_for(0.1)
    c.send(_item(c, 0, pos.lat, pos.lon))
    rig.host.run_for(0.1)
    c.send(_item(c, 1, pos.lat + 1000, pos.lon))
    assert _acks(rig, 6) == [M.MAV_MISSION_ACCEPTED]
    assert "Flight plan received" in texts(rig)


def test_param_values_carry_the_index_as_gcs_param_sends_it(rig):
    """A reply to a set or to a read by name has param_index -1 (65535); a read by index has
    that index; any other negative index names nothing."""
    c = rig.client

    def values(send) -> list:
        c.poll()
        before = len(c.of_type("PARAM_VALUE"))
        send()
        rig.host.run_for(0.2)
        c.poll()
        return [(m.param_id, m.param_index) for m in c.of_type("PARAM_VALUE")[before:]]

    assert values(lambda: c.send(c.mav.param_set_encode(1, 1, b"WP_SPEED", 3.5, M.MAV_PARAM_TYPE_REAL32))) \
        == [("WP_SPEED", 65535)]
    assert values(lambda: c.send(c.mav.param_request_read_encode(1, 1, b"WP_SPEED", -1))) == [("WP_SPEED", 65535)]
    assert values(lambda: c.send(c.mav.param_request_read_encode(1, 1, b"WP_SPEED", -2))) == []
    (name, index), = values(lambda: c.send(c.mav.param_request_read_encode(1, 1, b"", 3)))
    assert index == 3 and name


def test_message_intervals_as_set_message_interval_takes_them(rig):
    c = rig.client
    vfr = M.MAVLINK_MSG_ID_VFR_HUD

    def interval(msgid: int = vfr) -> tuple[int, int]:
        result = command(rig, M.MAV_CMD_GET_MESSAGE_INTERVAL, msgid).result
        return [m.interval_us for m in c.of_type("MESSAGE_INTERVAL") if m.message_id == msgid][-1], result

    assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, 123_456).result == M.MAV_RESULT_ACCEPTED
    assert interval() == (123_000, M.MAV_RESULT_ACCEPTED)  # whole milliseconds
    assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, 0.5).result == M.MAV_RESULT_ACCEPTED
    assert interval() == (1_000, M.MAV_RESULT_ACCEPTED)  # not squashed to 0 (off)
    refused = [command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, -5).result,
               command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, 200_000, 1).result,  # a response target
               command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 200_000).result]
    assert refused == [M.MAV_RESULT_DENIED] * 3 and interval()[0] == 1_000
    assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, -1).result == M.MAV_RESULT_ACCEPTED
    assert interval() == (-1, M.MAV_RESULT_ACCEPTED)
    assert interval(9999) == (0, M.MAV_RESULT_FAILED)  # a message the boat does not know


def test_request_data_stream_ignores_a_start_stop_other_than_0_or_1(rig):
    c = rig.client

    def vfr_in(seconds: float) -> int:
        c.poll()
        before = len(c.of_type("VFR_HUD"))
        rig.host.run_for(seconds)
        c.poll()
        return len(c.of_type("VFR_HUD")) - before

    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0))
    rig.host.run_for(0.1)
    assert vfr_in(2.0) == 0
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 10, 2))
    assert vfr_in(2.0) == 0
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 10, 1))
    assert vfr_in(2.0) > 10


def test_arming_and_disarming_are_announced_as_ap_arming_does(rig):
    """"Throttle armed" / "Throttle disarmed" (INFO) on each change, none when nothing
    changes; 2989 forces an arm like 21196."""
    c = rig.client

    def said(send) -> list[str]:
        c.poll()
        before = len(c.of_type("STATUSTEXT"))
        send()
        rig.host.run_for(0.1)
        c.poll()
        return [m.text for m in c.of_type("STATUSTEXT")[before:]]

    assert said(lambda: arm(rig)) == ["Throttle armed"]
    assert said(lambda: arm(rig)) == []  # already armed: ACCEPTED, nothing to say
    assert said(lambda: command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)) == ["Throttle disarmed"]
    assert said(lambda: command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)) == []


@pytest.mark.parametrize("magic, result", [(0, M.MAV_RESULT_FAILED), (2989, M.MAV_RESULT_ACCEPTED),
                                           (21196, M.MAV_RESULT_ACCEPTED)])
def test_either_force_value_arms_before_the_position_is_ready(magic, result):
    from autopilot_sim.scenario import BoatConfig
    from tests.autopilot_sim.conftest import Rig, make_host
    from tests.mavclient import MavClient

    host = make_host(boats=[BoatConfig(position_ready_s=30.0)])
    client = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    try:
        assert command(Rig(host, client), M.MAV_CMD_COMPONENT_ARM_DISARM, 1, magic).result == result
    finally:
        client.close()
        host.close()


def test_an_upload_left_hanging_is_asked_again_each_second_and_cancelled_after_8(rig):
    c = rig.client
    c.send(c.mav.mission_count_encode(1, 1, 3, 0))
    rig.host.run_for(7.5)
    c.poll()
    asked = [r.seq for r in c.of_type("MISSION_REQUEST_INT")]
    assert asked == [0] * 8 and not c.of_type("MISSION_ACK")  # at 0 s, then every second
    rig.host.run_for(1.0)
    assert _acks(rig, 0) == [M.MAV_MISSION_OPERATION_CANCELLED] and "Mission upload timeout" in texts(rig)


def test_a_legacy_mission_request_gets_a_legacy_item(rig):
    from tests.autopilot_sim.helpers import upload_mission

    assert upload_mission(rig, [(20, 0)]) == M.MAV_MISSION_ACCEPTED
    c = rig.client
    c.send(c.mav.mission_request_encode(1, 1, 1, 0))
    run_until(rig.host, [c], lambda: c.of_type("MISSION_ITEM"), 1.0)
    item = c.of_type("MISSION_ITEM")[-1]
    home = last(rig, "HOME_POSITION")
    assert item.seq == 1 and abs(item.x - home.latitude / 1e7 - 20 / 111319.5) < 1e-5
    assert command(rig, M.MAV_CMD_DO_SET_MISSION_CURRENT, 5).result == M.MAV_RESULT_FAILED  # past the end


def test_prearm_checks_on_request_and_an_ekf_failsafe_in_the_heartbeat():
    """RUN_PREARM_CHECKS says what would stop an arm (TEMPORARILY_REJECTED once armed); a
    boat forced to arm without an estimate goes into the EKF failsafe, which its HEARTBEAT
    reports as CRITICAL (`vehicle_system_status`)."""
    from autopilot_sim.scenario import BoatConfig
    from tests.autopilot_sim.conftest import Rig, make_host
    from tests.mavclient import MavClient

    host = make_host(boats=[BoatConfig(position_ready_s=60.0, params={"FS_EKF_THRESH": 0.8})])
    rig = Rig(host, MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1])))
    try:
        assert command(rig, M.MAV_CMD_RUN_PREARM_CHECKS).result == M.MAV_RESULT_ACCEPTED
        assert "PreArm: AHRS: waiting for home" in texts(rig)
        assert last(rig, "HEARTBEAT").system_status == M.MAV_STATE_ACTIVE
        assert arm(rig, force=True).result == M.MAV_RESULT_ACCEPTED
        assert command(rig, M.MAV_CMD_RUN_PREARM_CHECKS).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert run_until(host, [rig.client], lambda: host.boats[0].ekf_failsafe.active, 20.0)
        host.run_for(1.1)
        assert last(rig, "HEARTBEAT").system_status == M.MAV_STATE_CRITICAL
    finally:
        rig.client.close()
        host.close()


def test_a_boat_without_a_mission_lists_its_home_as_item_0(rig):
    """As ArduPilot stores home as item 0 once it has one: QGroundControl and MAVProxy read
    a count of 1 and home; past the list, the count again and MAV_MISSION_ERROR."""
    c = rig.client
    home = _home(rig)
    c.send(c.mav.mission_request_list_encode(1, 1, 0))
    run_until(rig.host, [c], lambda: c.of_type("MISSION_COUNT"), 1.0)
    assert c.of_type("MISSION_COUNT")[-1].count == 1
    c.send(c.mav.mission_request_int_encode(1, 1, 0, 0))
    run_until(rig.host, [c], lambda: c.of_type("MISSION_ITEM_INT"), 1.0)
    item = c.of_type("MISSION_ITEM_INT")[-1]
    assert (item.seq, item.command, item.x, item.y) == (0, M.MAV_CMD_NAV_WAYPOINT, home.latitude, home.longitude)
    c.send(c.mav.mission_request_int_encode(1, 1, 1, 0))
    assert _acks(rig, 0) == [M.MAV_MISSION_ERROR] and len(c.of_type("MISSION_COUNT")) == 2


def test_nav_controller_bearings_as_rover_reports_them(rig):
    """To a point: 0..359 (AR_WPNav wraps them); a heading target: its heading as nav_bearing,
    no target bearing (`ModeGuided::wp_bearing` 0)."""
    from tests.autopilot_sim.helpers import POS_ONLY

    c = rig.client
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED and arm(rig).result == M.MAV_RESULT_ACCEPTED
    c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, POS_ONLY,
                                                      -30, -30, 0, 0, 0, 0, 0, 0, 0, 0, 0))  # south-west
    rig.host.run_for(1.5)
    nav = last(rig, "NAV_CONTROLLER_OUTPUT")
    assert abs(nav.target_bearing - 225) <= 3 and 0 <= nav.nav_bearing < 360
    velocity(rig, -1.0, -1.0)  # heading south-west again, as a velocity
    rig.host.run_for(1.1)
    nav = last(rig, "NAV_CONTROLLER_OUTPUT")
    assert abs(nav.nav_bearing - -135) <= 1 and (nav.target_bearing, nav.wp_dist) == (0, 0)


@pytest.mark.parametrize("value, stored", [(40.6, 40), (40.995, 41), (1.5, 1), (-0.5, 0)])
def test_an_integer_parameter_is_set_as_ap_param_truncates_it(rig, value, stored):
    """`AP_Param::set_float`: 0.01 added away from zero, then truncated."""
    c = rig.client
    c.send(c.mav.param_set_encode(1, 1, b"CRUISE_THROTTLE", value, M.MAV_PARAM_TYPE_INT8))
    rig.host.run_for(0.2)
    c.poll()
    assert rig.host.boats[0].params.get("CRUISE_THROTTLE") == stored
    assert [m.param_value for m in c.of_type("PARAM_VALUE") if m.param_id == "CRUISE_THROTTLE"][-1:] == [stored]


def test_a_battery_capacity_of_10_mah_or_less_is_unknown_not_empty(rig):
    """`capacity_remaining_pct`: the monitor reports no remaining share (-1); the simulated
    pack is not emptied by it."""
    c = rig.client
    c.send(c.mav.param_set_encode(1, 1, b"BATT_CAPACITY", 0, M.MAV_PARAM_TYPE_INT32))
    rig.host.run_for(4.0)
    sysst, bat = last(rig, "SYS_STATUS"), last(rig, "BATTERY_STATUS")
    assert sysst.battery_remaining == -1 and bat.battery_remaining == -1
    assert sysst.voltage_battery > 12_000  # a full 3S pack still


def test_the_legacy_autopilot_version_request_is_answered(rig):
    c = rig.client
    c.send(c.mav.autopilot_version_request_encode(1, 1))
    assert run_until(rig.host, [c], lambda: c.of_type("AUTOPILOT_VERSION"), 1.0)


def _attitude(rig, yaw_deg: float = 0.0, thrust: float = 0.5, yaw_rate: float = 0.0, mask: int = 0b0000_0111):
    """SET_ATTITUDE_TARGET as a companion computer sends it: roll/pitch rates masked out, the
    heading as a quaternion (yaw about down), thrust -1..1."""
    c = rig.client
    half = math.radians(yaw_deg) / 2
    c.send(c.mav.set_attitude_target_encode(0, 1, 1, mask, [math.cos(half), 0.0, 0.0, math.sin(half)],
                                            0.0, 0.0, yaw_rate, thrust))


def test_an_attitude_target_is_a_heading_or_turn_rate_at_a_share_of_wp_speed(rig):
    """`handle_set_attitude_target`: the quaternion's yaw and thrust x WP_SPEED; with the body
    yaw rate not masked out, a turn rate. Ignored outside GUIDED and with thrust masked out."""
    from tests.autopilot_sim.helpers import speed_heading

    c = rig.client
    assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(0.1)
    assert last(rig, "AUTOPILOT_VERSION").capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    rig.host.run_for(1.0)
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED  # MANUAL: the target is not taken
    _attitude(rig, yaw_deg=90.0, thrust=1.0)
    rig.host.run_for(1.0)
    assert speed_heading(rig)[0] < 0.05
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
    for _ in range(40):  # 4 s, refreshed at 10 Hz (it times out as a velocity does)
        _attitude(rig, yaw_deg=90.0, thrust=0.3)
        rig.host.run_for(0.1)
    speed, heading = speed_heading(rig)
    wp_speed = 5.0
    assert abs(speed - 0.3 * wp_speed) < 0.25 and abs(heading - 90.0) < 5.0
    for _ in range(20):  # thrust masked out: ignored, the boat holds the last target's heading
        _attitude(rig, yaw_deg=-90.0, thrust=0.3, mask=0b0100_0111)
        rig.host.run_for(0.1)
    assert abs(speed_heading(rig)[1] - 90.0) < 5.0
    c.send(c.mav.param_set_encode(1, 1, b"WP_SPEED", 1.0, M.MAV_PARAM_TYPE_REAL32))
    for _ in range(40):  # the share is of WP_SPEED as it is now
        _attitude(rig, yaw_deg=90.0, thrust=0.5)
        rig.host.run_for(0.1)
    assert abs(speed_heading(rig)[0] - 0.5) < 0.15
    headings = []
    for _ in range(30):  # a turn rate of 0.3 rad/s, clockwise
        _attitude(rig, thrust=0.3, yaw_rate=0.3, mask=0b0000_0011)
        rig.host.run_for(0.1)
        headings.append(speed_heading(rig)[1])
    turned = (headings[-1] - headings[9] + 180.0) % 360.0 - 180.0
    assert 0.5 * math.degrees(0.3 * 2.0) < turned < 1.5 * math.degrees(0.3 * 2.0)
    before = len(texts(rig))
    _attitude(rig, thrust=math.nan)
    rig.host.run_for(0.3)
    assert "Ignoring setpoint with NaN/inf value" in texts(rig)[before:]
    assert c.of_type("HEARTBEAT")[-1].custom_mode == 15


def test_the_origin_the_vehicle_state_and_the_attitude_quaternion_on_request():
    """GPS_GLOBAL_ORIGIN (only once there is an origin: before, the request is ACCEPTED and
    nothing comes, as `send_gps_global_origin` returns), EXTENDED_SYS_STATE (UNDEFINED, as
    Rover leaves it) and ATTITUDE_QUATERNION (ATTITUDE's yaw; streamable by interval)."""
    from autopilot_sim.scenario import BoatConfig
    from tests.autopilot_sim.conftest import Rig, make_host
    from tests.mavclient import MavClient

    host = make_host(boats=[BoatConfig(position_ready_s=2.0, heading_deg=-120.0)])
    c = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    rig = Rig(host, c)
    try:
        assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN).result == M.MAV_RESULT_ACCEPTED
        host.run_for(0.2)
        assert last(rig, "GPS_GLOBAL_ORIGIN") is None
        host.run_for(2.0)
        assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN).result == M.MAV_RESULT_ACCEPTED
        host.run_for(0.2)
        origin = last(rig, "GPS_GLOBAL_ORIGIN")
        assert command(rig, M.MAV_CMD_GET_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
        host.run_for(0.2)
        home = last(rig, "HOME_POSITION")
        assert (origin.latitude, origin.longitude, origin.altitude) == (home.latitude, home.longitude, home.altitude)
        moved = ((home.latitude + 5000) / 1e7, (home.longitude + 5000) / 1e7)  # home moves, the origin stays
        assert command(rig, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, *moved, home.altitude / 1000).result \
            == M.MAV_RESULT_ACCEPTED
        assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN).result == M.MAV_RESULT_ACCEPTED
        host.run_for(0.2)
        again, home = last(rig, "GPS_GLOBAL_ORIGIN"), last(rig, "HOME_POSITION")
        assert (again.latitude, again.longitude) == (origin.latitude, origin.longitude)
        assert abs(home.latitude - origin.latitude - 5000) <= 50  # COMMAND_LONG degrees are float32
        assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE).result == M.MAV_RESULT_ACCEPTED
        host.run_for(0.2)
        state = last(rig, "EXTENDED_SYS_STATE")
        assert (state.vtol_state, state.landed_state) == (M.MAV_VTOL_STATE_UNDEFINED, M.MAV_LANDED_STATE_UNDEFINED)
        assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                       100_000).result == M.MAV_RESULT_ACCEPTED
        before = len(c.of_type("ATTITUDE_QUATERNION"))
        host.run_for(1.0)
        c.poll()
        assert 9 <= len(c.of_type("ATTITUDE_QUATERNION")) - before <= 11
        q, att = last(rig, "ATTITUDE_QUATERNION"), last(rig, "ATTITUDE")
        yaw = math.atan2(2 * (q.q1 * q.q4 + q.q2 * q.q3), 1 - 2 * (q.q3 ** 2 + q.q4 ** 2))
        assert abs(q.q1 ** 2 + q.q2 ** 2 + q.q3 ** 2 + q.q4 ** 2 - 1) < 1e-6
        assert abs(yaw - att.yaw) < 0.01 and abs(yaw - math.radians(-120.0)) < 0.05
    finally:
        c.close()
        host.close()


def test_the_banner_comes_with_a_parameter_list_and_on_do_send_banner(rig):
    """`handle_param_request_list` and DO_SEND_BANNER send `send_banner`: the firmware string
    (version and, where ArduPilot puts its git hash, this simulator's name, as in
    AUTOPILOT_VERSION's flight_custom_version) and the system id, before the first value."""
    c = rig.client
    rig.host.run_for(0.5)
    before = len(texts(rig))
    c.send(c.mav.param_request_list_encode(1, 1))
    run_until(rig.host, [c], lambda: c.of_type("PARAM_VALUE"), 2.0)
    banner = ["ArduRover V4.6.0 (usvswarm)", "usv-swarm SITL boat 1"]
    assert texts(rig)[before:before + 2] == banner
    first_value = next(k for k, m in enumerate(c.received) if m.get_type() == "PARAM_VALUE")
    last_text = max(k for k, m in enumerate(c.received) if m.get_type() == "STATUSTEXT")
    assert last_text < first_value
    before = len(texts(rig))
    assert command(rig, M.MAV_CMD_DO_SEND_BANNER).result == M.MAV_RESULT_ACCEPTED
    assert texts(rig)[before:] == banner
    assert command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(0.1)
    assert bytes(last(rig, "AUTOPILOT_VERSION").flight_custom_version) == b"usvswarm"


def test_change_speed_results_as_rover_gives_them(rig):
    """DO_CHANGE_SPEED: climb/descent speeds DENIED, other types taken as ground speed; FAILED
    where `Mode::set_desired_speed` has no speed to set (MANUAL, a loitering GUIDED boat, a
    velocity target) and below AR_WPNav's 0.05 m/s; to a point the boat drives at it."""
    from tests.autopilot_sim.helpers import POS_ONLY, speed_heading

    c = rig.client
    assert command(rig, M.MAV_CMD_DO_CHANGE_SPEED, M.SPEED_TYPE_CLIMB_SPEED, 1.0).result == M.MAV_RESULT_DENIED
    assert command(rig, M.MAV_CMD_DO_CHANGE_SPEED, 7, 3.0).result == M.MAV_RESULT_FAILED  # MANUAL: none to set
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED and arm(rig).result == M.MAV_RESULT_ACCEPTED
    assert command(rig, M.MAV_CMD_DO_CHANGE_SPEED, M.SPEED_TYPE_GROUNDSPEED, 1.0).result == M.MAV_RESULT_FAILED  # loiter
    velocity(rig, 1.0, 0.0)
    rig.host.run_for(0.2)
    assert command(rig, M.MAV_CMD_DO_CHANGE_SPEED, M.SPEED_TYPE_GROUNDSPEED, 1.0).result == M.MAV_RESULT_FAILED
    c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, POS_ONLY,
                                                      300, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    rig.host.run_for(0.2)
    for slow in (-1.0, 0.0, 0.04):
        assert command(rig, M.MAV_CMD_DO_CHANGE_SPEED, M.SPEED_TYPE_GROUNDSPEED, slow).result == M.MAV_RESULT_FAILED
    assert command(rig, M.MAV_CMD_DO_CHANGE_SPEED, 7, 1.0).result == M.MAV_RESULT_ACCEPTED  # taken as ground speed
    c.send(c.mav.param_set_encode(1, 1, b"WP_RADIUS", 2.5, M.MAV_PARAM_TYPE_REAL32))  # a set keeps the speed
    rig.host.run_for(8.0)
    assert abs(speed_heading(rig)[0] - 1.0) < 0.15


def test_set_servo_drives_a_free_output_and_refuses_one_in_use(rig):
    """DO_SET_SERVO (MAVProxy's `servo set`, a payload such as a water sampler): an output
    whose function is none (or RC pass-through) takes the PWM and SERVO_OUTPUT_RAW shows it;
    the steering output (function 26) is in use: FAILED, with ArduPilot's text; output 0 and
    outputs the boat does not have FAILED."""
    c = rig.client
    assert command(rig, M.MAV_CMD_DO_SET_SERVO, 5, 1750).result == M.MAV_RESULT_ACCEPTED
    c.send(c.mav.param_set_encode(1, 1, b"SERVO6_FUNCTION", 56, M.MAV_PARAM_TYPE_INT16))  # RC pass-through 6
    rig.host.run_for(0.1)
    assert command(rig, M.MAV_CMD_DO_SET_SERVO, 6, 1200).result == M.MAV_RESULT_ACCEPTED
    before = len(texts(rig))
    assert command(rig, M.MAV_CMD_DO_SET_SERVO, 1, 1900).result == M.MAV_RESULT_FAILED
    assert texts(rig)[before:] == ["ServoRelayEvent: Channel 1 is already in use"]
    assert command(rig, M.MAV_CMD_DO_SET_SERVO, 0, 1500).result == M.MAV_RESULT_FAILED
    assert command(rig, M.MAV_CMD_DO_SET_SERVO, 17, 1500).result == M.MAV_RESULT_FAILED
    rig.host.run_for(1.0)
    out = last(rig, "SERVO_OUTPUT_RAW")
    assert (out.servo5_raw, out.servo6_raw, out.servo7_raw) == (1750, 1200, 0)
    assert out.servo1_raw != 1900 and 1100 <= out.servo1_raw <= 1900


def test_a_missions_set_servo_items_run_as_auto_reaches_them(rig):
    """DO_SET_SERVO and DO_REPEAT_SERVO items in a mission run when AUTO comes to them (AP_Mission.s do
    commands): output 5 reads 1600 on the way to the first waypoint, 1100 after it; an item
    for the steering output is refused with ArduPilot's text and the mission goes on."""
    from tests.autopilot_sim.helpers import DoItem, upload_mission

    c = rig.client
    servo = M.MAV_CMD_DO_SET_SERVO
    items = [DoItem(servo, 5, 1600), (15, 0), DoItem(servo, 5, 1100), DoItem(servo, 1, 1900),
             DoItem(M.MAV_CMD_DO_REPEAT_SERVO, 6, 1900, -1, 1.0), (15, 15)]
    assert upload_mission(rig, items) == M.MAV_MISSION_ACCEPTED
    assert set_mode(rig, 10).result == M.MAV_RESULT_ACCEPTED and arm(rig).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(1.0)
    assert last(rig, "SERVO_OUTPUT_RAW").servo5_raw == 1600
    assert run_until(rig.host, [c], lambda: any(m.seq == 2 for m in c.of_type("MISSION_ITEM_REACHED")), 60.0)
    rig.host.run_for(1.0)
    assert last(rig, "SERVO_OUTPUT_RAW").servo5_raw == 1100
    assert "ServoRelayEvent: Channel 1 is already in use" in texts(rig)
    assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000).result \
        == M.MAV_RESULT_ACCEPTED  # 20 Hz: the default rate could sample one phase of the toggles only
    c.clear()
    rig.host.run_for(2.0)
    c.poll()
    assert {m.servo6_raw for m in c.of_type("SERVO_OUTPUT_RAW")} == {1900, 1500}  # the repeat item toggles
    assert run_until(rig.host, [c], lambda: "Mission Complete" in texts(rig), 60.0)


def test_repeat_servo_toggles_an_output_between_its_pwm_and_trim(rig):
    """DO_REPEAT_SERVO (`AP_ServoRelayEvents::do_repeat_servo`): 2 cycles of 2 s on output 5
    give 1800, trim, 1800, trim a second apart, then the trim stays; an output in use is
    FAILED; a DO_SET_SERVO on the output cancels a repeat for ever (count -1)."""
    c = rig.client
    assert command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000).result \
        == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(1.5)
    assert command(rig, M.MAV_CMD_DO_REPEAT_SERVO, 1, 1800, 2, 2.0).result == M.MAV_RESULT_FAILED  # steering
    c.clear()
    assert command(rig, M.MAV_CMD_DO_REPEAT_SERVO, 5, 1800, 2, 2.0).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(6.0)
    c.poll()
    seen = [m.servo5_raw for m in c.of_type("SERVO_OUTPUT_RAW")]
    changes = [v for k, v in enumerate(seen) if k == 0 or v != seen[k - 1]]
    assert changes == [1800, 1500, 1800, 1500]
    run = [sum(1 for _ in g) for _, g in itertools.groupby(seen)]
    assert all(17 <= n <= 23 for n in run[1:3])  # a second (20 frames at 20 Hz) each, in 10 Hz steps
    assert command(rig, M.MAV_CMD_DO_REPEAT_SERVO, 5, 1700, -1, 1.0).result == M.MAV_RESULT_ACCEPTED
    c.clear()
    rig.host.run_for(3.0)
    c.poll()
    assert [m.servo5_raw for m in c.of_type("SERVO_OUTPUT_RAW")].count(1700) >= 20  # still toggling
    assert command(rig, M.MAV_CMD_DO_SET_SERVO, 5, 1234).result == M.MAV_RESULT_ACCEPTED
    rig.host.run_for(2.0)
    c.clear()
    rig.host.run_for(1.0)
    c.poll()
    assert {m.servo5_raw for m in c.of_type("SERVO_OUTPUT_RAW")} == {1234}


def test_set_reverse_backs_the_boat_stern_first_to_its_waypoints(rig):
    """DO_SET_REVERSE (`Mode::set_reversed` -> `AR_WPNav::set_reversed`): ACCEPTED in any mode;
    with param1 1 waypoint navigation backs up, the stern towards the point and the speed
    negative, until param1 0, a boot or entering an autopilot mode other than AUTO
    (`Mode::init_reversed_flag`); velocity setpoints are not waypoint navigation and drive
    ahead."""
    pos = here(rig)
    reversed_ = rig.host.fleet.ctl.reversed
    assert command(rig, M.MAV_CMD_DO_SET_REVERSE, 1).result == M.MAV_RESULT_ACCEPTED  # MANUAL: taken, kept
    assert bool(reversed_[0])
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED and not reversed_[0]  # entering GUIDED clears it
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED
    assert command(rig, M.MAV_CMD_DO_SET_REVERSE, 1).result == M.MAV_RESULT_ACCEPTED
    lat = pos.lat + 2000  # about 22 m north
    ack = command_int(rig, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, pos.lon, 0.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    c = rig.client
    run_until(rig.host, [c], lambda: last(rig, "GLOBAL_POSITION_INT").vx > 50, 20.0)  # under way north
    boat = rig.host.boats[0]
    dyn = rig.host.fleet.dyn
    assert dyn.surge_mps[0] < -0.5  # moving astern
    assert abs(math.remainder(float(dyn.yaw_rad[0]) - math.pi, 2 * math.pi)) < 0.35  # bow south
    assert run_until(rig.host, [c], lambda: abs(last(rig, "GLOBAL_POSITION_INT").lat - lat) < 300, 40.0)
    assert command(rig, M.MAV_CMD_DO_SET_REVERSE, 0).result == M.MAV_RESULT_ACCEPTED  # ahead again
    ack = command_int(rig, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, pos.lon + 4000, 0.0)  # east
    assert ack.result == M.MAV_RESULT_ACCEPTED
    run_until(rig.host, [c], lambda: last(rig, "GLOBAL_POSITION_INT").vy > 100, 20.0)
    assert dyn.surge_mps[0] > 0.5
    assert command(rig, M.MAV_CMD_DO_SET_REVERSE, 1).result == M.MAV_RESULT_ACCEPTED
    for _ in range(30):  # a velocity setpoint drives ahead whatever the navigator's direction
        velocity(rig, 0.0, 1.5)
        rig.host.run_for(0.1)
    assert dyn.surge_mps[0] > 0.5 and bool(reversed_[0])
    assert set_mode(rig, 4).result == M.MAV_RESULT_ACCEPTED and bool(reversed_[0])  # HOLD keeps it
    assert set_mode(rig, 11).result == M.MAV_RESULT_ACCEPTED and not reversed_[0]  # RTL clears it
    assert command(rig, M.MAV_CMD_DO_SET_REVERSE, 1).result == M.MAV_RESULT_ACCEPTED
    boat.power_off()
    boat.boot(rig.host.now_us)
    assert not reversed_[0]  # a boot drives ahead
