"""One conformance suite for every transport: real sockets and a real pty on this host."""

from __future__ import annotations

import os
import select
import socket
import tty

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.endpoint import parse_endpoint
from bridge.net import (
    SerialTransport,
    TcpClientTransport,
    TcpReadiness,
    TcpServerTransport,
    UdpTransport,
)
from bridge.transport import InProcessTransport


def _inproc():
    a, b = InProcessTransport.pair()
    return a, b, lambda: None


def _udp():
    server = UdpTransport(parse_endpoint("udpin:127.0.0.1:0"))
    client = UdpTransport(parse_endpoint(f"udpout:127.0.0.1:{server.local_address[1]}"))
    return server, client, lambda: None


def _tcp():
    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    client = TcpClientTransport(parse_endpoint(f"tcp:127.0.0.1:{server.local_address[1]}"))
    return server, client, lambda: None


def _serial():
    master, slave = os.openpty()
    tty.setraw(master)
    name = os.ttyname(slave)
    a = SerialTransport(parse_endpoint(f"{name},115200"))

    class Master:
        """The other end of the pty, wrapped in the same contract for the suite."""

        def __init__(self):
            self.counters = a.counters.__class__()

        def send(self, data, peer=None):
            os.write(master, data)

        def poll(self):
            os.set_blocking(master, False)
            out = []
            while True:
                try:
                    d = os.read(master, 65536)
                except BlockingIOError:
                    break
                if not d:
                    break
                out.append((0, d))
            return out

        def peers(self):
            return (0,)

        def close(self):
            os.close(master)

    return a, Master(), lambda: os.close(slave)


def _collect(t, want: int, rounds: int = 2000) -> bytes:
    got = b""
    for _ in range(rounds):
        got += b"".join(d for _, d in t.poll())
        if len(got) >= want:
            break
    return got


@pytest.fixture(params=["inproc", "udp", "tcp", "serial"])
def pair(request):
    a, b, cleanup = {"inproc": _inproc, "udp": _udp, "tcp": _tcp, "serial": _serial}[request.param]()
    yield request.param, a, b
    a.close()
    b.close()
    cleanup()


def test_bytes_flow_both_ways(pair):
    kind, server, client = pair
    client.send(b"hello")
    assert _collect(server, 5) == b"hello"
    server.send(b"world")
    assert _collect(client, 5) == b"world"


def test_order_is_kept_over_many_chunks(pair):
    kind, server, client = pair
    chunks = [bytes([i]) * 40 for i in range(100)]
    for c in chunks:
        client.send(c)
    assert _collect(server, 4000) == b"".join(chunks)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.binary(min_size=1, max_size=40), st.none()), max_size=30))
def test_an_in_process_link_hands_over_each_chunk_once_in_order_and_counts_it(script):
    """Sends (chunks) and polls (None) in any order: each poll gives the chunks sent since the
    last one, in order, as they were sent; the counters count every chunk and byte both ways."""
    a, b = InProcessTransport.pair()
    pending, got = [], []
    for step in script + [None]:
        if step is None:
            polled = b.poll()
            assert [c for _, c in polled] == pending and all(p == InProcessTransport.PEER for p, _ in polled)
            assert b.idle()
            got += pending
            pending = []
        else:
            a.send(step)
            pending.append(step)
            assert not b.idle()
    sent = [s for s in script if s is not None]
    assert got == sent
    assert (a.counters.chunks_out, a.counters.bytes_out) == (len(sent), sum(map(len, sent)))
    assert (b.counters.chunks_in, b.counters.bytes_in) == (len(sent), sum(map(len, sent)))


def test_tcp_server_serves_several_clients_and_notices_one_leaving():
    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    port = server.local_address[1]
    c1 = socket.create_connection(("127.0.0.1", port))
    c2 = socket.create_connection(("127.0.0.1", port))
    c1.sendall(b"a")
    c2.sendall(b"b")
    seen = {}
    for _ in range(1000):
        for peer, data in server.poll():
            seen[peer] = seen.get(peer, b"") + data
        if len(seen) == 2:
            break
    assert sorted(seen.values()) == [b"a", b"b"]
    peer_of_c1 = next(p for p, d in seen.items() if d == b"a")
    server.send(b"only-c2", next(p for p, d in seen.items() if d == b"b"))
    c2.settimeout(2)
    assert c2.recv(100) == b"only-c2"
    c1.close()
    gone = []
    for _ in range(1000):
        gone += [p for p, d in server.poll() if d == b""]
        if gone:
            break
    assert gone == [peer_of_c1]
    assert server.peers() == (next(p for p, d in seen.items() if d == b"b"),)
    c2.close()
    server.close()


def test_udp_send_to_closed_port_is_counted_not_raised():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    t = UdpTransport(parse_endpoint(f"udpout:127.0.0.1:{port}"))
    for _ in range(5):
        t.send(b"x")
        t.poll()
    assert t.counters.chunks_out + t.counters.send_errors >= 5
    t.close()


def test_tcp_client_reports_refused_connection():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(ConnectionError, match=f"127.0.0.1:{port}"):
        TcpClientTransport(parse_endpoint(f"tcp:127.0.0.1:{port}"), timeout_s=1)


def _input_on(t, timeout_s: float = 2.0) -> None:
    """Block until the kernel holds input for one of `t`'s sockets (a client to accept, data,
    a hang-up): select's own wait on the condition, bounded."""
    readable, _, _ = select.select(t.wait_fds(), [], [], timeout_s)
    assert readable, f"no input on {t} within {timeout_s} s"


def _accepted(t) -> None:
    """`t` (a TCP server a client just connected to) has accepted it."""
    _input_on(t)
    assert t.poll() == [] and t.peers() != ()


def test_tcp_readiness_names_the_transports_a_poll_would_find_work_for():
    group = TcpReadiness()
    servers = [TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0")) for _ in range(3)]
    for s in servers:
        group.add(s)
    assert group.due() == set()  # no client, no input
    client = socket.create_connection(("127.0.0.1", servers[1].local_address[1]))
    _input_on(servers[1])
    assert group.due() == {servers[1]}  # a client waiting to be accepted
    servers[1].poll()  # accepts it: its connection joins the group
    assert group.due() == set()
    client.sendall(b"hello")
    _input_on(servers[1])
    assert group.due() == {servers[1]}
    assert _collect(servers[1], 5) == b"hello"
    assert group.due() == set()
    client.close()  # a hang-up is input too: the poll reports the peer gone
    _input_on(servers[1])
    assert group.due() == {servers[1]}
    assert any(d == b"" for _, d in servers[1].poll())
    assert group.due() == set()
    servers[2].close()  # a closed transport leaves the group
    assert servers[2] not in group.members and len(group.members) == 2
    for s in servers[:2]:
        s.close()
    group.close()


def test_tcp_readiness_polls_a_transport_owing_a_flush_whatever_its_sockets_say():
    group = TcpReadiness()
    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"), send_buffer_bytes=4096)
    group.add(server)
    client = socket.create_connection(("127.0.0.1", server.local_address[1]))
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    _accepted(server)
    peer = server.peers()[0]
    for _ in range(200):  # the client reads nothing: the kernel's buffers fill, then the backlog
        server.send(bytes(16384), peer)
        if server.backlog_bytes(peer):
            break
    assert server.backlog_bytes(peer) > 0 and server.owes_poll()
    assert group.due() == {server}  # no input, but its poll must flush
    client.settimeout(2.0)
    for _ in range(20000):  # the client reads at last: polls flush the backlog
        server.poll()
        if not server.owes_poll():
            break
        client.recv(1 << 20)  # what is owed is in the kernel's buffers or the backlog: never blocks long
    assert not server.owes_poll() and group.due() == set()
    client.close()
    server.close()


def test_a_transport_joins_one_readiness_group_at_most_and_outlives_it():
    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    group = TcpReadiness()
    group.add(server)
    with pytest.raises(ValueError, match="one readiness group"):
        TcpReadiness().add(server)
    group.close()
    assert not server.idle()  # back to asking the kernel itself, at every poll
    client = socket.create_connection(("127.0.0.1", server.local_address[1]))
    client.sendall(b"still served")
    assert _collect(server, 12) == b"still served"
    client.close()
    server.close()  # its sockets leave no closed group behind: nothing raises


def test_a_grouped_tcp_transport_is_idle_by_its_groups_latest_look_one_round_of_asks_a_look():
    group = TcpReadiness()
    a, b = (TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0")) for _ in range(2))
    for t in (a, b):
        group.add(t)
    loner = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    assert not loner.idle()  # outside a group: read at every poll, as before
    client = socket.create_connection(("127.0.0.1", a.local_address[1]))
    _input_on(a)
    assert not a.idle()  # the first ask takes a look: a client waits
    _accepted(a)
    assert a.idle() and b.idle()  # one round: `b`'s answer comes from the look `a` started
    client.sendall(b"x")
    _input_on(a)
    assert group.due() == {a}
    assert b.idle()  # `b` asks again: a new round, whose look sees `a`'s input
    assert not a.idle()  # `a`'s first ask of that round
    assert _collect(a, 1) == b"x"
    client.close()
    for t in (a, b, loner):
        t.close()
    group.close()


def test_an_owners_look_names_the_members_with_work_and_its_round_answers_their_asks():
    """The boats' host looks once a tick (`TcpReadiness.look`) and reads only the ports it
    names: the asks of that tick's polls are answered from the same look."""
    group = TcpReadiness()
    a, b = (TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0")) for _ in range(2))
    for t in (a, b):
        group.add(t)
    client = socket.create_connection(("127.0.0.1", a.local_address[1]))
    _accepted(a)
    assert group.look() == set()
    client.sendall(b"x")
    _input_on(a)
    assert group.look() == {a}
    assert not a.idle() and b.idle()  # both answered from that look, no new one
    assert _collect(a, 1) == b"x"
    assert group.look() == set()
    client.close()
    for t in (a, b):
        t.close()
    group.close()


def test_the_first_poll_after_a_look_reads_the_sockets_it_found_ready_and_later_polls_ask_the_kernel():
    """A link read right after its group's look (a tick's reads, a lock-step wait) need
    not ask the kernel again: it reads the connections the look found ready; input that
    came after the look is read at the next poll, which asks the kernel itself."""
    group = TcpReadiness()
    server = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    group.add(server)
    first = socket.create_connection(("127.0.0.1", server.local_address[1]))
    _accepted(server)
    second = socket.create_connection(("127.0.0.1", server.local_address[1]))
    _accepted(server)
    first.sendall(b"early")
    _input_on(server)
    assert group.due() == {server}  # the look: the first connection ready
    second.sendall(b"late")
    got = server.poll()  # the look's connection only
    assert [d for _, d in got] == [b"early"]
    assert _collect(server, 4) == b"late"  # no look since: each poll asks the kernel
    for c in (first, second):
        c.close()
    server.close()
    group.close()


def test_a_backlog_that_builds_after_a_look_makes_the_transport_not_idle_at_once():
    """A round's look can be older than a send: a member that owes a flush is not idle,
    whatever the look said, so its poll flushes the backlog in time."""
    group = TcpReadiness()
    a = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"))
    b = TcpServerTransport(parse_endpoint("tcpin:127.0.0.1:0"), send_buffer_bytes=4096)
    for t in (a, b):
        group.add(t)
    client = socket.create_connection(("127.0.0.1", b.local_address[1]))
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    _accepted(b)
    assert a.idle() and b.idle()  # one round, one look: nothing anywhere
    assert a.idle()  # `a` asks again: a new round and its look, before b's sends
    peer = b.peers()[0]
    for _ in range(200):  # the client reads nothing: b's output backs up
        b.send(bytes(16384), peer)
        if b.backlog_bytes(peer):
            break
    assert b.backlog_bytes(peer) > 0
    assert not b.idle()  # the round's look saw no work for b; the backlog says otherwise
    client.close()
    for t in (a, b):
        t.close()
    group.close()
