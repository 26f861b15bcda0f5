"""The MAVLink FTP server of a boat, over real TCP with pymavlink-packed FILE_TRANSFER_PROTOCOL
frames, checked against ArduPilot's GCS_FTP behaviour; and hostile payloads (hypothesis)."""

from __future__ import annotations

import errno
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from MAVProxy.modules.lib.param_ftp import ftp_param_decode
from MAVProxy.modules.mavproxy_ftp import FTPWorker
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.ftp import (
    DATA_LEN,
    MAX_SESSIONS,
    PAYLOAD_LEN,
    FtpError,
    FtpServer,
    Op,
    Packet,
)
from autopilot_sim.ftp_files import BoatFilesystem, pack_params
from autopilot_sim.mission import MissionItem
from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock
from tests.autopilot_sim.conftest import Rig, make_host
from tests.autopilot_sim.helpers import command, last, upload_mission
from tests.mavclient import MavClient, run_until


class Ftp:
    """An FTP client of the boat on `rig`, one request at a time, waiting in sim time."""

    def __init__(self, rig: Rig, client: MavClient | None = None) -> None:
        self.rig = rig
        self.client = client or rig.client
        self.seq = 0

    def request(self, opcode: int, session: int = 0, data: bytes = b"", offset: int = 0,
                size: int | None = None, seq: int | None = None) -> list[Packet]:
        """Send one request; the replies to it (all of a burst), in arrival order."""
        c = self.client
        self.seq = self.seq + 1 if seq is None else seq
        req = Packet(self.seq, session, opcode, len(data) if size is None else size, 0, 0, offset, data)
        before = len(c.of_type("FILE_TRANSFER_PROTOCOL"))
        c.send(c.mav.file_transfer_protocol_encode(0, 1, 1, req.pack()))
        got = lambda: c.of_type("FILE_TRANSFER_PROTOCOL")[before:]  # noqa: E731
        assert run_until(self.rig.host, [c], got, 1.0), f"no reply to opcode {opcode}"
        self.rig.host.run_for(0.06)  # a burst goes out in one tick: collect all of it
        c.poll()
        msgs = got()
        for m in msgs:
            assert (m.target_system, m.target_component) == (c.mav.srcSystem, c.mav.srcComponent)
            assert len(bytes(m.payload)) == PAYLOAD_LEN
        return [Packet.parse(bytes(m.payload)) for m in msgs]

    def one(self, opcode: int, **kw) -> Packet:
        replies = self.request(opcode, **kw)
        assert len(replies) == 1, replies
        r = replies[0]
        assert (r.seq, r.req_opcode) == ((self.seq + 1) & 0xFFFF, opcode)
        return r


def nak(reply: Packet) -> tuple[int, ...]:
    assert reply.opcode == Op.NAK and reply.size in (1, 2)
    return tuple(reply.data[:reply.size])


def path(text: str) -> bytes:
    return text.encode()


@pytest.fixture
def ftp(tcp_rig):
    return Ftp(tcp_rig)


def boat_rows(rig):
    return rig.host.boats[0].param_protocol.ftp_rows()


def test_open_read_and_terminate_as_the_mavlink_ftp_sequence(ftp, tcp_rig):
    assert ftp.one(Op.RESET_SESSIONS).opcode == Op.ACK
    opened = ftp.one(Op.OPEN_FILE_RO, session=7, data=path("@PARAM/param.pck"))
    assert opened.opcode == Op.ACK and opened.session == 7 and opened.size == 4
    rows = boat_rows(tcp_rig)
    assert struct.unpack("<I", opened.data[:4])[0] == len(rows) * 12
    whole = pack_params(rows, DATA_LEN)
    r = ftp.one(Op.READ_FILE, session=7, offset=0, size=DATA_LEN)
    assert r.opcode == Op.ACK and r.offset == 0 and r.data[:r.size] == whole[:DATA_LEN]
    r = ftp.one(Op.READ_FILE, session=7, offset=DATA_LEN, size=DATA_LEN)
    assert r.data[:r.size] == whole[DATA_LEN:2 * DATA_LEN]
    assert nak(ftp.one(Op.READ_FILE, session=7, offset=len(whole), size=DATA_LEN)) == (FtpError.EOF,)
    assert ftp.one(Op.TERMINATE_SESSION, session=7).opcode == Op.ACK
    assert nak(ftp.one(Op.READ_FILE, session=7, size=10)) == (FtpError.FILE_NOT_FOUND,)
    # the boat announces the service
    assert command(tcp_rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert last(tcp_rig, "AUTOPILOT_VERSION").capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP


def test_burst_read_streams_the_file_with_advancing_seq_then_eof(ftp, tcp_rig):
    c = tcp_rig.client
    c.send(c.mav.param_set_encode(1, 1, b"CRUISE_SPEED", 3.25, M.MAV_PARAM_TYPE_REAL32))
    assert ftp.one(Op.OPEN_FILE_RO, session=1, data=path("@PARAM/param.pck?withdefaults=1")).opcode == Op.ACK
    replies = ftp.request(Op.BURST_READ_FILE, session=1, size=80)
    *acks, eof = replies
    assert [r.seq for r in replies] == list(range(ftp.seq + 1, ftp.seq + 1 + len(replies)))
    assert all(r.opcode == Op.ACK and r.req_opcode == Op.BURST_READ_FILE for r in acks)
    assert [r.offset for r in acks] == [80 * i for i in range(len(acks))]
    assert [r.burst_complete for r in acks] == [0] * (len(acks) - 1) + [1]
    data = b"".join(r.data[:r.size] for r in acks)
    assert acks[-1].size < 80 and nak(eof) == (FtpError.EOF,) and eof.offset == len(data)
    decoded = ftp_param_decode(data)
    c.clear()
    c.send(c.mav.param_request_list_encode(1, 1))
    rows = boat_rows(tcp_rig)
    assert run_until(tcp_rig.host, [c], lambda: len(c.of_type("PARAM_VALUE")) == len(rows), 2.0)
    assert {n.decode(): v for n, v, _ in decoded.params} == \
           {m.param_id: pytest.approx(m.param_value) for m in c.of_type("PARAM_VALUE")}
    defaults = {n.decode(): v for n, v, _ in decoded.defaults}
    assert defaults["CRUISE_SPEED"] == 2.0 and dict((n.decode(), v) for n, v, _ in decoded.params)["CRUISE_SPEED"] == 3.25


def test_an_out_of_range_integer_set_is_refused_and_the_file_still_packs(ftp, tcp_rig):
    c = tcp_rig.client
    c.send(c.mav.param_set_encode(1, 1, b"CRUISE_THROTTLE", 300, M.MAV_PARAM_TYPE_INT8))
    assert run_until(tcp_rig.host, [c], lambda: c.of_type("PARAM_VALUE"), 1.0)
    assert c.of_type("PARAM_VALUE")[-1].param_value == 50  # refused (0..100): the value held
    c.send(c.mav.param_set_encode(1, 1, b"CRUISE_THROTTLE", 100, M.MAV_PARAM_TYPE_INT8))
    assert run_until(tcp_rig.host, [c], lambda: c.of_type("PARAM_VALUE")[-1].param_value == 100, 1.0)
    assert ftp.one(Op.OPEN_FILE_RO, session=1, data=path("@PARAM/param.pck")).opcode == Op.ACK
    *acks, _ = ftp.request(Op.BURST_READ_FILE, session=1)
    decoded = ftp_param_decode(b"".join(r.data[:r.size] for r in acks))
    assert dict((n.decode(), v) for n, v, _ in decoded.params)["CRUISE_THROTTLE"] == 100


def test_list_directory_pages_entries_and_ends_with_eof(ftp):
    root = ftp.one(Op.LIST_DIRECTORY, data=path("/"))
    assert root.opcode == Op.ACK
    assert [e for e in root.data[:root.size].split(b"\0") if e] == [b"D@PARAM", b"D@MISSION"]
    listing = ftp.one(Op.LIST_DIRECTORY, data=path("@MISSION/"))
    assert [e for e in listing.data[:listing.size].split(b"\0") if e] == \
           [b"Fmission.dat\t1048576", b"Ffence.dat\t1048576", b"Frally.dat\t1048576"]
    page2 = ftp.one(Op.LIST_DIRECTORY, data=path("@MISSION"), offset=2)
    assert page2.offset == 2 and page2.data[:page2.size].split(b"\0")[0] == b"Frally.dat\t1048576"
    assert nak(ftp.one(Op.LIST_DIRECTORY, data=path("@MISSION"), offset=3)) == (FtpError.EOF,)
    assert nak(ftp.one(Op.LIST_DIRECTORY, data=path("@LOGS"))) == (FtpError.FILE_NOT_FOUND,)
    assert nak(ftp.one(Op.LIST_DIRECTORY, data=path("@PARAM"), size=3)) == (FtpError.INVALID_DATA_SIZE,)


def test_crc32_is_ardupilots_over_the_file_read_in_64_byte_blocks(ftp, tcp_rig, tmp_path):
    r = ftp.one(Op.CALC_FILE_CRC32, data=path("@PARAM/param.pck"))
    assert r.opcode == Op.ACK and r.size == 4
    local = tmp_path / "param.pck"
    local.write_bytes(pack_params(boat_rows(tcp_rig), 64))
    # MAVProxy's `ftp crclocal` computes ArduPilot's CRC of a local file
    assert struct.unpack("<I", r.data[:4])[0] == FTPWorker.local_file_crc(None, str(local))
    assert nak(ftp.one(Op.CALC_FILE_CRC32, data=path("@PARAM/nope"))) == (FtpError.FILE_NOT_FOUND,)
    assert nak(ftp.one(Op.CALC_FILE_CRC32, data=path("@PARAM/param.pck?start=999"))) == \
           (FtpError.FAIL_ERRNO, errno.EINVAL)


def test_write_opcodes_are_refused_read_only_and_bad_requests_nak(ftp):
    for op in (Op.CREATE_FILE, Op.OPEN_FILE_WO, Op.REMOVE_FILE, Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY):
        assert nak(ftp.one(op, session=2, data=path("@PARAM/param.pck"))) == (FtpError.FAIL_ERRNO, errno.EROFS)
    assert nak(ftp.one(Op.RENAME, session=2, data=b"@PARAM/a\0@PARAM/b")) == (FtpError.FAIL_ERRNO, errno.EROFS)
    assert nak(ftp.one(Op.RENAME, session=2, data=b"@PARAM/a\0@PARAM/b", size=30)) == (FtpError.INVALID_DATA_SIZE,)
    assert nak(ftp.one(Op.WRITE_FILE, session=2, data=b"xyz")) == (FtpError.FILE_NOT_FOUND,)
    assert ftp.one(Op.OPEN_FILE_RO, session=2, data=path("@PARAM/param.pck")).opcode == Op.ACK
    assert nak(ftp.one(Op.WRITE_FILE, session=2, data=b"xyz")) == (FtpError.FAIL,)
    assert nak(ftp.one(Op.CREATE_FILE, session=2, data=path("@PARAM/x"))) == (FtpError.FAIL,)
    assert nak(ftp.one(Op.OPEN_FILE_RO, session=2, data=path("@PARAM/param.pck"))) == (FtpError.FAIL,)
    assert nak(ftp.one(Op.TRUNCATE_FILE, session=2, data=path("@PARAM/param.pck"))) == (FtpError.FAIL,)
    assert nak(ftp.one(99, session=2)) == (FtpError.FAIL,)
    assert nak(ftp.one(Op.READ_FILE, session=2, size=240)) == (FtpError.INVALID_DATA_SIZE,)
    assert nak(ftp.one(Op.OPEN_FILE_RO, session=3, data=path("@PARAM/param.pck?count=65535"))) == \
           (FtpError.FAIL_ERRNO, errno.EINVAL)
    assert nak(ftp.one(Op.OPEN_FILE_RO, session=3, data=path("@MISSION/mission.pck"))) == (FtpError.FILE_NOT_FOUND,)
    assert ftp.one(Op.NONE, session=3).opcode == Op.ACK


def test_five_sessions_then_no_session_until_one_has_been_idle_3_s(ftp, tcp_rig):
    for s in range(MAX_SESSIONS):
        assert ftp.one(Op.OPEN_FILE_RO if s == 0 else Op.NONE, session=s,
                       data=path("@PARAM/param.pck") if s == 0 else b"").opcode == Op.ACK
    busy = ftp.one(Op.NONE, session=9)
    assert nak(busy) == (FtpError.NO_SESSIONS_AVAILABLE,)
    assert tcp_rig.host.boats[0].file_transfer.server.counters.no_session == 1
    tcp_rig.host.run_for(3.1)
    # the same request again is run afresh (a NoSessionsAvailable reply is never replayed),
    # taking over session 0, the oldest, whose file is closed
    assert ftp.one(Op.NONE, session=9, seq=ftp.seq).opcode == Op.ACK
    assert nak(ftp.one(Op.READ_FILE, session=0, size=10)) == (FtpError.FILE_NOT_FOUND,)


def test_an_idle_session_loses_its_file_after_20_s(ftp, tcp_rig):
    assert ftp.one(Op.OPEN_FILE_RO, session=4, data=path("@PARAM/param.pck")).opcode == Op.ACK
    tcp_rig.host.run_for(19.0)
    assert ftp.one(Op.READ_FILE, session=4, size=10).opcode == Op.ACK
    tcp_rig.host.run_for(20.5)
    assert nak(ftp.one(Op.READ_FILE, session=4, size=10)) == (FtpError.FILE_NOT_FOUND,)


def test_a_repeated_request_gets_the_same_reply_instead_of_running_again(ftp):
    first = ftp.one(Op.OPEN_FILE_RO, session=5, data=path("@PARAM/param.pck"), seq=41)
    again = ftp.one(Op.OPEN_FILE_RO, session=5, data=path("@PARAM/param.pck"), seq=41)
    assert first.opcode == again.opcode == Op.ACK and first.pack() == again.pack()
    assert nak(ftp.one(Op.OPEN_FILE_RO, session=5, data=path("@PARAM/param.pck"), seq=42)) == (FtpError.FAIL,)
    wrapped = ftp.one(Op.NONE, session=5, seq=0xFFFF)
    assert wrapped.seq == 0


def test_clients_vanishing_with_param_pck_open_hold_its_four_slots_for_20_s():
    """As on ArduPilot: a session left without TerminateSession keeps its file until it has
    been idle 20 s, and a directory holds 4 open files."""
    server = FtpServer(BoatFilesystem(_BOAT.param_protocol.ftp_rows, lambda: ([], 0)))
    name = b"@PARAM/param.pck"

    def open_from(sender: str, now_us: int) -> Packet:
        return Packet.parse(server.handle(Packet(1, 0, Op.OPEN_FILE_RO, len(name), data=name).pack(),
                                          sender, now_us)[0])

    assert all(open_from(f"gone{k}", k * 1000).opcode == Op.ACK for k in range(4))
    assert nak(open_from("new", 5_000_000)) == (FtpError.FAIL_ERRNO, errno.ENFILE)
    assert open_from("newer", 20_004_000).opcode == Op.ACK  # the first ones were idle 20 s


def test_reset_sessions_closes_only_the_senders_sessions(tcp_rig):
    a = Ftp(tcp_rig)
    b = Ftp(tcp_rig, MavClient.tcp(tcp_rig.port_of(0), sysid=254))
    try:
        for client in (a, b):
            assert client.one(Op.OPEN_FILE_RO, session=0, data=path("@PARAM/param.pck")).opcode == Op.ACK
        assert a.one(Op.RESET_SESSIONS).opcode == Op.ACK
        assert nak(a.one(Op.READ_FILE, session=0, size=10)) == (FtpError.FILE_NOT_FOUND,)
        assert b.one(Op.READ_FILE, session=0, size=10).opcode == Op.ACK
    finally:
        b.client.close()


def test_mission_dat_holds_the_uploaded_mission_with_home_first(ftp, tcp_rig):
    assert upload_mission(tcp_rig, [(20, 0), (20, 20)]) == M.MAV_MISSION_ACCEPTED
    assert ftp.one(Op.OPEN_FILE_RO, session=6, data=path("@MISSION/mission.dat")).opcode == Op.ACK
    *acks, eof = ftp.request(Op.BURST_READ_FILE, session=6)
    data = b"".join(r.data[:r.size] for r in acks)
    assert struct.unpack("<HHHHH", data[:10]) == (0x763D, M.MAV_MISSION_TYPE_MISSION, 0, 0, 3)
    cls = M.MAVLink_mission_item_int_message
    c = tcp_rig.client
    for seq in range(3):
        wire = cls.unpacker.unpack(data[10 + seq * 38:10 + (seq + 1) * 38])
        item = cls(*[wire[cls.orders[k]] for k in range(len(wire))])
        c.clear()
        c.send(c.mav.mission_request_int_encode(1, 1, seq, 0))
        assert run_until(tcp_rig.host, [c], lambda: c.of_type("MISSION_ITEM_INT"), 1.0)
        got = c.of_type("MISSION_ITEM_INT")[-1]
        assert (item.seq, item.command, item.frame, item.x, item.y, item.current) == \
               (got.seq, got.command, got.frame, got.x, got.y, got.current)
    assert nak(eof) == (FtpError.EOF,)


# ---------------------------------------------------------------- hostile input

PAYLOADS = st.one_of(
    st.binary(max_size=PAYLOAD_LEN + 8),
    st.builds(lambda seq, session, op, size, offset, data: Packet(
        seq, session, op, size, 0, 0, offset, data).pack(),
        st.integers(0, 0xFFFF), st.integers(0, 8), st.sampled_from([*Op, 16, 77, 255]),
        st.integers(0, 255), st.one_of(st.integers(0, 4000), st.integers(0, 0xFFFFFFFF)),
        st.one_of(st.sampled_from([b"@PARAM/param.pck", b"@PARAM/param.pck?withdefaults=1&start=3",
                                   b"@MISSION/mission.dat", b"/", b"@PARAM", b"@PARAM/param.pck?count=",
                                   b"@MISSION/fence.dat\0junk"]),
                  st.binary(max_size=DATA_LEN))))


def _check_replies(request: bytes, replies: list[bytes], last_reply: bytes | None) -> None:
    """Well-formed replies to `request`: ACK/NAK on its session, NAK codes valid (errno only
    with FailErrno), burst packets numbered on; NoSessionsAvailable, whatever the opcode; or,
    for a repeated sequence number, the last reply sent to that sender again, byte for byte
    (as ArduPilot replays it)."""
    req = Packet.parse(request)
    eaten = req.opcode in (Op.ACK, Op.NAK) and req.size <= DATA_LEN
    if not replies:
        assert eaten, "every request but a client's ACK/NAK is answered"
        return
    first = Packet.parse(replies[0])
    assert first.seq == (req.seq + 1) & 0xFFFF
    if first.req_opcode == req.opcode and first.opcode == Op.NAK \
            and first.data[0] == FtpError.NO_SESSIONS_AVAILABLE:  # whatever the opcode
        assert len(replies) == 1 and first.size == 1
        return
    if eaten or first.req_opcode != req.opcode:
        assert replies == [last_reply]
        return
    for i, raw in enumerate(replies):
        assert len(raw) == PAYLOAD_LEN
        r = Packet.parse(raw)
        assert r.opcode in (Op.ACK, Op.NAK) and r.session == req.session
        assert r.req_opcode == req.opcode and r.size <= DATA_LEN
        if r.opcode == Op.NAK:
            assert r.size in (1, 2) and r.data[0] in set(FtpError) - {FtpError.NONE}
            assert (r.size == 2) == (r.data[0] == FtpError.FAIL_ERRNO)
        if i:
            assert req.opcode == Op.BURST_READ_FILE
            assert r.seq == (Packet.parse(replies[i - 1]).seq + 1) & 0xFFFF


_BOAT = SitlHost(FleetConfig(), 1, LockstepClock(), base_port=None).boats[0]
_MISSION = [MissionItem(i, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, -353632610 + i, 1491652300, 0.0)
            for i in range(12)]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), PAYLOADS, st.integers(0, 5_000_000)), max_size=20))
def test_any_request_sequence_from_any_senders_gets_well_formed_replies(steps):
    """Random and near-valid payloads, interleaved between three senders over sim time."""
    server = FtpServer(BoatFilesystem(_BOAT.param_protocol.ftp_rows, lambda: (_MISSION, 1)))
    now = 0
    last: dict[int, bytes] = {}
    for sender, payload, dt_us in steps:
        now += dt_us
        replies = server.handle(payload, sender, now)
        _check_replies(payload, replies, last.get(sender))
        if replies:
            last[sender] = replies[-1]
    assert server.counters.requests == len(steps)


@settings(max_examples=15, deadline=None)
@given(st.lists(PAYLOADS, min_size=1, max_size=30))
def test_hostile_ftp_frames_over_tcp_get_naks_and_the_boat_flies_on(payloads):
    host = make_host()
    c = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    try:
        for payload in payloads:
            c.send(c.mav.file_transfer_protocol_encode(0, 1, 1, Packet.parse(payload).pack()))
        server = host.boats[0].file_transfer.server
        assert run_until(host, [c], lambda: server.counters.requests == len(payloads), 2.0)
        host.run_for(0.1)
        c.poll()
        replies = [Packet.parse(bytes(m.payload)) for m in c.of_type("FILE_TRANSFER_PROTOCOL")]
        assert all(r.opcode in (Op.ACK, Op.NAK) for r in replies)
        answered = [q for q in map(Packet.parse, payloads) if q.opcode not in (Op.ACK, Op.NAK) or q.size > DATA_LEN]
        assert len(replies) >= len(answered)
        c.clear()
        assert run_until(host, [c], lambda: c.of_type("HEARTBEAT"), 2.0)
    finally:
        c.close()
        host.close()
