"""Socket and serial transports (see `bridge.transport` for the contract).

All sockets are non-blocking; `poll()` drains what the kernel holds, except that a TCP server
reads at most `recv_budget_bytes` per connection per poll, so one flooding client cannot starve
the others (fair service). TCP transports ask the kernel once per poll which sockets hold
input (epoll) and read only those: a poll of an idle link is one system call, not a failed
accept and a failed read per connection; a `TcpReadiness` asks it once for many transports,
so an owner of a link per boat polls only those with work. A TCP peer that goes
away, or a UDP send refused by the peer's kernel, is counted and dropped, never raised, so a
vanishing client cannot disturb other links.
"""

from __future__ import annotations

import errno
import os
import selectors
import socket
import termios
import tty

from bridge.endpoint import Endpoint, parse_endpoint
from bridge.transport import PeerId, Transport, TransportCounters

_RECV_BYTES = 65536
_TCP_MAX_BACKLOG_BYTES = 4 * 1024 * 1024
#: What a TCP server reads from one connection per poll (one poll per host tick). At a 50 Hz
#: loop that is 200 kB/s per client, far above any ground station's need (a 700-item mission
#: is about 40 kB), while a flooding client gets at most about 100 frames of work per tick;
#: the rest waits in the kernel and TCP flow control slows the flooder, not the other boats.
TCP_SERVER_RECV_BUDGET_BYTES = 1024


class UdpTransport:
    """UDP datagrams. Listening: peers are learned from source addresses (like MAVProxy's
    `udpin`). Sending: one fixed peer, replies accepted from it (like `udpout`)."""

    def __init__(self, endpoint: Endpoint) -> None:
        if endpoint.kind not in ("udp_listen", "udp_out"):
            raise ValueError(f"UdpTransport: not a UDP endpoint: {endpoint}")
        self.counters = TransportCounters()
        family = socket.AF_INET6 if ":" in endpoint.host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._peers: dict[PeerId, None] = {}
        if endpoint.kind == "udp_listen":
            self._sock.bind((endpoint.host, endpoint.port))
        else:
            addr = socket.getaddrinfo(endpoint.host, endpoint.port, family, socket.SOCK_DGRAM)[0][4]
            self._peers[addr[:2]] = None
            self._sock.bind(("::" if family == socket.AF_INET6 else "0.0.0.0", 0))
        self.local_address = self._sock.getsockname()[:2]

    def send(self, data: bytes, peer: PeerId | None = None) -> None:
        targets = self._peers if peer is None else (peer,)
        for addr in targets:
            try:
                self._sock.sendto(data, addr)
                self.counters.chunks_out += 1
                self.counters.bytes_out += len(data)
            except OSError:
                self.counters.send_errors += 1

    def poll(self) -> list[tuple[PeerId, bytes]]:
        out = []
        while True:
            try:
                data, addr = self._sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable surfaces here on Linux
                self.counters.send_errors += 1
                continue
            peer = addr[:2]
            self._peers.setdefault(peer, None)
            self.counters.chunks_in += 1
            self.counters.bytes_in += len(data)
            out.append((peer, data))
        return out

    def peers(self) -> tuple[PeerId, ...]:
        return tuple(self._peers)

    def backlog_bytes(self, peer: PeerId) -> int:
        return 0  # datagrams are handed to the kernel or dropped, never queued here

    def fileno(self) -> int:
        return self._sock.fileno()

    def wait_fds(self) -> list[int]:
        """File descriptors that become readable when input arrives (for select)."""
        return [self._sock.fileno()]

    def close(self) -> None:
        self._sock.close()


class _TcpConnection:
    __slots__ = ("sock", "backlog")

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        self.backlog = bytearray()


_LISTENER = 0  # the listening socket's key in a TCP server's selector (connections count from 1)


class _TcpBase:
    """Connections keyed by number, with per-connection send backlog (never blocks)."""

    def __init__(self, recv_budget_bytes: int | None = None) -> None:
        self.counters = TransportCounters()
        self._selector = selectors.DefaultSelector()
        #: The `TcpReadiness` this transport's sockets are also registered with, if any.
        self._group: TcpReadiness | None = None
        self._conns: dict[int, _TcpConnection] = {}
        self._next_id = 1
        self._gone: list[int] = []
        #: The connections whose send backlog is not empty (`owes_poll` is asked of every
        #: link every tick: a set answers it without a look at each connection).
        self._owing: set[int] = set()
        #: Bytes read per connection per poll (None: everything the kernel holds).
        self.recv_budget_bytes = recv_budget_bytes

    def wait_fds(self) -> list[int]:
        """The open connections' sockets (for select)."""
        return [c.sock.fileno() for c in self._conns.values()]

    def _add(self, sock: socket.socket) -> int:
        cid = self._next_id
        self._next_id += 1
        self._conns[cid] = _TcpConnection(sock)
        self._selector.register(sock, selectors.EVENT_READ, cid)
        if self._group is not None:
            self._group.watch(sock, self)
        return cid

    def _drop(self, cid: int) -> None:
        conn = self._conns.pop(cid, None)
        self._owing.discard(cid)
        if conn is not None:
            self._selector.unregister(conn.sock)
            if self._group is not None:
                self._group.unwatch(conn.sock)
            conn.sock.close()
            self._gone.append(cid)

    def _sockets(self) -> list[socket.socket]:
        """Every socket whose input a poll reads (the listener too, for a server)."""
        return [c.sock for c in self._conns.values()]

    def idle(self) -> bool:
        """A poll now would bring nothing and do nothing: no input at this transport's
        readiness group's latest look (`TcpReadiness.idle_for`, which may take a new look),
        and no backlog to flush or lost connection to report now. Never idle outside a
        group."""
        return self._group is not None and self._group.idle_for(self) and not self.owes_poll()

    def owes_poll(self) -> bool:
        """Whether a poll has work besides input: a send backlog to flush, or a connection
        gone to report (`TcpReadiness.due` names such a transport whatever its sockets say)."""
        return bool(self._gone or self._owing)

    def _write(self, cid: int, conn: _TcpConnection, data: bytes) -> None:
        if conn.backlog:
            if len(conn.backlog) + len(data) > _TCP_MAX_BACKLOG_BYTES:
                self.counters.bytes_dropped_out += len(data)
                return
            conn.backlog += data
            self._flush(cid, conn)
            return
        try:
            sent = conn.sock.send(data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self.counters.send_errors += 1
            self._drop(cid)
            return
        self.counters.chunks_out += 1
        self.counters.bytes_out += sent
        if sent < len(data):
            conn.backlog += data[sent:]
            self._owing.add(cid)

    def _flush(self, cid: int, conn: _TcpConnection) -> None:
        try:
            sent = conn.sock.send(conn.backlog)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.counters.send_errors += 1
            self._drop(cid)
            return
        self.counters.bytes_out += sent
        del conn.backlog[:sent]
        if not conn.backlog:
            self._owing.discard(cid)

    def send(self, data: bytes, peer: PeerId | None = None) -> None:
        if peer is None:
            for cid, conn in list(self._conns.items()):
                self._write(cid, conn, data)
        else:
            conn = self._conns.get(peer)  # type: ignore[call-overload]
            if conn is None:
                self.counters.send_errors += 1
                return
            self._write(peer, conn, data)  # type: ignore[arg-type]

    def _ready(self) -> set[int]:
        """The keys of the sockets the kernel holds input (or a hang-up) for: as the readiness
        group's latest look found them, if it found any and no poll has taken them since
        (a poll right after the group's look need not look again), else as the kernel says now."""
        if self._group is not None:
            seen = self._group.take_ready(self)
            if seen is not None:
                return seen
        return {key.data for key, _ in self._selector.select(0)}

    def _read_all(self, ready: set[int]) -> list[tuple[PeerId, bytes]]:
        """Flush every send backlog, and read the connections in `ready` (within the budget,
        until a short read: the kernel held no more)."""
        out: list[tuple[PeerId, bytes]] = []
        budget = self.recv_budget_bytes
        for cid, conn in list(self._conns.items()):
            if conn.backlog:
                self._flush(cid, conn)
                if cid not in self._conns:
                    continue
            if cid not in ready:
                continue
            left = budget if budget is not None else -1
            while left != 0:
                asked = _RECV_BYTES if left < 0 else left
                try:
                    data = conn.sock.recv(asked)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self._drop(cid)
                    break
                if not data:
                    self._drop(cid)
                    break
                self.counters.chunks_in += 1
                self.counters.bytes_in += len(data)
                out.append((cid, data))
                if left > 0:
                    left -= len(data)
                if len(data) < asked:
                    break
        out.extend((cid, b"") for cid in self._gone)
        self._gone.clear()
        return out

    def peers(self) -> tuple[PeerId, ...]:
        return tuple(self._conns)

    def backlog_bytes(self, peer: PeerId) -> int:
        conn = self._conns.get(peer)  # type: ignore[call-overload]
        return len(conn.backlog) if conn is not None else 0

    def close(self) -> None:
        for cid in list(self._conns):
            self._drop(cid)
        self._gone.clear()
        self._selector.close()
        if self._group is not None:
            self._group.forget(self)


class TcpReadiness:
    """Which of many TCP transports a poll would find work for, asked of the kernel in one
    system call (one epoll over all their sockets) instead of one per transport: a SITL host
    serving a port per boat, or a planner reading a link per boat, polls only the transports
    with input (data, a hang-up, a new client) or a backlog to flush (`owes_poll`). A poll
    skipped for another would have read nothing and done nothing at the look; input that
    lands after a look is read at that transport's next poll, as if it had come a moment
    later."""

    def __init__(self) -> None:
        self._selector = selectors.DefaultSelector()
        self.members: set[_TcpBase] = set()
        self._seen: set[_TcpBase] | None = None  # `due()` at the latest look (None: none yet)
        self._asked: set[_TcpBase] = set()  # the members that asked `idle_for` since it
        #: Per member, the keys of its sockets the latest look found ready, until a poll takes them.
        self._ready: dict[_TcpBase, set[int]] = {}

    def add(self, transport: _TcpBase) -> None:
        if transport._group is not None:
            raise ValueError("a TCP transport belongs to one readiness group at most")
        for sock in transport._sockets():
            self.watch(sock, transport)
        transport._group = self
        self.members.add(transport)

    def watch(self, sock: socket.socket, transport: _TcpBase) -> None:
        """Watch `sock`, one of `transport`'s (registered with its own selector first)."""
        self._selector.register(sock, selectors.EVENT_READ, (transport, transport._selector.get_key(sock).data))

    def unwatch(self, sock: socket.socket) -> None:
        self._selector.unregister(sock)

    def forget(self, transport: _TcpBase) -> None:
        """A closed transport leaves the group (its sockets already have)."""
        self.members.discard(transport)
        self._asked.discard(transport)
        self._ready.pop(transport, None)
        if self._seen is not None:
            self._seen.discard(transport)
        transport._group = None

    def due(self) -> set[_TcpBase]:
        """The members a poll now would find work for."""
        ready: dict[_TcpBase, set[int]] = {}
        for key, _ in self._selector.select(0):
            transport, sock_key = key.data
            ready.setdefault(transport, set()).add(sock_key)
        self._ready = ready
        out = set(ready)
        for t in self.members:
            if t.owes_poll():
                out.add(t)
        return out

    def look(self) -> set[_TcpBase]:
        """Take a look that starts a new round of `idle_for` asks, and return the members it
        found work for (`due`): an owner that then polls only those (a tick's reads of a
        port per boat) spares the others their asks, and those polls read what it saw."""
        self._seen, self._asked = self.due(), set()
        return self._seen

    def take_ready(self, transport: _TcpBase) -> set[int] | None:
        """The keys of `transport`'s sockets that the latest look found ready, for the first
        poll after it (None: the look found none, or a poll took them)."""
        return self._ready.pop(transport, None)

    def idle_for(self, transport: _TcpBase) -> bool:
        """Whether `transport` had no work at the group's latest look. A look serves one
        round of questions, one per member: a member asking again starts a new round with a
        new look. So a link polled once a tick costs its owner one system call a tick for
        all its links, and a link polled in a loop gets a new look each time; input that
        arrives after a look is read at that link's next poll."""
        seen = self.look() if self._seen is None or transport in self._asked else self._seen
        self._asked.add(transport)
        return transport not in seen

    def close(self) -> None:
        """Stop watching: the members, still open, go back to asking the kernel themselves."""
        for t in self.members:
            t._group = None
        self.members.clear()
        self._seen, self._asked, self._ready = None, set(), {}
        self._selector.close()


class TcpServerTransport(_TcpBase):
    """TCP listener serving any number of clients at once on one port, each read within
    `recv_budget_bytes` per poll."""

    def __init__(self, endpoint: Endpoint,
                 recv_budget_bytes: int | None = TCP_SERVER_RECV_BUDGET_BYTES,
                 send_buffer_bytes: int | None = None) -> None:
        """`send_buffer_bytes` sets each connection's kernel send buffer (SO_SNDBUF; None:
        the OS's autotuned size, megabytes on loopback). Smaller, a client that does not keep
        up backs up here sooner, where its stale telemetry is dropped, instead of queueing
        seconds of it in the kernel."""
        super().__init__(recv_budget_bytes)
        self.send_buffer_bytes = send_buffer_bytes
        if endpoint.kind != "tcp_server":
            raise ValueError(f"TcpServerTransport: not a TCP listen endpoint: {endpoint}")
        family = socket.AF_INET6 if ":" in endpoint.host else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((endpoint.host, endpoint.port))
        self._listener.listen(16)
        self._listener.setblocking(False)
        self._selector.register(self._listener, selectors.EVENT_READ, _LISTENER)
        self.local_address = self._listener.getsockname()[:2]

    def _sockets(self) -> list[socket.socket]:
        return [self._listener, *super()._sockets()]

    def poll(self) -> list[tuple[PeerId, bytes]]:
        ready = self._ready()
        if _LISTENER in ready and self._accept_all():
            ready |= self._ready()  # a client that connected and sent at once is read now
        return self._read_all(ready)

    def _accept_all(self) -> bool:
        """Take every pending connection; whether there was one."""
        accepted = False
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ECONNABORTED):
                    self.counters.send_errors += 1
                    break
                raise
            if self.send_buffer_bytes is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.send_buffer_bytes)
            self._add(sock)
            accepted = True
        return accepted

    def fileno(self) -> int:
        return self._listener.fileno()

    def wait_fds(self) -> list[int]:
        return [self._listener.fileno(), *super().wait_fds()]

    def close(self) -> None:
        if self._group is not None:
            self._group.unwatch(self._listener)
        super().close()
        self._listener.close()


class TcpClientTransport(_TcpBase):
    """TCP connection to a server (e.g. ArduPilot SITL on 5760); a single peer 1."""

    def __init__(self, endpoint: Endpoint, timeout_s: float = 5.0) -> None:
        super().__init__()
        if endpoint.kind != "tcp_client":
            raise ValueError(f"TcpClientTransport: not a TCP connect endpoint: {endpoint}")
        try:
            sock = socket.create_connection((endpoint.host, endpoint.port), timeout=timeout_s)
        except OSError as exc:
            raise ConnectionError(f"cannot connect to {endpoint.url()}: {exc}") from exc
        self._add(sock)
        self.local_address = sock.getsockname()[:2]

    def poll(self) -> list[tuple[PeerId, bytes]]:
        return self._read_all(self._ready())


_BAUD_CONSTANTS = {b: getattr(termios, f"B{b}") for b in (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000)
    if hasattr(termios, f"B{b}")}


class SerialTransport:
    """A serial device (radio modem, USB autopilot) in raw mode; a single peer 0."""

    PEER: PeerId = 0

    def __init__(self, endpoint: Endpoint) -> None:
        if endpoint.kind != "serial":
            raise ValueError(f"SerialTransport: not a serial endpoint: {endpoint}")
        if endpoint.baud not in _BAUD_CONSTANTS:
            raise ValueError(f"SerialTransport: unsupported baud {endpoint.baud}; "
                             f"expected one of {sorted(_BAUD_CONSTANTS)}")
        self.counters = TransportCounters()
        self._fd = os.open(endpoint.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        if os.isatty(self._fd):
            tty.setraw(self._fd)
            attrs = termios.tcgetattr(self._fd)
            attrs[4] = attrs[5] = _BAUD_CONSTANTS[endpoint.baud]
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        self._closed = False

    def send(self, data: bytes, peer: PeerId | None = None) -> None:
        try:
            written = os.write(self._fd, data)
        except (BlockingIOError, InterruptedError):
            written = 0
        except OSError:
            self.counters.send_errors += 1
            return
        self.counters.chunks_out += 1
        self.counters.bytes_out += written
        self.counters.bytes_dropped_out += len(data) - written

    def poll(self) -> list[tuple[PeerId, bytes]]:
        out: list[tuple[PeerId, bytes]] = []
        while True:
            try:
                data = os.read(self._fd, _RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not data:
                break
            self.counters.chunks_in += 1
            self.counters.bytes_in += len(data)
            out.append((self.PEER, data))
        return out

    def peers(self) -> tuple[PeerId, ...]:
        return (self.PEER,)

    def backlog_bytes(self, peer: PeerId) -> int:
        return 0  # what the port does not take is dropped and counted, never queued

    def fileno(self) -> int:
        return self._fd

    def wait_fds(self) -> list[int]:
        return [self._fd]

    def close(self) -> None:
        if not self._closed:
            os.close(self._fd)
            self._closed = True


def open_transport(endpoint: Endpoint | str) -> Transport:
    """Open the transport an endpoint (or endpoint string) describes."""
    ep = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
    kinds = {"udp_listen": UdpTransport, "udp_out": UdpTransport, "tcp_server": TcpServerTransport,
             "tcp_client": TcpClientTransport}
    try:
        return kinds.get(ep.kind, SerialTransport)(ep)
    except OSError as exc:  # name the endpoint: "[Errno -2] Name or service not known" alone says nothing
        reason = exc.strerror or str(exc)
        named = OSError(f"cannot open {ep.url()}: {reason}")
        named.errno = exc.errno
        raise named from None
