"""Well-formed commands with values at the far edge of what their fields carry: a boat
answers them as ArduPilot does and goes on, it never stops on them."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.autopilot_sim.helpers import POS_ONLY, command, set_mode
from tests.mavclient import run_until


def _alive_after(rig, seconds: float) -> list:
    """The heartbeats the boat sends over `seconds` of sim time (it is not stopped)."""
    c = rig.client
    c.poll()
    before = len(c.of_type("HEARTBEAT"))
    rig.host.run_for(seconds)
    c.poll()
    assert not rig.host.failures
    return c.of_type("HEARTBEAT")[before:]


@pytest.mark.parametrize("frame, x, y", [(M.MAV_FRAME_LOCAL_OFFSET_NED, 0.0, 7.0e6),  # 7000 km east
                                         (M.MAV_FRAME_LOCAL_NED, 1.0e8, 0.0),  # past the pole
                                         (M.MAV_FRAME_LOCAL_NED, -3.0e38, 0.0),
                                         (M.MAV_FRAME_BODY_NED, 3.0e38, 3.0e38)])  # float32's largest
def test_a_position_target_anywhere_is_held_on_the_globe_and_reported(rig, frame, x, y):
    """Rover keeps a GUIDED position target as a Location (`Location::offset`: latitude
    limited, longitude wrapped), so its POSITION_TARGET_GLOBAL_INT always fits the wire."""
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
    c = rig.client
    c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, frame, POS_ONLY, x, y, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    c.poll()
    here = c.of_type("GLOBAL_POSITION_INT")[-1]

    def far() -> list:  # the new target: at least 10 km off (the stop point GUIDED began with is not)
        return [t for t in c.of_type("POSITION_TARGET_GLOBAL_INT")
                if abs(t.lat_int - here.lat) + abs(t.lon_int - here.lon) > 1_000_000]

    run_until(rig.host, [c], far, 3.0)
    assert far(), "no POSITION_TARGET_GLOBAL_INT of the target"
    assert all(abs(t.lat_int) <= 900_000_000 and abs(t.lon_int) <= 1_800_000_000 for t in far())
    assert len(_alive_after(rig, 3.0)) >= 2


@pytest.mark.parametrize("asked_us", [1e19, 3.0e38, 61e6])
def test_a_message_interval_longer_than_a_minute_is_a_minute(rig, asked_us):
    """`GCS_MAVLINK::set_message_interval` holds intervals to 60 s and accepts."""
    ack = command(rig, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, asked_us)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    c = rig.client
    assert command(rig, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD).result == M.MAV_RESULT_ACCEPTED
    reply = [m for m in c.of_type("MESSAGE_INTERVAL") if m.message_id == M.MAVLINK_MSG_ID_VFR_HUD][-1]
    assert reply.interval_us == 60_000_000
    assert len(_alive_after(rig, 2.0)) >= 1


@pytest.mark.parametrize("msgid", [-1, 70_000, 4.2e9])
def test_asking_the_interval_of_an_id_past_uint16_is_answered_not_a_crash(rig, msgid):
    """MESSAGE_INTERVAL's id is a uint16: the reply carries the id truncated, and FAILED."""
    ack = command(rig, M.MAV_CMD_GET_MESSAGE_INTERVAL, msgid)
    assert ack is not None and ack.result == M.MAV_RESULT_FAILED
    assert [m.interval_us for m in rig.client.of_type("MESSAGE_INTERVAL")][-1:] == [0]
    assert len(_alive_after(rig, 2.0)) >= 1
