"""Publish/subscribe contract of the data plane, and its in-process implementation.

A `PubSub` session declares publishers on keys, subscriptions on key expressions and
liveliness tokens, with Zenoh's semantics: key expressions are validated and matched by
`zenoh.KeyExpr` itself (`*` one chunk, `**` any number of chunks), a session receives its own
publications, a liveliness subscription first reports the tokens already alive, and closing a
session withdraws its tokens. Subscriptions are pulled: `poll()` returns what arrived since the
last call, so a lock-step loop decides when data is consumed.

`InProcessBus` delivers synchronously and in declaration order, which keeps lock-step runs
deterministic; `bridge.zenoh_pubsub.ZenohPubSub` is the same contract over real Zenoh sessions.
Both pass `tests/bridge/test_pubsub.py`.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Literal, Protocol

import zenoh

Priority = Literal["real_time", "interactive_high", "interactive_low", "data_high", "data",
                   "data_low", "background"]


@dataclass(frozen=True)
class QoS:
    """Zenoh publisher QoS: `congestion` drop (lose under load, never stall) or block (stall
    the publisher rather than lose); `express` sends at once instead of batching."""

    congestion: Literal["drop", "block"] = "drop"
    priority: Priority = "data"
    express: bool = False


DEFAULT_QOS = QoS()


@dataclass(frozen=True)
class Sample:
    key: str
    payload: bytes


@dataclass(frozen=True)
class LivelinessEvent:
    key: str
    alive: bool


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...
    def wait_matched(self, timeout_s: float) -> bool: ...


class Subscription(Protocol):
    def poll(self) -> list: ...
    def wait(self, timeout_s: float) -> bool: ...
    def close(self) -> None: ...


class Token(Protocol):
    def undeclare(self) -> None: ...


class PubSub(Protocol):
    def publisher(self, key: str, qos: QoS = DEFAULT_QOS) -> Publisher: ...
    def subscribe(self, keyexpr: str, woken: bool = False) -> Subscription: ...
    def declare_token(self, key: str) -> Token: ...
    def subscribe_liveliness(self, keyexpr: str) -> Subscription: ...
    def close(self) -> None: ...


def key_expr(text: str) -> zenoh.KeyExpr:
    """`text` as a Zenoh key expression; ValueError naming the rule it breaks."""
    try:
        return zenoh.KeyExpr(text)
    except zenoh.ZError as exc:
        raise ValueError(f"invalid key expression {text!r}: {str(exc).split(' at ')[0]}") from None


class PulledQueue:
    """A pulled subscription: items appended by the bus (or a Zenoh thread), drained by poll.

    The event that wakes `wait` is touched only while someone waits: a push sets it only
    then, and a poll never does. An in-process bus pushes and polls on one thread and never
    waits, so its many small deliveries take no lock."""

    def __init__(self, on_close=None) -> None:
        self._items: deque = deque()
        self._ready = threading.Event()
        self._waiting = False
        self._on_close = on_close
        self.closed = False

    def push(self, item) -> None:
        if not self.closed:
            self._items.append(item)
            if self._waiting:
                self._ready.set()

    def empty(self) -> bool:
        """Nothing to poll: a poll now would return []."""
        return not self._items

    def poll(self) -> list:
        items = self._items
        out = []
        while items:
            out.append(items.popleft())
        return out

    def wait(self, timeout_s: float) -> bool:
        """Block up to `timeout_s` (wall time) until something is there to poll. Only a
        subscription fed by another thread (Zenoh) can fill while this waits. The flag is up
        before the last look at the items, so a push either sees it (and wakes this) or
        comes before that look (which sees the item)."""
        if self._items:
            return True
        self._ready.clear()
        self._waiting = True
        try:
            return bool(self._items) or self._ready.wait(timeout_s)
        finally:
            self._waiting = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self._on_close is not None:
                self._on_close(self)


class FanOut:
    """One pulled subscription read by many consumers of one process (`consumer()`): any
    consumer's poll drains it and queues what came for every consumer, in arrival order. A
    sample that reaches many participants of a process (each boat's planner hears every
    neighbour) then crosses the transport, and becomes a Python object, once instead of
    once per participant. Each consumer holds at most `capacity` samples, the oldest
    dropped beyond (as a Zenoh ring channel drops them); a consumer sees only what came
    after it joined (the first, what came since the subscription). The subscription closes
    with its last consumer (`closed`: a fan-out to make anew)."""

    def __init__(self, sub: Subscription, capacity: int) -> None:
        self._sub = sub
        self._capacity = capacity
        self._queues: list[deque] = []
        self.closed = False

    def consumer(self) -> FanOutConsumer:
        if self.closed:
            raise RuntimeError("fan-out: its subscription closed with its last consumer")
        if self._queues:
            self.drain()  # what came before it joined is the others'
        queue: deque = deque(maxlen=self._capacity)
        self._queues.append(queue)
        return FanOutConsumer(self, queue)

    def drain(self) -> None:
        got = self._sub.poll()
        if got:
            for queue in self._queues:
                queue.extend(got)

    def wait(self, timeout_s: float) -> bool:
        return self._sub.wait(timeout_s)

    def leave(self, queue: deque) -> None:
        self._queues = [q for q in self._queues if q is not queue]
        if not self._queues:
            self._sub.close()
            self.closed = True


class FanOutConsumer:
    """One consumer's pulled view of a `FanOut` (the `Subscription` contract)."""

    def __init__(self, fan: FanOut, queue: deque) -> None:
        self._fan = fan
        self._queue = queue
        self.closed = False

    @property
    def fan(self) -> FanOut:
        """The fan-out this consumer reads (shared with its other consumers)."""
        return self._fan

    def poll(self) -> list:
        if not self.closed:
            self._fan.drain()
        out = list(self._queue)
        self._queue.clear()
        return out

    def wait(self, timeout_s: float) -> bool:
        """Up to `timeout_s` until something is there to poll (for this consumer or, not yet
        drained, for all)."""
        return bool(self._queue) or (not self.closed and self._fan.wait(timeout_s))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._fan.leave(self._queue)


class InProcessBus:
    """The shared medium of in-process sessions (`bus.session()`)."""

    def __init__(self) -> None:
        self._subs: list[tuple[zenoh.KeyExpr, PulledQueue]] = []
        self._live_subs: list[tuple[zenoh.KeyExpr, PulledQueue]] = []
        self._tokens: dict[str, int] = {}
        self._routes: dict[str, list[PulledQueue]] = {}

    def session(self) -> InProcessPubSub:
        return InProcessPubSub(self)

    def _route(self, key: str) -> list[PulledQueue]:
        route = self._routes.get(key)
        if route is None:
            ke = zenoh.KeyExpr(key)
            route = self._routes[key] = [q for sub, q in self._subs if sub.intersects(ke)]
        return route

    def _deliver(self, key: str, payload: bytes) -> None:
        sample = Sample(key, payload)
        for q in self._route(key):
            q.push(sample)

    def _add_sub(self, ke: zenoh.KeyExpr, q: PulledQueue) -> None:
        self._subs.append((ke, q))
        self._routes.clear()

    def _remove_sub(self, q: PulledQueue) -> None:
        self._subs = [(k, s) for k, s in self._subs if s is not q]
        self._live_subs = [(k, s) for k, s in self._live_subs if s is not q]
        self._routes.clear()

    def _token_changed(self, key: str, alive: bool) -> None:
        count = self._tokens.get(key, 0) + (1 if alive else -1)
        if count:
            self._tokens[key] = count
        else:
            self._tokens.pop(key, None)
        if (alive and count == 1) or (not alive and count == 0):
            ke = zenoh.KeyExpr(key)
            for sub, q in self._live_subs:
                if sub.intersects(ke):
                    q.push(LivelinessEvent(key, alive))


class _InProcessPublisher:
    def __init__(self, session: InProcessPubSub, key: str) -> None:
        self._session = session
        self._key = key

    def put(self, payload: bytes) -> None:
        if self._session.closed:
            raise RuntimeError(f"publisher on {self._key!r}: session is closed")
        self._session.bus._deliver(self._key, bytes(payload))

    def wait_matched(self, timeout_s: float) -> bool:
        """True if some subscription matches this key (in-process: known at once)."""
        return bool(self._session.bus._route(self._key))


class _InProcessToken:
    def __init__(self, session: InProcessPubSub, key: str) -> None:
        self._session = session
        self.key = key
        self.live = True

    def undeclare(self) -> None:
        if self.live:
            self.live = False
            self._session.bus._token_changed(self.key, False)
            self._session._tokens.remove(self)


class InProcessPubSub:
    """One participant's session on an `InProcessBus`."""

    def __init__(self, bus: InProcessBus) -> None:
        self.bus = bus
        self.closed = False
        self._queues: list[PulledQueue] = []
        self._tokens: list[_InProcessToken] = []

    def publisher(self, key: str, qos: QoS = DEFAULT_QOS) -> _InProcessPublisher:
        key_expr(key)
        return _InProcessPublisher(self, key)

    def subscribe(self, keyexpr: str, woken: bool = False) -> PulledQueue:
        """`woken` changes nothing here: a push already wakes a `wait`."""
        q = self._queue()
        self.bus._add_sub(key_expr(keyexpr), q)
        return q

    def declare_token(self, key: str) -> _InProcessToken:
        key_expr(key)
        token = _InProcessToken(self, key)
        self._tokens.append(token)
        self.bus._token_changed(key, True)
        return token

    def subscribe_liveliness(self, keyexpr: str) -> PulledQueue:
        ke = key_expr(keyexpr)
        q = self._queue()
        for key in self.bus._tokens:
            if ke.intersects(zenoh.KeyExpr(key)):
                q.push(LivelinessEvent(key, True))
        self.bus._live_subs.append((ke, q))
        return q

    def _queue(self) -> PulledQueue:
        if self.closed:
            raise RuntimeError("session is closed")
        q = PulledQueue(self._forget)
        self._queues.append(q)
        return q

    def _forget(self, q: PulledQueue) -> None:
        self.bus._remove_sub(q)

    def close(self) -> None:
        if self.closed:
            return
        for token in list(self._tokens):
            token.undeclare()
        for q in self._queues:
            q.close()
        self.closed = True
