"""The `PubSub` contract over real Eclipse Zenoh sessions, and the embedded router.

Default deployment: usv-swarm opens a Zenoh session in `router` mode inside its own process
(`EmbeddedRouter`, listening on loopback) and every participant connects to it as a client.
Multi-host runs instead list an external router's or peers' endpoints (`tcp/10.0.0.2:7447`).
Multicast scouting is off unless asked for: it costs about half a second per session open and
would let a run on a shared network join someone else's. Security (TLS, user/password, access
control) is Zenoh's own, configured in `security` (`bridge/zenoh_security.py`).
"""

from __future__ import annotations

import atexit
import json
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Literal

import zenoh

from bridge.config import bounds
from bridge.pubsub import DEFAULT_QOS, LivelinessEvent, PulledQueue, QoS, Sample, key_expr
from bridge.zenoh_security import SIM, SecurityConfig, client_settings, read_credentials

_LOCATOR = re.compile(r"(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[^/:\[\]]+):(\d{1,5})")
_PRIORITY = {
    "real_time": zenoh.Priority.REAL_TIME, "interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
    "interactive_low": zenoh.Priority.INTERACTIVE_LOW, "data_high": zenoh.Priority.DATA_HIGH,
    "data": zenoh.Priority.DATA, "data_low": zenoh.Priority.DATA_LOW,
    "background": zenoh.Priority.BACKGROUND,
}
_CONGESTION = {"drop": zenoh.CongestionControl.DROP, "block": zenoh.CongestionControl.BLOCK}


def check_locator(text: str) -> str:
    """A Zenoh endpoint `proto/host:port` (tcp, udp, tls, quic, ws); ValueError otherwise."""
    m = _LOCATOR.fullmatch(text) if isinstance(text, str) else None
    if m is None or not 0 <= int(m.group(3)) <= 65535:
        raise ValueError(f"Zenoh endpoint must look like 'tcp/127.0.0.1:7447', got {text!r}")
    return text


@dataclass(frozen=True)
class ZenohConfig:
    """How a participant joins Zenoh (the `dataplane.zenoh` section of a scenario).

    With `connect` empty the process starts an embedded router on `router_listen` (port 0:
    a free port) and connects to it; otherwise it connects to the listed routers or peers.
    """

    mode: Literal["client", "peer"] = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    router_listen: str = "tcp/127.0.0.1:0"
    multicast_scouting: bool = False
    open_timeout_s: float = field(default=5.0, metadata=bounds(gt=0))
    security: SecurityConfig = SecurityConfig()

    def __post_init__(self) -> None:
        for ep in (*self.connect, *self.listen, self.router_listen):
            check_locator(ep)
            if ep.startswith("tls/") and self.security.tls is None:
                raise ValueError(f"endpoint {ep!r} is TLS: it needs security.tls (root_ca_certificate...)")
        if self.security.tls is not None:
            used = self.connect or (self.router_listen,)
            plain = [ep for ep in used if not ep.startswith("tls/")]
            if plain:
                raise ValueError(f"security.tls is set but {plain} would carry the data plane in the clear: "
                                 "use tls/ endpoints")


def _config(mode: str, connect=(), listen=(), multicast: bool = False, timeout_s: float = 5.0,
            settings: dict[str, str] | None = None) -> zenoh.Config:
    """A Zenoh config; `settings` are further entries (config path -> JSON), e.g. security."""
    conf = zenoh.Config()
    for path, value in (settings or {}).items():
        conf.insert_json5(path, value)
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if mode == "client":
        conf.insert_json5("connect/timeout_ms", json.dumps(int(timeout_s * 1000)))
    return conf


def _free_tcp_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class EmbeddedRouter:
    """A Zenoh router inside this process; `endpoint` is where clients connect.

    It opens without Zenoh's scouting delay (`scouting/delay`, by default half a second in
    which a new router or peer waits to discover others before it returns): this router
    connects to nobody and scouts for nobody (multicast off), so the wait bought nothing
    and every run with Zenoh paid it at start."""

    ATTEMPTS = 5

    def __init__(self, listen: str = "tcp/127.0.0.1:0", settings: dict[str, str] | None = None) -> None:
        """`settings`: further config entries (TLS, credentials, access control)."""
        m = _LOCATOR.fullmatch(check_locator(listen))
        proto, host, port = m.group(1), m.group(2), int(m.group(3))
        last: Exception | None = None
        for _ in range(self.ATTEMPTS if port == 0 else 1):
            chosen = port or _free_tcp_port(host.strip("[]"))
            endpoint = f"{proto}/{host}:{chosen}"
            try:
                self.session = zenoh.open(_config("router", listen=[endpoint],
                                                  settings={**(settings or {}), "scouting/delay": "0"}))
            except zenoh.ZError as exc:  # the free port was taken in between: try another
                last = exc
                continue
            self.endpoint = endpoint
            return
        raise OSError(f"cannot start a Zenoh router on {listen}: {last}")

    def close(self) -> None:
        self.session.close()


class _ZenohPublisher:
    def __init__(self, pub) -> None:
        self._pub = pub

    def put(self, payload: bytes) -> None:
        self._pub.put(payload)

    def wait_matched(self, timeout_s: float) -> bool:
        """Block up to `timeout_s` until Zenoh reports a matching subscriber (one declared in
        another session takes a round trip through the router to be known here)."""
        if self._pub.matching_status.matching:
            return True
        matched = threading.Event()
        listener = self._pub.declare_matching_listener(lambda st: st.matching and matched.set())
        try:
            return self._pub.matching_status.matching or matched.wait(timeout_s)
        finally:
            listener.undeclare()


class _ZenohLiveliness(PulledQueue):
    """Liveliness events, pushed by Zenoh's callback thread (rare: a deque suffices)."""

    def __init__(self) -> None:
        super().__init__(self._undeclare)
        self.handle = None

    def _undeclare(self, _self) -> None:
        if self.handle is not None:
            self.handle.undeclare()
            self.handle = None


class _ZenohSubscription:
    """Samples queued inside Zenoh (a ring channel, no Python callback per sample), drained
    by `poll`. Taking samples without a callback keeps Zenoh's threads off the GIL, which
    under fan-out otherwise adds milliseconds of latency; a ring never stalls the session's
    receive thread when a consumer is slow: the oldest samples are dropped (and show up as
    sequence-gap loss)."""

    WAIT_STEP_S = 0.0005

    def __init__(self, session, keyexpr: zenoh.KeyExpr, capacity: int) -> None:
        self._sub = session.declare_subscriber(keyexpr, zenoh.handlers.RingChannel(capacity))
        self._held: list[Sample] = []
        self.closed = False

    def poll(self) -> list[Sample]:
        out, self._held = self._held, []
        if self.closed:
            return out
        recv = self._sub.try_recv
        while (s := recv()) is not None:
            out.append(Sample(str(s.key_expr), s.payload.to_bytes()))
        return out

    def wait(self, timeout_s: float) -> bool:
        """Up to `timeout_s` (wall time, in short sleeps) until a sample is there to poll."""
        for _ in range(max(1, int(timeout_s / self.WAIT_STEP_S))):
            if self._held:
                return True
            if not self.closed and (s := self._sub.try_recv()) is not None:
                self._held.append(Sample(str(s.key_expr), s.payload.to_bytes()))
                return True
            time.sleep(self.WAIT_STEP_S)
        return bool(self._held)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._sub.undeclare()


class _ZenohWokenSubscription(PulledQueue):
    """Samples handed over by a thread of its own that blocks in Zenoh's channel (the GIL
    released while it waits), so that `wait` returns the moment a sample comes. For the few
    low-rate subscriptions a process blocks on, such as a co-simulation's clock: polled in
    sleeps, each exchange would wait for the sleep to end, which in lock-step is most of a
    millisecond per tick and side. Every sample goes through the thread, so they stay in
    order.

    The thread ends when the subscriber is undeclared, and `close` waits for it: a thread
    still in Zenoh's call when the interpreter finalises is stopped by unwinding through
    that call, which aborts the process (a run that was stopping cleanly would end with
    SIGABRT). Subscriptions nobody closed are closed at exit (`_close_woken`)."""

    JOIN_S = 2.0

    def __init__(self, session, keyexpr: zenoh.KeyExpr, capacity: int) -> None:
        super().__init__(self._undeclare)
        self._sub = session.declare_subscriber(keyexpr, zenoh.handlers.RingChannel(capacity))
        self._pump_thread = threading.Thread(target=self._pump, name=f"zenoh-woken {keyexpr}", daemon=True)
        self._pump_thread.start()
        _WOKEN.add(self)

    def _pump(self) -> None:
        for s in self._sub:  # blocks in the channel; ends with the subscriber
            self.push(Sample(str(s.key_expr), s.payload.to_bytes()))

    def _undeclare(self, _self) -> None:
        try:
            self._sub.undeclare()
        except zenoh.ZError:  # its session was closed first, which ended the channel too
            pass
        self._pump_thread.join(self.JOIN_S)
        _WOKEN.discard(self)


#: the open ones (each thread holds its subscription, so a weak set would keep them all too)
_WOKEN: set[_ZenohWokenSubscription] = set()


@atexit.register
def _close_woken() -> None:
    """Close the woken subscriptions still open at exit, so their threads have left Zenoh
    before the interpreter finalises (`_ZenohWokenSubscription`)."""
    for sub in list(_WOKEN):
        sub.close()


class ZenohPubSub:
    """A participant's real Zenoh session."""

    def __init__(self, connect: tuple[str, ...] | list[str], mode: str = "client",
                 listen: tuple[str, ...] | list[str] = (), multicast_scouting: bool = False,
                 open_timeout_s: float = 5.0, queue_capacity: int = 65536,
                 settings: dict[str, str] | None = None) -> None:
        """`settings`: further config entries (TLS, the identity's credentials)."""
        for ep in (*connect, *listen):
            check_locator(ep)
        try:
            self.session = zenoh.open(_config(mode, connect, listen, multicast_scouting, open_timeout_s, settings))
        except zenoh.ZError as exc:  # a refused TLS handshake or credentials look the same: no link
            raise OSError(f"cannot open a Zenoh {mode} session to {list(connect)} (unreachable, or TLS or "
                          f"credentials refused): {exc}") from None
        self._init_state(queue_capacity)

    @classmethod
    def over(cls, session, queue_capacity: int = 65536) -> ZenohPubSub:
        """The contract over an already open session (the embedded router's own: a
        participant in the router's process then reaches it without a network hop). Closing
        this undeclares what it declared and leaves the session open."""
        self = cls.__new__(cls)
        self.session = session
        self._init_state(queue_capacity)
        self._owns_session = False
        return self

    def _init_state(self, queue_capacity: int) -> None:
        self.closed = False
        self.queue_capacity = queue_capacity
        self._subs: list = []
        self._keep: list = []
        self._owns_session = True

    def publisher(self, key: str, qos: QoS = DEFAULT_QOS) -> _ZenohPublisher:
        pub = self.session.declare_publisher(key_expr(key), congestion_control=_CONGESTION[qos.congestion],
                                             priority=_PRIORITY[qos.priority], express=qos.express)
        self._keep.append(pub)
        return _ZenohPublisher(pub)

    def subscribe(self, keyexpr: str, woken: bool = False) -> _ZenohSubscription | _ZenohWokenSubscription:
        """Samples on `keyexpr`, pulled by `poll`; `woken`: handed over by a thread, so that
        `wait` wakes at once (`_ZenohWokenSubscription`: for a low-rate key a process blocks on)."""
        kind = _ZenohWokenSubscription if woken else _ZenohSubscription
        sub = kind(self.session, key_expr(keyexpr), self.queue_capacity)
        self._subs.append(sub)
        return sub

    def declare_token(self, key: str):
        token = self.session.liveliness().declare_token(key_expr(key))
        self._keep.append(token)
        return token

    def subscribe_liveliness(self, keyexpr: str) -> _ZenohLiveliness:
        sub = _ZenohLiveliness()
        push = sub.push
        put = zenoh.SampleKind.PUT
        sub.handle = self.session.liveliness().declare_subscriber(
            key_expr(keyexpr), lambda s: push(LivelinessEvent(str(s.key_expr), s.kind == put)),
            history=True)
        self._subs.append(sub)
        return sub

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for sub in self._subs:
            sub.close()
        if self._owns_session:
            self.session.close()
            return
        for entity in self._keep:  # a borrowed session lives on: withdraw what we declared
            try:
                entity.undeclare()
            except zenoh.ZError:  # already undeclared by its owner
                pass


def open_zenoh(cfg: ZenohConfig, router_endpoint: str | None = None, identity: str = SIM,
               credentials: dict[str, str] | None = None) -> ZenohPubSub:
    """A session per `cfg`: to its `connect` list, or to the embedded router's endpoint, as
    `identity` (its password from `credentials`, or from `cfg.security.credentials_file`)."""
    connect = cfg.connect or ((router_endpoint,) if router_endpoint else ())
    if not connect and cfg.mode == "client":
        raise ValueError("a Zenoh client needs a router: set dataplane.zenoh.connect or start "
                         "the embedded router")
    if credentials is None and cfg.security.auth == "file":
        credentials = read_credentials(cfg.security.credentials_file)
    return ZenohPubSub(connect, cfg.mode, cfg.listen, cfg.multicast_scouting, cfg.open_timeout_s,
                       settings=client_settings(cfg.security, identity, credentials))
