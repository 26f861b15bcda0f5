"""The byte-transport contract every link implements, and the in-process pair.

A transport moves opaque byte chunks to and from zero or more peers:

- ``send(data, peer=None)`` queues `data` for one peer, or for every peer when `peer` is None;
- ``poll()`` returns what arrived since the last poll as ``[(peer, data), ...]``; an empty
  `data` means that peer has gone (its parser state can be dropped);
- ``close()`` releases the OS resources.

Peers are opaque hashable ids (a UDP source address, a TCP connection number, 0 for a
point-to-point link). Nothing blocks: callers poll from their own loop, paced by a clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Protocol

PeerId = Hashable


@dataclass
class TransportCounters:
    """Byte and chunk counts of one transport, for accounting and tests."""

    chunks_in: int = 0
    chunks_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    send_errors: int = 0
    bytes_dropped_out: int = 0


class Transport(Protocol):
    counters: TransportCounters

    def send(self, data: bytes, peer: PeerId | None = None) -> None: ...

    def poll(self) -> list[tuple[PeerId, bytes]]: ...

    def peers(self) -> tuple[PeerId, ...]: ...

    def backlog_bytes(self, peer: PeerId) -> int:
        """Bytes sent to `peer` but still queued here, not yet taken by the OS: non-zero
        when the peer does not keep up (a TCP client that stops reading)."""
        ...

    def close(self) -> None: ...


def _never_idle() -> bool:
    return False


def idle_test(transport) -> Callable[[], bool]:
    """`transport.idle` where it has one (it can tell a poll would bring nothing, as the
    in-process transport can), else a test that is never idle: read at every poll."""
    return getattr(transport, "idle", _never_idle)


class InProcessTransport:
    """One end of an in-memory, lossless, ordered link (`InProcessTransport.pair()`).

    Used by lock-step runs and benchmarks: real MAVLink bytes, no sockets.
    """

    PEER: PeerId = 0
    #: Nothing sent here ever waits in a queue (`backlog_bytes` is always 0): a link over it
    #: need not ask before each send.
    NEVER_BACKED_UP = True

    def __init__(self) -> None:
        self.counters = TransportCounters()
        self._inbox: deque[bytes] = deque()
        self._other: InProcessTransport | None = None
        self._closed = False
        #: Called when input arrives on an empty inbox, so an owner of many links polls only
        #: the ones that have something (None: poll it yourself).
        self.on_input: Callable[[], None] | None = None

    @classmethod
    def pair(cls) -> tuple[InProcessTransport, InProcessTransport]:
        a, b = cls(), cls()
        a._other, b._other = b, a
        return a, b

    def send(self, data: bytes, peer: PeerId | None = None) -> None:
        other = self._other
        if self._closed or other is None or other._closed:
            self.counters.send_errors += 1
            return
        if not other._inbox and other.on_input is not None:
            other.on_input()
        other._inbox.append(data)
        self.counters.chunks_out += 1
        self.counters.bytes_out += len(data)

    def idle(self) -> bool:
        """Nothing has arrived since the last poll (a poll now would bring nothing)."""
        return not self._inbox

    def poll(self) -> list[tuple[PeerId, bytes]]:
        inbox = self._inbox
        if not inbox:
            return []
        counters = self.counters
        if len(inbox) == 1:  # the usual tick: one chunk (a boat's telemetry, a planner's setpoint)
            chunk = inbox.popleft()
            counters.chunks_in += 1
            counters.bytes_in += len(chunk)
            return [(self.PEER, chunk)]
        out = [(self.PEER, chunk) for chunk in inbox]
        counters.chunks_in += len(out)
        counters.bytes_in += sum(len(c) for c in inbox)
        inbox.clear()
        return out

    def peers(self) -> tuple[PeerId, ...]:
        return (self.PEER,) if self._other is not None and not self._other._closed else ()

    def backlog_bytes(self, peer: PeerId) -> int:
        return 0

    def close(self) -> None:
        self._closed = True
