"""Signing, hostile input and several clients and boats at once, over real sockets."""

from __future__ import annotations

import math
import socket

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.scenario import BoatConfig, FleetConfig
from bridge.mavlink_codec import signing_timestamp_from_unix
from tests.autopilot_sim.conftest import Rig, make_host
from tests.autopilot_sim.helpers import command, fly, guided_armed, last, set_mode, texts, velocity
from tests.mavclient import MavClient, run_until

KEY = bytes(range(1, 33))
#: A client's signing clock near the simulated boats' (FleetConfig.epoch_unix_s).
NOW_TS = signing_timestamp_from_unix(FleetConfig().epoch_unix_s)


def _signed_client(port: int, key: bytes = KEY, timestamp: int = 1, **kw) -> MavClient:
    c = MavClient.tcp(port, **kw)
    c.mav.signing.secret_key = key
    c.mav.signing.sign_outgoing = True
    c.mav.signing.timestamp = timestamp
    c.mav.signing.link_id = 1
    return c


def test_signing_accepts_signed_rejects_unsigned_wrong_key_and_replay():
    host = make_host(boats=[BoatConfig(signing_key_hex=KEY.hex())])
    port = int(host.endpoints[0][1].rsplit(":", 1)[1])
    good = _signed_client(port, timestamp=NOW_TS)
    good.mav.signing.secret_key = KEY
    rig = Rig(host, good)
    ack = set_mode(rig, 15)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert ack._signed  # the boat signs its replies, and the client verified them
    boat = host.boats[0]
    unsigned = MavClient.tcp(port)
    unsigned.send(unsigned.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
    wrong = _signed_client(port, key=bytes(32 * [9]), timestamp=NOW_TS)
    wrong.send(wrong.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
    host.run_for(0.2)
    for c in (unsigned, wrong):
        c.poll()
        assert not c.of_type("COMMAND_ACK")
    assert boat.counters.unsigned_rejected == 1 and boat.counters.signature_failures == 1
    # Replay a captured signed frame: rejected.
    frame = good.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0).pack(good.mav)
    good.send_raw(frame)
    host.run_for(0.2)
    good.send_raw(frame)
    host.run_for(0.2)
    good.poll()
    assert len([a for a in good.of_type("COMMAND_ACK") if a.command == M.MAV_CMD_DO_SET_MODE]) == 2
    assert boat.counters.signature_failures == 2
    assert boat.mode == 4
    for c in (good, unsigned, wrong):
        c.close()
    host.close()


def test_setup_signing_enables_and_all_zero_key_disables(tcp_rig):
    rig = tcp_rig
    c = rig.client
    c.send(c.mav.setup_signing_encode(1, 1, list(KEY), NOW_TS))
    rig.host.run_for(0.2)
    assert rig.host.boats[0].signing.verifier is not None
    assert command(rig, M.MAV_CMD_DO_SET_MODE, 1, 15) is None  # unsigned now refused
    signed = _signed_client(rig.port_of(0), timestamp=NOW_TS + 5)
    signed.send(signed.mav.setup_signing_encode(1, 1, [0] * 32, NOW_TS + 6))  # a zero key with a stamp: a key
    rig.host.run_for(0.2)
    assert rig.host.boats[0].signing.key.secret == bytes(32)
    signed.mav.signing.secret_key = bytes(32)
    signed.send(signed.mav.setup_signing_encode(1, 1, [0] * 32, 0))  # zero key and stamp: off (load_signing_key)
    rig.host.run_for(0.2)
    assert rig.host.boats[0].signing.verifier is None
    assert command(rig, M.MAV_CMD_DO_SET_MODE, 1, 15).result == M.MAV_RESULT_ACCEPTED
    signed.close()


def test_unsigned_setup_signing_to_an_armed_boat_is_refused(tcp_rig):
    """The takeover from issue 14: a stranger's unsigned SETUP_SIGNING to the owner's armed,
    unsigned boat. Refused, so the owner keeps command; the owner can still set a key once
    disarmed, and then the stranger's signed force-arm fails its signature check."""
    rig, owner = tcp_rig, tcp_rig.client
    boat = rig.host.boats[0]
    guided_armed(rig)
    stranger_key = bytes(32 * [0x5A])
    stranger = _signed_client(rig.port_of(0), key=stranger_key, timestamp=NOW_TS)
    stranger.mav.signing.sign_outgoing = False
    stranger.send(stranger.mav.setup_signing_encode(1, 1, list(stranger_key), NOW_TS))
    rig.host.run_for(0.2)
    assert boat.signing.verifier is None
    assert "Signing setup refused: unsigned while armed" in texts(rig)
    assert set_mode(rig, 4).result == M.MAV_RESULT_ACCEPTED  # the owner still commands
    assert command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    owner.send(owner.mav.setup_signing_encode(1, 1, list(KEY), NOW_TS))
    rig.host.run_for(0.2)
    assert boat.signing.verifier is not None
    stranger.mav.signing.sign_outgoing = True
    stranger.send(stranger.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196,
                                                   0, 0, 0, 0, 0))
    run_until(rig.host, [stranger], lambda: False, 0.3)
    assert not boat.armed and not stranger.of_type("COMMAND_ACK")
    assert boat.counters.signature_failures == 1
    stranger.close()


def test_far_future_stamps_do_not_lock_out_a_fresh_client():
    """A client stamped a day ahead is refused; one 30 min ahead is obeyed; neither, nor a
    SETUP_SIGNING with a day-ahead initial timestamp, makes a fresh client's stream stale
    (the MAVLink C library would move its clock to the newest stamp and refuse it)."""
    day, half_hour = 100_000 * 86_400, 100_000 * 1_800
    host = make_host()
    port = int(host.endpoints[0][1].rsplit(":", 1)[1])
    owner = MavClient.tcp(port)
    owner.send(owner.mav.setup_signing_encode(1, 1, list(KEY), NOW_TS + day))
    host.run_for(0.2)
    boat = host.boats[0]
    assert boat.signing.verifier is not None
    clients = {}
    for sysid, (name, ts, mode, applied) in enumerate((("day_ahead", NOW_TS + day, 4, False),
                                                       ("half_hour_ahead", NOW_TS + half_hour, 15, True),
                                                       ("fresh", NOW_TS + 100_000, 4, True)), 250):
        c = clients[name] = _signed_client(port, timestamp=ts, sysid=sysid)  # one stream each
        before = boat.mode
        c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, mode, 0, 0, 0, 0, 0))
        run_until(host, [c], lambda c=c: c.of_type("COMMAND_ACK"), 0.5)
        assert boat.mode == (mode if applied else before), name
    assert boat.counters.signature_failures == 1
    # The client clocked 30 min ahead refuses the boat's replies itself (pymavlink, like the
    # C library, drops a new stream 60 s behind its own clock); the fresh one hears them.
    assert clients["fresh"].of_type("COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    for c in (owner, *clients.values()):
        c.close()
    host.close()


def test_hostile_bytes_are_counted_and_boat_keeps_serving(tcp_rig):
    rig = tcp_rig
    c = rig.client
    good = c.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(c.mav)
    corrupted = bytearray(good)
    corrupted[11] ^= 0x55
    unknown = bytes([0xFD, 2, 0, 0, 0, 255, 190, 0x21, 0x43, 0x65, 1, 2, 0, 0])
    c.send_raw(b"\x00garbage\xff" * 10 + bytes(corrupted) + unknown + good[:5])
    c.send_raw(good[5:])
    rig.host.run_for(0.2)
    for vx in (float("nan"), float("inf"), -float("inf")):
        c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 3527, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0))
    c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, float("nan"), 0, 0, 0, 0, 0))
    c.send(c.mav.param_set_encode(1, 1, b"CRUISE_SPEED", float("nan"), 9))
    c.send(c.mav.param_set_encode(1, 1, b"NOT_A_PARAM", 1, 9))
    c.send(c.mav.command_long_encode(7, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0))  # other boat
    run_until(rig.host, [c], lambda: False, 0.5)
    snap = rig.host.links()[0].snapshot()
    assert snap.garbage_bytes >= 100 and snap.crc_errors >= 1 and snap.unknown_ids == 1
    boat = rig.host.boats[0]
    assert boat.counters.foreign_target == 1 and boat.mode == 0
    acks = c.of_type("COMMAND_ACK")
    assert [a.result for a in acks if a.command == M.MAV_CMD_DO_CHANGE_SPEED] == [M.MAV_RESULT_DENIED]
    assert "Param NOT_A_PARAM: unknown parameter" in texts(rig)
    assert boat.params.get("CRUISE_SPEED") == 2.0
    guided_armed(rig)  # still served
    for vx in (float("nan"), float("inf")):
        velocity(rig, vx, 0.0)
    rig.host.run_for(1.0)
    assert boat.counters.bad_setpoints >= 2 and math.isfinite(float(rig.host.fleet.dyn.north_m[0]))


def test_a_legacy_mission_item_past_int32_coordinates_is_refused(tcp_rig):
    """MISSION_ITEM carries degrees as floats: 1000 deg * 1e7 fits no int32. Refused, it
    can break neither the MISSION_ITEM_INT nor the FTP mission.dat download."""
    c = tcp_rig.client
    for x, y, result in ((1000.0, 0.0, M.MAV_MISSION_INVALID_PARAM5_X), (0.0, -500.0, M.MAV_MISSION_INVALID_PARAM6_Y)):
        c.clear()
        c.send(c.mav.mission_count_encode(1, 1, 2, 0))
        assert run_until(tcp_rig.host, [c], lambda: c.of_type("MISSION_REQUEST_INT"), 1.0)
        c.send(c.mav.mission_item_encode(1, 1, 0, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, x, y, 0))
        assert run_until(tcp_rig.host, [c], lambda: c.of_type("MISSION_ACK"), 1.0)
        assert c.of_type("MISSION_ACK")[-1].type == result
    assert tcp_rig.host.boats[0].mission.items == []


def test_client_vanishing_mid_frame_leaves_others_served(tcp_rig):
    rig = tcp_rig
    c2 = MavClient.tcp(rig.port_of(0))
    half = c2.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0).pack(c2.mav)
    c2.send_raw(half[:9])
    rig.host.run_for(0.1)
    c2.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    c2.close()
    rig.host.run_for(0.1)
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
    assert rig.host.links()[0].counters.peers_gone == 1


def test_two_clients_on_one_port_replies_to_asker_telemetry_to_all(tcp_rig):
    rig = tcp_rig
    gcs = MavClient.tcp(rig.port_of(0), sysid=254)
    run_until(rig.host, [rig.client, gcs], lambda: False, 0.1)
    ack = set_mode(rig, 15)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    run_until(rig.host, [rig.client, gcs], lambda: False, 1.5)
    assert not gcs.of_type("COMMAND_ACK")
    assert gcs.of_type("HEARTBEAT")[-1].custom_mode == 15
    gcs.close()


def test_out_link_carries_every_boat_and_routes_by_target_system():
    gcs = MavClient.udp_listen()
    host = make_host(count=3, out=f"udpout:127.0.0.1:{gcs.port}")
    gcs.peer = ("127.0.0.1", host.out_link.transport.local_address[1])
    rig = Rig(host, gcs)
    run_until(host, [gcs], lambda: {m.get_srcSystem() for m in gcs.of_type("HEARTBEAT")} == {1, 2, 3}, 2.0)
    ack = command(rig, M.MAV_CMD_DO_SET_MODE, 1, 15, sysid=2)
    assert ack.get_srcSystem() == 2 and ack.result == M.MAV_RESULT_ACCEPTED
    assert [b.mode for b in host.boats] == [0, 15, 0]
    command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=2)
    fly(rig, 3.0, 1.0, 0.0, sysid=2)
    assert host.fleet.dyn.surge_mps[1] > 0.5 and abs(host.fleet.dyn.surge_mps[0]) < 1e-9
    assert [p for _, p in host.endpoints] and len({p for _, p in host.endpoints}) == 3
    gcs.clear()  # a parameter list asked of one boat over the shared link: that boat's, whole
    gcs.send(gcs.mav.param_request_list_encode(3, 1))
    values = lambda: gcs.of_type("PARAM_VALUE")  # noqa: E731
    assert run_until(host, [gcs], lambda: values() and len(values()) >= values()[0].param_count, 5.0)
    assert {m.get_srcSystem() for m in values()} == {3}
    assert sorted(m.param_index for m in values()) == list(range(values()[0].param_count))
    gcs.close()
    host.close()


def test_lockstep_runs_are_deterministic():
    def run():
        host = make_host(count=2, gps_sigma_m=0.5)
        c = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
        rig = Rig(host, c)
        guided_armed(rig)
        fly(rig, 5.0, 1.0, 1.0)
        out = (host.fleet.dyn.north_m.tolist(), host.fleet.est_n_m.tolist(), last(rig, "GLOBAL_POSITION_INT").lat)
        c.close()
        host.close()
        return out
    assert run() == run()


def test_a_signing_boat_takes_a_radios_own_reports_unsigned():
    """ArduPilot's accept_list: RADIO_STATUS and RADIO come from the radio, which cannot sign;
    anything else unsigned is refused and counted."""
    host = make_host(boats=[BoatConfig(signing_key_hex=KEY.hex())])
    c = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    try:
        boat = host.boats[0]
        c.send(c.mav.radio_status_encode(200, 180, 90, 40, 30, 0, 0))
        c.send(c.mav.radio_encode(200, 180, 90, 40, 30, 0, 0))
        host.run_for(0.2)
        assert boat.counters.unsigned_rejected == 0
        c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
        host.run_for(0.2)
        assert boat.counters.unsigned_rejected == 1
    finally:
        c.close()
        host.close()
