"""Many links read at once (`read_links`, over a `FrameTable`) give each link exactly the
frames and counters its own `poll` gives, whatever the bytes: whole frames of any message,
signed or not, garbage, bad CRCs, unknown ids, MAVLink 1 frames, frames split across reads,
peers gone; and batched decoding from the table equals `decode_rows` of the frames."""

from __future__ import annotations

import select

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.frame_table import MAX_FRAMES_PER_CHUNK, FrameTable
from bridge.mavlink_batch import batch_layout, decode_rows
from bridge.mavlink_codec import FrameParser, MavlinkEncoder, SigningKey
from bridge.mavlink_link import MavlinkLink, read_links
from bridge.transport import InProcessTransport

_MESSAGES = [
    M.MAVLink_heartbeat_message(11, 3, 217, 15, 4, 3),
    M.MAVLink_global_position_int_message(1000, -353632610, 1491652300, 584000, 0, 150, -20, 0, 9000),
    M.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0),  # truncated to one byte
    M.MAVLink_local_position_ned_message(1000, 12.5, -3.25, 0.0, 1.5, -0.2, 0.0),
    M.MAVLink_attitude_message(1000, 0.0, 0.0, 1.57, 0.0, 0.0, 0.01),
    M.MAVLink_statustext_message(6, b"a text long enough to take the slow CRC path of the table"),
    M.MAVLink_param_value_message(b"WP_SPEED", 2.0, 9, 400, 3),
]
_ENCODERS = [MavlinkEncoder(3, 1), MavlinkEncoder(7, 1, signing=SigningKey(bytes(range(32))))]

_frame = st.tuples(st.sampled_from(range(len(_MESSAGES))), st.sampled_from([0, 0, 0, 1])).map(
    lambda t: _ENCODERS[t[1]].encode(_MESSAGES[t[0]]))
_v1 = st.just(bytes.fromhex("fe0900000101000000000000000b03d90403") + b"\x00\x00")  # a v1 heartbeat, bad CRC
_unknown = st.just(bytes.fromhex("fd010000000101fefefe00") + b"\x00\x00")  # id 0xfefefe: unknown
_piece = st.one_of(_frame, _frame, _frame, _frame, st.binary(min_size=1, max_size=12), _v1, _unknown)


def _flip(data: bytes, at: int) -> bytes:
    at %= len(data)
    return data[:at] + bytes((data[at] ^ 0x21,)) + data[at + 1:]


_chunk = st.tuples(st.lists(_piece, min_size=1, max_size=5), st.sampled_from(["whole", "whole", "cut", "flip"]),
                   st.integers(0, 400))


def _bytes_of(chunk) -> bytes:
    pieces, how, at = chunk
    data = b"".join(pieces)
    if how == "cut":
        return data[:at % len(data)] or data
    return _flip(data, at) if how == "flip" else data


# Per round, per link: its chunks (a peer gone as an empty chunk), or a prefetch first.
_round = st.lists(st.tuples(st.lists(st.one_of(_chunk, _chunk, _chunk, st.just(None)), max_size=3), st.booleans()),
                  min_size=4, max_size=4)


@settings(max_examples=120, deadline=None)
@given(st.lists(_round, min_size=1, max_size=5), st.booleans())
def test_read_links_gives_every_link_what_its_own_poll_gives(rounds, as_table):
    pairs = [[InProcessTransport.pair() for _ in range(4)] for _ in range(2)]  # twins: polled, read at once
    polled = [MavlinkLink(rx) for _, rx in pairs[0]]
    batched = [MavlinkLink(rx) for _, rx in pairs[1]]
    for rnd in rounds:
        for k, (chunks, prefetch) in enumerate(rnd):
            for side in (0, 1):
                tx = pairs[side][k][0]
                for chunk in chunks:
                    tx.send(b"" if chunk is None else _bytes_of(chunk))
            if prefetch:
                polled[k].prefetch()
                batched[k].prefetch()
        want = [link.poll() for link in polled]
        reads = read_links(batched, min_chunks=0 if as_table else 10**9)
        assert [reads.frames(k) for k in range(4)] == want
        assert reads.counts() == [len(w) for w in want]
        for msgid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            assert reads.only(msgid) == [bool(w) and all(f.msgid == msgid for _, f in w) for w in want]
        of_gpi = [k for k, w in enumerate(want) if w and all(f.msgid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT for _, f in w)]
        if of_gpi:
            got, ref = reads.columns(of_gpi[::-1]), decode_rows([f for k in of_gpi[::-1] for _, f in want[k]])
            assert all(np.array_equal(got[name], ref[name]) for name in ref)
        # the table's rows are the frames of the links it read, link by link; the rest were parsed
        table_frames = [] if reads.table is None else reads.table.frames(reads.table_rows)
        assert table_frames == [f for k in range(4) if not reads.parsed(k) for _, f in reads.frames(k)]
        assert sorted(table_frames + [f for k in range(4) for _, f in reads.parsed(k)]) == sorted(
            f for fs in want for _, f in fs)
        assert [vars(a.snapshot()) for a in polled] == [vars(b.snapshot()) for b in batched]
        assert [vars(a.parser_counters()) for a in polled] == [vars(b.parser_counters()) for b in batched]


def test_links_of_whole_chunks_are_read_from_the_table_and_the_rest_by_their_parsers():
    pairs = [InProcessTransport.pair() for _ in range(3)]
    links = [MavlinkLink(rx) for _, rx in pairs]
    enc = MavlinkEncoder(3, 1)
    telemetry = b"".join(enc.encode(m) for m in _MESSAGES[:4])
    pairs[0][0].send(telemetry)
    pairs[1][0].send(telemetry[:-3])  # the rest comes later: its parser keeps it
    pairs[2][0].send(telemetry)
    reads = read_links(links, min_chunks=0)
    assert [len(reads.parsed(k)) for k in range(3)] == [0, 3, 0]
    assert len(reads.table_rows) == 8 and [len(reads.frames(k)) for k in range(3)] == [4, 3, 4]
    pairs[1][0].send(telemetry[-3:])
    pairs[2][0].send(telemetry)
    reads = read_links(links, min_chunks=0)  # a parser holding bytes reads its link's next chunk
    assert [len(reads.parsed(k)) for k in range(3)] == [0, 1, 0] and len(reads.table_rows) == 4
    assert read_links(links, min_chunks=0).frames(0) == []  # nothing new: idle
    burst = [enc.encode(_MESSAGES[3]) for _ in range(MAX_FRAMES_PER_CHUNK + 1)]
    pairs[0][0].send(b"".join(burst))  # more frames than the table walks: its parser reads them
    pairs[2][0].send(telemetry)
    reads = read_links(links, min_chunks=0)
    assert [len(reads.parsed(k)) for k in range(3)] == [len(burst), 0, 0]
    assert [f.raw for _, f in reads.frames(0)] == burst


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(_frame, min_size=1, max_size=4).map(b"".join), min_size=1, max_size=30))
def test_a_table_of_whole_chunks_holds_their_frames_and_decodes_them_as_decode_rows(chunks):
    table = FrameTable(chunks)
    assert table.whole.all()
    parsed = [f for c in chunks for f in FrameParser().feed(c)]
    assert table.frames(np.arange(len(table))) == parsed
    for msgid in set(table.msgid.tolist()):
        if batch_layout(msgid) is None:
            continue
        rows = np.flatnonzero(table.msgid == msgid)
        got, want = table.columns(rows), decode_rows([parsed[r] for r in rows])
        assert got.keys() == want.keys() and all(np.array_equal(got[k], want[k]) for k in got)


def test_an_admission_cap_hands_out_frames_up_to_its_count_and_keeps_the_rest_for_later_polls():
    """A lock-step reader behind its peer (a planner process) reads ahead over TCP, and
    takes only what the peer had sent by the tick it steps (`admit_frames`), whether it
    polls the link or reads many links at once."""
    from bridge.clock import poll_until
    from bridge.endpoint import parse_endpoint
    from bridge.net import TcpClientTransport, TcpServerTransport

    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    clients = [TcpClientTransport(parse_endpoint(f"tcp:127.0.0.1:{server.local_address[1]}")) for _ in range(2)]
    try:
        links = [MavlinkLink(c) for c in clients]
        assert poll_until(lambda: server.poll() == [] and len(server.peers()) == 2, 5.0)
        enc = MavlinkEncoder(3, 1)
        frames = [enc.encode(m) for m in _MESSAGES[:5]]
        server.send(b"".join(frames))  # five frames to each reader
        for link in links:
            assert poll_until(lambda link=link: link.prefetch() or link.counters.frames_in == 5, 5.0)
        polled, batched = links
        for link in links:
            link.admit_frames = 2
        assert [f.raw for _, f in polled.poll()] == frames[:2]
        assert [f.raw for _, f in read_links([batched], min_chunks=0).frames(0)] == frames[:2]
        assert polled.poll() == [] and read_links([batched], min_chunks=0).frames(0) == []  # still 2
        for link in links:
            link.admit_frames = 5
        assert [f.raw for _, f in polled.poll()] == frames[2:]
        assert [f.raw for _, f in read_links([batched], min_chunks=0).frames(0)] == frames[2:]
        server.send(frames[0])
        assert select.select(batched.transport.wait_fds(), [], [], 5.0)[0]  # unread: the cap still holds it
        assert read_links([batched], min_chunks=0).frames(0) == [] and batched.counters.frames_in == 6
        batched.admit_frames = None  # no cap: everything that came
        assert [f.raw for _, f in read_links([batched], min_chunks=0).frames(0)] == frames[:1]
    finally:
        for t in (server, *clients):
            t.close()


def test_a_link_holding_staged_frames_reads_its_socket_only_when_its_readiness_group_saw_input():
    """A planner process behind the boats holds staged frames at most of its polls: those
    polls hand them out without a look at a socket that had nothing (a system call per link
    and tick), and input that came is still read."""
    from bridge.clock import poll_until
    from bridge.endpoint import parse_endpoint
    from bridge.net import TcpClientTransport, TcpReadiness, TcpServerTransport

    class CountedClient(TcpClientTransport):
        reads = 0

        def poll(self):
            self.reads += 1
            return super().poll()

    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    client = CountedClient(parse_endpoint(f"tcp:127.0.0.1:{server.local_address[1]}"))
    group = TcpReadiness()
    try:
        group.add(client)
        link = MavlinkLink(client)
        assert poll_until(lambda: server.poll() == [] and len(server.peers()) == 1, 5.0)
        enc = MavlinkEncoder(3, 1)
        frames = [enc.encode(m) for m in _MESSAGES[:5]]
        server.send(b"".join(frames))
        assert poll_until(lambda: link.prefetch() or link.counters.frames_in == 5, 5.0)
        link.admit_frames = 2
        before = client.reads
        assert [f.raw for _, f in link.poll()] == frames[:2]
        assert link.poll() == []  # the cap holds the rest
        link.admit_frames = 5
        assert [f.raw for _, f in link.poll()] == frames[2:]
        assert client.reads == before  # nothing came: the socket was not read
        link.admit_frames = None
        server.send(frames[0])
        assert select.select(client.wait_fds(), [], [], 5.0)[0]
        assert [f.raw for _, f in link.poll()] == frames[:1] and client.reads == before + 1
    finally:
        group.close()
        for t in (server, client):
            t.close()
