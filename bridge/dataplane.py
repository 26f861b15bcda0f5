"""Typed streams of the data plane: the key space, the payload codec, QoS and accounting.

A `DataPlane` is one participant's view over a `PubSub` session (in-process or Zenoh). It
stamps a sequence number per publisher and decodes what arrives as hostile input: a payload
that fails to decode or is outside the physical bounds (`bridge.payload.PayloadLimits`), is of
the wrong type for its stream, or arrives on a key that is not exactly the canonical key of
its own sysid and stream is counted by reason (`rejected`) and dropped. Per stream it keeps
published / received / decode errors (every rejection) / late (not newer than the newest seen
from that source) / lost, estimated per source from gaps in the sequence numbers, and
restarts: a jump of more than `SEQ_WINDOW` either way is a publisher that restarted (or a
forgery), not `2^32` lost samples.

QoS per stream (rationale in docs/dataplane.md): neighbour state is superseded by the next one,
so it drops under congestion rather than stall a control loop, at high data priority;
detections, tracks and truth each carry information that is not repeated, so they block
instead of drop. None is express: an express put costs about 10x the CPU of a batched one,
and batching adds only tens of microseconds.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge import payload as codec
from bridge.config import bounds
from bridge.keyspace import boat_key, check_fleet, parse_boat_key, truth_key
from bridge.payload import PayloadLimits
from bridge.pubsub import FanOut, FanOutConsumer, InProcessBus, PubSub, QoS, Subscription
from bridge.stream_links import StreamLinks
from bridge.zenoh_pubsub import EmbeddedRouter, ZenohConfig, ZenohPubSub, open_zenoh
from bridge.zenoh_security import (
    SIM,
    generate_credentials,
    read_credentials,
    reads_boat_keys_only,
    router_settings,
)

Stream = Literal["state", "detections", "tracks", "truth"]
STREAM_QOS: dict[str, QoS] = {
    "state": QoS(congestion="drop", priority="data_high", express=False),
    "detections": QoS(congestion="block", priority="data", express=False),
    "tracks": QoS(congestion="block", priority="data", express=False),
    "truth": QoS(congestion="block", priority="data_low", express=False),
}
STREAM_TYPE = {"state": codec.NeighbourState, "detections": codec.DetectionBatch,
               "tracks": codec.TrackBatch, "truth": codec.TruthBatch}


@dataclass(frozen=True)
class DataPlaneConfig:
    """The `dataplane:` section of a scenario. `inprocess` is deterministic and needs no
    network; `zenoh` is used whenever participants are separate processes or hosts."""

    transport: Literal["inprocess", "zenoh"] = "inprocess"
    fleet: str = "fleet"
    zenoh: ZenohConfig = ZenohConfig()
    #: How often each boat publishes its neighbour state.
    state_rate_hz: float = field(default=5.0, metadata=bounds(gt=0, le=100))
    #: Physical bounds every received payload must respect (else rejected and counted).
    limits: PayloadLimits = PayloadLimits()

    def __post_init__(self) -> None:
        check_fleet(self.fleet)


#: Why a subscription drops a sample besides `bridge.payload.REASONS`: a message of another
#: stream's type, a key that is not the canonical key of the payload's sysid and stream, and
#: (emulated radio links) a frame whose check failed.
PLANE_REASONS = ("wrong_type", "key_mismatch", "link_corrupted")
#: A sequence jump larger than this (either way) is a restart of the publisher, not loss.
SEQ_WINDOW = 65536
#: Samples a subscription holds past their admission (`StreamSubscription.admit_until`) at
#: most: a flood on a boat's key (what its real publisher never sent) is then taken, and
#: rejected or counted, instead of growing without bound. A lookahead holds a few dozen.
MAX_WAITING = 4096


@dataclass
class StreamCounters:
    published: int = 0
    received: int = 0
    decode_errors: int = 0
    late: int = 0
    lost: int = 0
    restarts: int = 0
    #: Samples a publisher with its radio down did not send (their sequence numbers are
    #: used: receivers count them lost), and samples a receiver with its radio down did not
    #: hear (fault injection, `usv_swarm.faults`).
    muted: int = 0
    unheard: int = 0
    #: Dropped samples by reason (`bridge.payload.REASONS`, `PLANE_REASONS`).
    rejected: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.decode_errors += 1
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def as_dict(self) -> dict:
        return {**self.__dict__, "rejected": dict(self.rejected)}


class _SeqTracker:
    """Per-source sequence accounting: lost = span of seqs seen - distinct arrivals, summed
    over the source's runs (a jump beyond `SEQ_WINDOW` starts a new run)."""

    __slots__ = ("first", "newest", "count", "lost_before", "restarts")

    def __init__(self, seq: int) -> None:
        self.first = self.newest = seq
        self.count = 1
        self.lost_before = 0
        self.restarts = 0

    def see(self, seq: int) -> bool:
        """Record `seq`; False if it is not newer than the newest seen (late or duplicate)."""
        if abs(seq - self.newest) > SEQ_WINDOW:
            self.lost_before += self._run_lost()
            self.restarts += 1
            self.first = self.newest = seq
            self.count = 1
            return True
        if seq > self.newest:
            self.newest = seq
            self.count += 1
            return True
        if seq >= self.first:
            self.count += 1
        return False

    def _run_lost(self) -> int:
        return max(0, self.newest - self.first + 1 - self.count)

    @property
    def lost(self) -> int:
        return self.lost_before + self._run_lost()


class StreamPublisher:
    def __init__(self, plane: DataPlane, stream: str, key: str) -> None:
        self._plane = plane
        self.stream = stream
        self._pub = plane.pubsub.publisher(key, STREAM_QOS[stream])
        self._type = STREAM_TYPE[stream]
        self.seq = 0
        #: Samples put on the wire (`seq` less the muted ones): what lock-step waits count.
        self.sent = 0
        #: The sender's radio is down: `put` uses a sequence number and sends nothing.
        self.muted = False

    def put(self, msg: codec.Message) -> None:
        if not isinstance(msg, self._type):
            raise TypeError(f"{self.stream} stream carries {self._type.__name__}, got {type(msg).__name__}")
        counters = self._plane.counters[self.stream]
        if self.muted:
            self.seq += 1
            counters.muted += 1
            return
        self._pub.put(codec.encode(msg, self.seq))
        self.seq += 1
        self.sent += 1
        counters.published += 1

    def wait_matched(self, timeout_s: float) -> bool:
        """Up to `timeout_s` of wall time until some subscriber matches (Zenoh), so the
        first samples are not published to nobody."""
        return self._pub.wait_matched(timeout_s)


class StreamSubscription:
    """Decoded messages of one stream from every matching source, in arrival order."""

    def __init__(self, plane: DataPlane, stream: str, keyexpr: str, source: int | str = "*") -> None:
        self._plane = plane
        self.stream = stream
        self.source = source
        self._type = STREAM_TYPE[stream]
        self._sub = plane.raw_subscription(keyexpr)
        self._links = plane.links.for_stream(stream) if plane.links is not None else None
        #: The subscription's test that nothing has arrived, where it has one (an in-process
        #: queue; a Zenoh subscription is read to know).
        self._empty = getattr(self._sub, "empty", None)
        self._staged: list = []
        #: Messages received per source sysid (decoded, kept).
        self.received_from: dict[int, int] = {}
        #: Samples that reached this subscription per source sysid (0: the truth stream),
        #: before link emulation and decoding: what lock-step waits count.
        self.arrived_from: dict[int, int] = {}
        #: Per source sysid, how many samples may be taken in all (`admit_until`); None: all.
        self._admit: dict[int, int] | None = None
        self._admitted_from: dict[int, int] = {}
        self._waiting: list = []  # (source, from a boat key, sample) past their admission
        #: The receiver's radio (or its process) is down: samples arrive (counted for
        #: lock-step waits, through their links) and `poll` hands none out, counting them
        #: `unheard` (fault injection, `usv_swarm.faults`).
        self.deaf = False

    @property
    def emulated(self) -> bool:
        """Whether what arrives goes through emulated links, entering them when it is read."""
        return self._links is not None

    def prefetch(self) -> None:
        """Decode what has arrived and keep it for the next `poll` (`received_from` counts
        it at once, for lock-step waits)."""
        self._staged.extend(self._read())

    def poll(self, before_us: int | None = None) -> list:
        """Messages that arrived, in arrival order. With `before_us`, only those stamped
        earlier; the rest wait for a later poll (lock-step consumers read what was said in
        earlier ticks, whatever the delivery timing). `received` counts what is handed out."""
        if not self._staged and not self._waiting and self._empty is not None and self._empty() and (
                self._links is None or self._links.idle(self._plane.links.now_us())):
            return []  # most polls of most ticks: nothing came, nothing is held or due
        staged = self._staged + self._read()
        if not staged:
            return []
        if before_us is None:
            out, self._staged = staged, []
        else:
            out, later = [], []
            for e in staged:
                (out if e[0].time_us < before_us else later).append(e)
            self._staged = later
        # Decided and counted when handed out: when a sample is read depends on the deployment.
        counters = self._plane.counters[self.stream]
        if self.deaf and out:
            counters.unheard += len(out)
            return []
        trackers = self._plane._seq[self.stream]
        for _msg, key, seq in out:
            tracker = trackers.get(key)
            if tracker is None:
                trackers[key] = _SeqTracker(seq)
            elif not tracker.see(seq):
                counters.late += 1
        counters.received += len(out)
        return [e[0] for e in out]

    def admit_until(self, counts: dict[int, int]) -> None:
        """Take at most `counts[src]` samples from each source listed, in all; later ones
        wait, in order, for a larger count (sources not listed are not held). A receiver
        that lags its senders in sim time (a planner process the boats have run ahead of)
        gives what each had published by the tick it is stepping, so a sample enters its
        link, or is handed out, at the tick it was sent, as in lock-step."""
        self._admit = counts

    def _admitted(self) -> list:
        """(source, from a boat key, sample) of what may be taken now: the samples still
        waiting, then what arrived since the last read (counted in `arrived_from`), each
        source's in order up to its admission."""
        arrived, admit, admitted = self.arrived_from, self._admit, self._admitted_from
        entries, self._waiting = self._waiting, []
        for sample in self._sub.poll():
            parsed = parse_boat_key(sample.key)
            src = parsed[1] if parsed is not None else 0
            arrived[src] = arrived.get(src, 0) + 1
            entries.append((src, parsed is not None, sample))
        taken = []
        force = len(entries) - MAX_WAITING  # past the bound, the oldest are taken unadmitted
        for entry in entries:
            src = entry[0]
            n = admitted.get(src, 0)
            if admit is not None and n >= admit.get(src, n + 1):  # it and its source's later ones wait
                if force <= 0:
                    self._waiting.append(entry)
                    continue
                force -= 1
            admitted[src] = n + 1
            taken.append(entry)
        return taken

    def _read(self) -> list:
        links = self._links
        if links is None:
            return self._take([(sample.key, sample.payload, True) for _, _, sample in self._admitted()])
        now_us = self._plane.links.now_us()
        out = self._take([(sample.key, sample.payload, True) for sample in links.offer_many(self._admitted(), now_us)])
        due = links.due(now_us)
        if due:
            out.extend(self._take(due))
        return out

    def _take(self, samples: list) -> list:
        """(message, key, seq) of `samples` ((key, payload, intact) each) that decode to this
        stream's type from the sysid their key names; the rest counted by reason (a sample
        that failed the radio's frame check is dropped, as a MAVLink CRC error)."""
        out: list = []
        if not samples:
            return out
        plane, stream, kind = self._plane, self.stream, self._type
        counters, decode, canonical = plane.counters[stream], plane.decoder.decode, plane.canonical_key
        received = self.received_from
        for key, payload, intact in samples:
            if not intact:
                counters.reject("link_corrupted")
                continue
            try:
                seq, msg = decode(payload)
            except codec.PayloadError as exc:
                counters.reject(exc.reason)
                continue
            if not isinstance(msg, kind):
                counters.reject("wrong_type")
                continue
            sysid = msg.sysid
            if key != canonical(stream, sysid):  # usv/f/abc/state, another sysid...
                counters.reject("key_mismatch")
                continue
            received[sysid] = received.get(sysid, 0) + 1
            out.append((msg, key, seq))
        return out

    def wait(self, timeout_s: float) -> bool:
        return self._sub.wait(timeout_s)

    def close(self) -> None:
        self._sub.close()


class Membership:
    """Which boats hold a liveliness token, from a liveliness subscription."""

    def __init__(self, plane: DataPlane) -> None:
        self._sub = plane.pubsub.subscribe_liveliness(boat_key(plane.fleet, "*", "alive"))
        self.alive: set[int] = set()

    def poll(self) -> tuple[list[int], list[int]]:
        """(joined, left) since the last poll; `alive` is updated."""
        joined, left = [], []
        for ev in self._sub.poll():
            parsed = parse_boat_key(ev.key)
            if parsed is None:
                continue
            sysid = parsed[1]
            if ev.alive and sysid not in self.alive:
                self.alive.add(sysid)
                joined.append(sysid)
            elif not ev.alive and sysid in self.alive:
                self.alive.discard(sysid)
                left.append(sysid)
        return joined, left

    def wait(self, timeout_s: float) -> bool:
        return self._sub.wait(timeout_s)

    def close(self) -> None:
        self._sub.close()


class SharedDecoder:
    """Decoded payloads by their bytes, for the planes of one process: a sample fanned out
    to many receivers here (each boat's planner hears every neighbour's state and tracks) is
    decoded and bounds-checked once. Messages are frozen dataclasses and their arrays are
    made read-only, so receivers can share them. A payload that fails to decode is not kept:
    each receiver decodes it again and counts its own rejection."""

    SIZE = 1024  # payloads kept (a tick's fan-out is a few dozen); then it starts again

    def __init__(self, limits: PayloadLimits = codec.DEFAULT_LIMITS) -> None:
        self.limits = limits
        self._memo: dict[bytes, tuple[int, codec.Message]] = {}

    def decode(self, payload: bytes) -> tuple[int, codec.Message]:
        """(sequence number, message); PayloadError as `bridge.payload.decode`."""
        payload = bytes(payload)  # a no-op for bytes; a buffer (a link's copy) is hashable as bytes
        got = self._memo.get(payload)
        if got is None:
            got = codec.decode(payload, self.limits)
            for f in dataclasses.fields(got[1]):
                value = getattr(got[1], f.name)
                if isinstance(value, np.ndarray):
                    value.flags.writeable = False
            if len(self._memo) >= self.SIZE:
                self._memo.clear()
            self._memo[payload] = got
        return got


class SharedReads:
    """Zenoh subscriptions shared by the planes of one process that may read the same keys
    (boats' and the station's identities): one `FanOut` per key expression, over a session
    of its own (opened by `open_session` as the first plane that subscribes), so a plane
    that closes leaves the others hearing. Twenty boats' planners in one process each hear
    every neighbour's state: one subscription brings each sample over the router once, not
    twenty times."""

    def __init__(self, open_session: Callable[[str], ZenohPubSub]) -> None:
        self._open_session = open_session
        self._session: ZenohPubSub | None = None
        self._fans: dict[str, FanOut] = {}

    def subscribe(self, keyexpr: str, identity: str) -> FanOutConsumer:
        """A consumer of the shared subscription to `keyexpr`, for a plane opened as `identity`."""
        if self._session is None:
            self._session = self._open_session(identity)
        fan = self._fans.get(keyexpr)
        if fan is None or fan.closed:
            fan = self._fans[keyexpr] = FanOut(self._session.subscribe(keyexpr), self._session.queue_capacity)
        return fan.consumer()

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None
        self._fans.clear()


_UNASKED = object()  # a canonical key not looked up yet (None is an answer)


class DataPlane:
    """One participant's typed access to the fleet's streams."""

    def __init__(self, pubsub: PubSub, fleet: str = "fleet", links: StreamLinks | None = None,
                 decoder: SharedDecoder | None = None, shared: Callable[[str], FanOutConsumer] | None = None) -> None:
        self.pubsub = pubsub
        #: How this plane's stream subscriptions subscribe when they share other planes'
        #: (`SharedReads.subscribe` for its identity); None: on its own session.
        self._shared = shared
        self._consumers: list[FanOutConsumer] = []
        self.fleet = check_fleet(fleet)
        #: How this plane decodes what arrives, and within which limits (shared by the planes
        #: of a factory; default limits for a plane of its own).
        self.decoder = decoder if decoder is not None else SharedDecoder()
        #: Emulated radio links of what this participant receives (None: ideal links).
        self.links = links
        self.counters = {s: StreamCounters() for s in STREAM_QOS}
        self._seq: dict[str, dict[str, _SeqTracker]] = {s: {} for s in STREAM_QOS}
        self._canonical: dict[tuple[str, int], str | None] = {}

    def _key(self, stream: str, sysid: int | str) -> str:
        if stream == "truth":
            return truth_key(self.fleet)
        return boat_key(self.fleet, sysid, stream)

    def canonical_key(self, stream: str, sysid: int) -> str | None:
        """The one key a message of `stream` from `sysid` may arrive on (None: no such key,
        e.g. sysid 0 on a boat stream). Kept per (stream, sysid) once asked: every sample
        received asks, and the pairs are bounded (a stream's payload holds 16-bit sysids)."""
        key = self._canonical.get((stream, sysid), _UNASKED)
        if key is _UNASKED:
            if stream == "truth":
                key = truth_key(self.fleet) if sysid == 0 else None
            else:
                key = boat_key(self.fleet, sysid, stream) if 0 < sysid <= 0xFFFF else None
            self._canonical[(stream, sysid)] = key
        return key

    def raw_subscription(self, keyexpr: str) -> Subscription:
        """The subscription to `keyexpr` that a stream subscription reads: on this plane's
        session, or a consumer of one shared with the process's other planes."""
        if self._shared is None:
            return self.pubsub.subscribe(keyexpr)
        consumer = self._shared(keyexpr)
        self._consumers.append(consumer)
        return consumer

    def publisher(self, stream: Stream, sysid: int = 0) -> StreamPublisher:
        """Publisher of boat `sysid`'s `stream` (the truth stream has no sysid)."""
        return StreamPublisher(self, stream, self._key(stream, sysid))

    def subscribe(self, stream: Stream, sysid: int | str = "*") -> StreamSubscription:
        """Messages of `stream` from boat `sysid`, or every boat with "*"."""
        return StreamSubscription(self, stream, self._key(stream, sysid), sysid)

    def announce(self, sysid: int):
        """Declare boat `sysid` alive for as long as this session (or the token) lives."""
        return self.pubsub.declare_token(boat_key(self.fleet, sysid, "alive"))

    def membership(self) -> Membership:
        return Membership(self)

    def snapshot(self) -> dict[str, dict]:
        """Counters per stream, with loss and restarts summed over sources."""
        out = {}
        for stream, c in self.counters.items():
            c.lost = sum(t.lost for t in self._seq[stream].values())
            c.restarts = sum(t.restarts for t in self._seq[stream].values())
            out[stream] = c.as_dict()
        return out

    def close(self) -> None:
        for consumer in self._consumers:
            consumer.close()
        self.pubsub.close()


class DataPlaneFactory:
    """Opens the sessions of one deployment: an in-process bus, or Zenoh through the embedded
    router (started on first use) or the configured external endpoints.

    The embedded router is secured per `dataplane.zenoh.security`: with `auth: auto` it gets
    fresh credentials for every identity (`bridge.zenoh_security`, removed on `close`) and
    each session opens as the identity its caller names, so the router's access rules know
    who may publish and read what."""

    def __init__(self, cfg: DataPlaneConfig) -> None:
        self.cfg = cfg
        self.bus = InProcessBus() if cfg.transport == "inprocess" else None
        self.router: EmbeddedRouter | None = None
        #: The credentials file the embedded router checks (None: no user/password).
        self.credentials_file: str | None = None
        self._credentials: dict[str, str] | None = None
        self._generated: str | None = None
        self._opened: list[DataPlane] = []
        self._decoder = SharedDecoder(cfg.limits)  # one per process: every plane opened here
        # the boats' and the station's Zenoh planes of this factory read through one session
        self._shared = SharedReads(lambda identity: open_zenoh(self.cfg.zenoh, self.router_endpoint, identity,
                                                               self._credentials))

    @property
    def router_endpoint(self) -> str | None:
        if self.cfg.transport != "zenoh" or self.cfg.zenoh.connect:
            return None
        if self.router is None:
            sec = self.cfg.zenoh.security
            if sec.auth == "auto":
                self.credentials_file = self._generated = generate_credentials()
            elif sec.auth == "file":
                self.credentials_file = sec.credentials_file
            self.router = EmbeddedRouter(self.cfg.zenoh.router_listen,
                                         router_settings(sec, self.cfg.fleet, self.credentials_file))
        return self.router.endpoint

    @property
    def client_config(self) -> DataPlaneConfig:
        """The data-plane config another process needs to join this deployment (the embedded
        router's endpoint and, if generated, its credentials file)."""
        if self.router_endpoint is None:
            return self.cfg
        z = self.cfg.zenoh
        sec = z.security
        if self.credentials_file is not None:
            sec = dataclasses.replace(sec, auth="file", credentials_file=self.credentials_file)
        return dataclasses.replace(self.cfg, transport="zenoh",
                                   zenoh=dataclasses.replace(z, connect=(self.router_endpoint,), security=sec))

    def open(self, links: StreamLinks | None = None, identity: str = SIM) -> DataPlane:
        """A new participant's session (closed with the factory if not before), opened as
        `identity` (`bridge.zenoh_security`: a boat's, the station's, the simulation's), its
        incoming links emulated by `links` if given."""
        if self.bus is not None:
            plane = DataPlane(self.bus.session(), self.cfg.fleet, links, self._decoder)
        else:
            endpoint = self.router_endpoint
            if self._credentials is None and self.credentials_file is not None:
                self._credentials = read_credentials(self.credentials_file)
            # planes that may read the same keys share their subscriptions (the simulation's
            # identity may read more: its planes keep their own)
            shared = functools.partial(self._shared.subscribe, identity=identity) \
                if reads_boat_keys_only(identity) else None
            plane = DataPlane(open_zenoh(self.cfg.zenoh, endpoint, identity, self._credentials), self.cfg.fleet,
                              links, self._decoder, shared)
        self._opened.append(plane)
        return plane

    def open_local(self) -> DataPlane:
        """A session for a participant in this process: over the embedded router's own
        session when there is one (no network hop; inside the router, so not subject to its
        access rules), else as `open` with the simulation's identity."""
        if self.bus is not None or self.router_endpoint is None:
            return self.open()
        plane = DataPlane(ZenohPubSub.over(self.router.session), self.cfg.fleet, decoder=self._decoder)
        self._opened.append(plane)
        return plane

    def close(self) -> None:
        for plane in self._opened:
            plane.close()
        self._opened.clear()
        self._shared.close()
        if self.router is not None:
            self.router.close()
            self.router = None
        if self._generated is not None:
            shutil.rmtree(os.path.dirname(self._generated), ignore_errors=True)
            self._generated = None
