"""Link emulation on the simulation clock: delay, jitter, loss, duplication, reordering,
bandwidth with a bounded queue, corruption, outages and range-dependent loss.

`LinkModel` describes one direction of a link; `LinkEmulator` applies it to the packets
(datagrams, or MAVLink frames) submitted to it, drawing from one named RNG stream, and hands
them out when they are due in sim time - deterministic in lock-step, paced by whoever
advances the clock in real time. Per packet, in order:

1. outage: dropped while `now` is inside a scheduled outage window;
2. range: beyond `comm_range_m` nothing is delivered; inside, loss grows linearly from 0 at
   `range_loss_start_m` to `range_loss_at_range` at the range (distance given per packet);
3. loss: Bernoulli(`loss_prob`), or Gilbert-Elliott with a good and a bad state (transition
   probabilities per packet, a loss probability in each state) for bursts;
4. bandwidth: with `bandwidth_bps` > 0 the packet queues behind the ones before it and takes
   len * 8 / bps to serialise; a packet that would make the queue exceed `queue_bytes` is
   dropped (tail drop);
5. delay: `delay_s` + jitter (normal, uniform or Pareto, optionally correlated with the last
   draw as netem does); order is kept unless the packet is picked for reordering
   (`reorder_prob`: it is held `reorder_gap_s` longer, so later packets overtake it);
6. corruption: with `corrupt_prob` one random bit is flipped (a MAVLink receiver sees a CRC
   error);
7. duplication: with `duplicate_prob` a second copy follows;
8. memory: a packet (or its duplicate) that would take what is in flight beyond
   `max_in_flight_bytes` (payload plus `PACKET_OVERHEAD_BYTES` of bookkeeping each) is dropped
   and counted in `in_flight_drops`, so an hour of delay at a high rate cannot exhaust memory.
"""

from __future__ import annotations

import heapq
from array import array
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from bridge.transport import idle_test

#: Memory one packet in flight costs besides its payload (its heap entry and objects, measured
#: with tracemalloc: about 265 bytes), bytes.
PACKET_OVERHEAD_BYTES = 280


@dataclass(frozen=True)
class LinkModel:
    """One direction of a link (the `link:` sections of a scenario, and `usv-swarm linkem`)."""

    delay_s: float = field(default=0.0, metadata=bounds(ge=0))
    jitter: Literal["none", "normal", "uniform", "pareto"] = "none"
    jitter_s: float = field(default=0.0, metadata=bounds(ge=0))
    jitter_correlation: float = field(default=0.0, metadata=bounds(ge=0, lt=1))
    pareto_shape: float = field(default=2.5, metadata=bounds(gt=1))
    loss: Literal["none", "bernoulli", "gilbert_elliott"] = "none"
    loss_prob: float = field(default=0.0, metadata=bounds(ge=0, le=1))
    ge_good_to_bad: float = field(default=0.01, metadata=bounds(ge=0, le=1))
    ge_bad_to_good: float = field(default=0.3, metadata=bounds(gt=0, le=1))
    ge_loss_good: float = field(default=0.0, metadata=bounds(ge=0, le=1))
    ge_loss_bad: float = field(default=1.0, metadata=bounds(ge=0, le=1))
    duplicate_prob: float = field(default=0.0, metadata=bounds(ge=0, le=1))
    reorder_prob: float = field(default=0.0, metadata=bounds(ge=0, le=1))
    reorder_gap_s: float = field(default=0.05, metadata=bounds(ge=0))
    bandwidth_bps: float = field(default=0.0, metadata=bounds(ge=0))
    queue_bytes: int = field(default=65536, metadata=bounds(ge=1))
    corrupt_prob: float = field(default=0.0, metadata=bounds(ge=0, le=1))
    outages_s: tuple[tuple[float, float], ...] = ()
    comm_range_m: float = field(default=0.0, metadata=bounds(ge=0))  # 0: unlimited
    range_loss_start_m: float = field(default=0.0, metadata=bounds(ge=0))
    range_loss_at_range: float = field(default=0.0, metadata=bounds(ge=0, le=1))
    #: The most memory packets in flight may hold (payload + overhead); beyond it, dropped.
    max_in_flight_bytes: int = field(default=64 * 1024 * 1024, metadata=bounds(ge=1))

    @property
    def ranged(self) -> bool:
        """Whether the model has a range (`comm_range_m`): only then does it read the
        distance between the ends."""
        return self.comm_range_m > 0

    def __post_init__(self) -> None:
        for a, b in self.outages_s:
            if not 0 <= a < b:
                raise ValueError(f"outage windows must be [start, end) with 0 <= start < end, got [{a}, {b}]")


@dataclass
class LinkCounters:
    sent: int = 0
    delivered: int = 0
    lost: int = 0
    queue_drops: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    out_of_range: int = 0
    outage_drops: int = 0
    in_flight_drops: int = 0


class LinkEmulator:
    """Packets in (`submit`), due packets out (`due`), on integer-microsecond sim time."""

    def __init__(self, model: LinkModel, rng: np.random.Generator, latency_window: int | None = None) -> None:
        """`latency_window`: keep only about the last that many latencies (a long-running
        proxy), else every one (a run's record)."""
        self.model = model
        self.rng = rng
        self.counters = LinkCounters()
        #: One-way latency of every delivery (or of the recent ones, with `latency_window`),
        #: in delivery order (a compact int64 array).
        self.latencies_us = array("q")
        self._latency_window = latency_window
        self._in_flight_bytes = 0
        self._heap: list[tuple] = []  # (due_us, order, seq, data, sent_us, tag)
        self._order = 0
        self._seq = 0
        self._bad = False
        self._last_jitter_s = 0.0
        self._last_due_us = 0
        self._busy_until_us = 0
        self._queued: deque[tuple[int, int]] = deque()  # (start of serialisation, bytes) still waiting
        self._queued_bytes = 0
        self._max_delivered_seq = -1
        #: A model of delay, jitter and Bernoulli loss alone (the common radio): `submit`
        #: takes a short path with the same draws, in the same order.
        self._plain = (not model.outages_s and not model.ranged and model.loss != "gilbert_elliott"
                       and model.bandwidth_bps <= 0 and model.reorder_prob == 0 and model.corrupt_prob == 0
                       and model.duplicate_prob == 0)
        #: The Bernoulli loss probability (None: no loss draw), whether a jitter is drawn, the delay.
        self._loss_prob = model.loss_prob if model.loss == "bernoulli" else None
        self._jitters = model.jitter != "none" and model.jitter_s != 0
        self._delay_s = model.delay_s
        #: Whether `submit` needs the distance between the ends (`LinkModel.ranged`): callers
        #: skip the position look-up without the property's call.
        self.ranged = model.ranged

    # ------------------------------------------------------------ in

    def submit(self, data: bytes, now_us: int, distance_m: float | None = None, tag=None) -> None:
        """Offer a packet at `now_us`; `distance_m` between the ends (range models), `tag`
        travels with it (a transport's peer)."""
        c = self.counters
        c.sent += 1
        seq = self._seq
        self._seq = seq + 1
        if self._plain:  # steps 3, 5 and 8 of the module's list, as they run for such a model
            p = self._loss_prob
            if p is not None and self.rng.random() < p:
                c.lost += 1
                return
            due = now_us + int(round((self._delay_s + (self._jitter() if self._jitters else 0.0)) * 1e6))
            if due < self._last_due_us:
                due = self._last_due_us
            self._last_due_us = due
            self._push(due, seq, data, now_us, tag)
            return
        m = self.model
        if m.outages_s and any(a * 1e6 <= now_us < b * 1e6 for a, b in m.outages_s):
            c.outage_drops += 1
            return
        if distance_m is not None and m.ranged:
            if distance_m > m.comm_range_m:
                c.out_of_range += 1
                return
            span = m.comm_range_m - m.range_loss_start_m
            if span > 0 and distance_m > m.range_loss_start_m:
                p = m.range_loss_at_range * (distance_m - m.range_loss_start_m) / span
                if self.rng.random() < p:
                    c.lost += 1
                    return
        if m.loss == "bernoulli":  # the common case, without a call
            if self.rng.random() < m.loss_prob:
                c.lost += 1
                return
        elif m.loss == "gilbert_elliott" and self._lose_bursty():
            c.lost += 1
            return
        start_us = now_us
        if m.bandwidth_bps > 0:
            while self._queued and self._queued[0][0] <= now_us:  # started serialising: left the queue
                self._queued_bytes -= self._queued.popleft()[1]
            if self._queued_bytes + len(data) > m.queue_bytes:
                c.queue_drops += 1
                return
            start_us = max(now_us, self._busy_until_us)
            self._busy_until_us = start_us + int(round(len(data) * 8 / m.bandwidth_bps * 1e6))
            if start_us > now_us:
                self._queued.append((start_us, len(data)))
                self._queued_bytes += len(data)
            start_us = self._busy_until_us
        jitter_s = self._jitter() if m.jitter != "none" else 0.0
        due = start_us + int(round((m.delay_s + jitter_s) * 1e6))
        if m.reorder_prob > 0 and self.rng.random() < m.reorder_prob:
            due += int(round(m.reorder_gap_s * 1e6))
        else:
            due = max(due, self._last_due_us)  # order kept unless picked for reordering
            self._last_due_us = due
        if m.corrupt_prob > 0 and self.rng.random() < m.corrupt_prob and data:
            buf = bytearray(data)
            bit = int(self.rng.integers(len(buf) * 8))
            buf[bit // 8] ^= 1 << (bit % 8)
            data = bytes(buf)
            c.corrupted += 1
        self._push(due, seq, data, now_us, tag)
        if m.duplicate_prob > 0 and self.rng.random() < m.duplicate_prob:
            c.duplicated += 1
            self._push(due, seq, data, now_us, tag)

    def _push(self, due_us: int, seq: int, data: bytes, sent_us: int, tag) -> None:
        cost = len(data) + PACKET_OVERHEAD_BYTES
        if self._in_flight_bytes + cost > self.model.max_in_flight_bytes:
            self.counters.in_flight_drops += 1
            return
        self._in_flight_bytes += cost
        heapq.heappush(self._heap, (due_us, self._order, seq, data, sent_us, tag))
        self._order += 1

    def _lose_bursty(self) -> bool:
        """Gilbert-Elliott: the state flips first, then the packet is lost at its rate."""
        m = self.model
        flip = m.ge_bad_to_good if self._bad else m.ge_good_to_bad
        if self.rng.random() < flip:
            self._bad = not self._bad
        return self.rng.random() < (m.ge_loss_bad if self._bad else m.ge_loss_good)

    def _jitter(self) -> float:
        m = self.model
        if m.jitter_s == 0:
            return 0.0
        if m.jitter == "normal":  # the same draw as normal(0, jitter_s), at two thirds of its cost
            fresh = m.jitter_s * self.rng.standard_normal()
        elif m.jitter == "uniform":
            fresh = self.rng.uniform(-m.jitter_s, m.jitter_s)
        else:  # Pareto: heavy right tail, scale jitter_s (netem's "pareto" is similar in spirit)
            fresh = m.jitter_s * self.rng.pareto(m.pareto_shape)
        c = m.jitter_correlation
        # uncorrelated, 0 * last + 1 * fresh is fresh (but for a zero's sign, which the delay's
        # rounding to microseconds drops), without the arithmetic
        j = fresh if c == 0 else c * self._last_jitter_s + (1.0 - c) * fresh
        self._last_jitter_s = j
        return max(j, -m.delay_s)  # never before it was sent

    # ------------------------------------------------------------ out

    def due(self, now_us: int) -> list[tuple]:
        """(tag, data) of the packets whose delivery time has come, in delivery order."""
        out = []
        heap = self._heap
        if not heap or heap[0][0] > now_us:
            return out
        c, latencies, newest = self.counters, self.latencies_us, self._max_delivered_seq
        while heap and heap[0][0] <= now_us:
            due, _, seq, data, sent_us, tag = heapq.heappop(heap)
            if seq < newest:
                c.reordered += 1
            elif seq > newest:
                newest = seq
            self._in_flight_bytes -= len(data) + PACKET_OVERHEAD_BYTES
            latencies.append(due - sent_us)
            out.append((tag, data))
        self._max_delivered_seq = newest
        c.delivered += len(out)
        window = self._latency_window
        if window is not None and len(latencies) > 2 * window:  # amortised: trim by halves
            del latencies[:len(latencies) - window]
        return out

    def due_by(self, now_us: int) -> bool:
        """Whether a packet is due at `now_us` (`due` would hand it out)."""
        heap = self._heap
        return bool(heap) and heap[0][0] <= now_us

    @property
    def next_due_us(self) -> int | None:
        """When the next packet is due (None: nothing in flight)."""
        return self._heap[0][0] if self._heap else None

    def earliest_due_us(self, now_us: int, accept) -> int:
        """The earliest sim time after `now_us` at which `due` may hand out a packet whose
        data `accept`s, whatever is submitted after `now_us`: one in flight, or a later one,
        which keeps order and so comes no earlier than the last due so far, nor before its
        least latency after the next microsecond (a model that reorders: the next
        microsecond)."""
        m = self.model
        if m.reorder_prob > 0:
            return now_us + 1
        least_s = {"none": m.delay_s, "pareto": m.delay_s, "uniform": max(0.0, m.delay_s - m.jitter_s)}.get(m.jitter, 0.0)
        later_us = max(self._last_due_us, now_us + int(least_s * 1e6))  # less a microsecond for rounding
        return max(now_us + 1, min([later_us] + [e[0] for e in self._heap if accept(e[3])]))

    @property
    def in_flight(self) -> int:
        return len(self._heap)

    def latency_percentiles_ms(self, qs=(50, 90, 99)) -> dict[str, float]:
        if not self.latencies_us:
            return {}
        a = np.asarray(self.latencies_us, dtype=float) / 1000.0
        return {f"p{q}": float(np.percentile(a, q)) for q in qs}


class EmulatedTransport:
    """Any `Transport` behind a link model, each direction on its own emulator (None: that
    direction passes untouched). `now_us()` is the sim clock; `distance_m()` the distance
    between the ends for range models. Packets due are sent (out) or returned (in) whenever
    the transport is polled, so poll at least once per tick.

    A stream transport (TCP) cuts its input anywhere; `split(peer, data)` regroups it into
    whole packets (MAVLink frames, say) before the inbound emulator, so a packet is lost or
    delayed whole, as on a radio. `offered_in` counts what reached the inbound emulator and
    `released_out` what the outbound one handed to the transport (lock-step accounting).

    `admit_in` caps `offered_in`: a receiver that lags its sender in sim time (a planner
    process the boats have run ahead of) sets it to what the sender had sent by the tick it
    is stepping, so packets that were sent later wait (`arrived_in` counts them too) and
    enter the emulator at the tick they were sent, as in lock-step. None: no cap."""

    def __init__(self, inner, outbound: LinkEmulator | None, inbound: LinkEmulator | None, now_us,
                 distance_m=None, split=None) -> None:
        self.inner = inner
        self.outbound = outbound
        self.inbound = inbound
        self._now_us = now_us
        self._distance_m = distance_m or (lambda: None)
        self._split = split or (lambda peer, data: [data])
        self.offered_in = 0
        self.released_out = 0
        self.admit_in: int | None = None
        self._waiting: deque[tuple[object, bytes]] = deque()  # (peer, packet) past `admit_in`
        self._waiting_packets = 0  # of them, packets (the rest: peers leaving)
        self._inner_idle = idle_test(inner)

    @property
    def arrived_in(self) -> int:
        """Packets that have reached the inbound emulator or wait for `admit_in`."""
        return self.offered_in + self._waiting_packets

    def next_arrival_us(self, now_us: int, accept) -> int | None:
        """The earliest sim time after `now_us` at which `poll` may hand out a packet that
        `accept`s (`LinkEmulator.earliest_due_us`); None for an ideal inbound, which hands
        a packet out the tick it is sent."""
        return None if self.inbound is None else self.inbound.earliest_due_us(now_us, accept)

    @property
    def next_release_us(self) -> int | None:
        """When the outbound emulator next hands a packet to the transport (None: nothing
        in flight): until then this end puts nothing on the wire unless it sends."""
        return self.outbound.next_due_us if self.outbound is not None else None

    def send(self, data: bytes, peer=None) -> None:
        if self.outbound is None:
            self.inner.send(data, peer)
            self.released_out += 1
            return
        now = self._now_us()
        self.outbound.submit(data, now, self._distance_for(self.outbound), tag=peer)
        self._flush(now)

    def _distance_for(self, em: LinkEmulator) -> float | None:
        """The distance between the ends, asked only for a range model (any other ignores
        it, and asking costs a position look-up per packet)."""
        return self._distance_m() if em.ranged else None

    def _flush(self, now: int) -> None:
        if self.outbound is not None:
            for peer, data in self.outbound.due(now):
                self.inner.send(data, peer)
                self.released_out += 1

    def idle(self) -> bool:
        """A poll now would do nothing: the inner transport can tell it has no input, and
        neither emulator has a packet due (so a link may skip the poll, as over an
        in-process transport; an inner transport that cannot tell is never idle)."""
        if not self._inner_idle() or self._waiting:
            return False
        now = self._now_us()
        out, inb = self.outbound, self.inbound
        return not ((out is not None and out.due_by(now)) or (inb is not None and inb.due_by(now)))

    def poll(self):
        now = self._now_us()
        self._flush(now)
        got = self.inner.poll()
        if self.inbound is None:
            return got
        # What arrived joins the packets waiting (split into packets at once, in order), and
        # they enter the emulator up to `admit_in`; a peer's leaving passes once the packets
        # before it have (its splitter state goes at once: packets after it are a new peer's).
        waiting = self._waiting
        for peer, data in got:
            if not data:
                forget = getattr(self._split, "forget", None)
                if forget is not None:
                    forget(peer)
                waiting.append((peer, data))
                continue
            packets = self._split(peer, data)
            self._waiting_packets += len(packets)
            waiting.extend((peer, packet) for packet in packets)
        out = []
        cap = self.admit_in
        distance_m = self._distance_for(self.inbound) if waiting else None  # one position, all of this poll's packets
        while waiting and (cap is None or self.offered_in < cap or not waiting[0][1]):
            peer, packet = waiting.popleft()
            if not packet:  # a peer leaving is not a packet
                out.append((peer, packet))
                continue
            self._waiting_packets -= 1
            self.offered_in += 1
            self.inbound.submit(packet, now, distance_m, tag=peer)
        out.extend(self.inbound.due(now))
        return out

    def peers(self):
        return self.inner.peers()

    def backlog_bytes(self, peer) -> int:
        return self.inner.backlog_bytes(peer)

    def close(self) -> None:
        self.inner.close()
