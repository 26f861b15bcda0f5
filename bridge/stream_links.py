"""Emulated radio links under the data plane, applied where a sample is received.

A receiver (a boat's planner, or the station) hears every other boat over its own link: one
`LinkEmulator` per (subscription, sender), with the model `DataplaneLinkConfig` gives that
stream and pair, drawing from the RNG stream `link/<stream>/<sender>-><receiver>` (the
receiver "station" for None) and fed with the distance between the two ends at the time of
sending, for range models. Emulating at the receiver keeps a broadcast honest: one boat's
publication can reach one neighbour and be lost to another.

A sample enters its link when it was sent: neighbour state and shared tracks are stamped
when they are published, so at their stamp; detections are stamped with their scan time and
sent when the scan is ready, so at the tick they are received. A sample stamped at the
current tick (a planner that stepped earlier in this tick) waits for the next tick to enter,
as it would arriving from another process. A receiver's polling order (or process) then
cannot change what its links do. The distance is the one at the time of sending.

A sample the link corrupts fails the radio's frame check at the receiver: it is counted as a
decode error and dropped, as a MAVLink receiver drops a frame with a bad CRC.
"""

from __future__ import annotations

import bisect
import heapq
import struct
from collections.abc import Callable

import numpy as np

from bridge.link_classes import DataplaneLinkConfig
from bridge.linkem import LinkEmulator
from bridge.payload import ENVELOPE
from bridge.rng import RngStreams

#: (sender sysid, receiver sysid or None for the station, at_us) -> distance in metres.
DistanceFn = Callable[[int, int | None, int], float | None]
STAMPED_AT_SEND = ("state", "tracks")
#: A stamp older than this (or newer than now) is not believed: the sample enters at once.
MAX_STAMP_AGE_US = 1_000_000
NO_ENTRY_US = 1 << 62
_UNOPENED = object()  # a sender whose link is not opened yet (None: an ideal link)
#: The envelope's send stamp alone (`bridge.payload.ENVELOPE`'s last field).
_STAMP = struct.Struct("<q")
_STAMP_OFFSET = ENVELOPE.size - _STAMP.size


class RadioPositions:
    """Where every boat's radio was, tick by tick (true positions), and the station: the
    distances of range models. Keeps the last `keep` ticks."""

    def __init__(self, station_ne_m, keep_ticks: int = 256) -> None:
        self.station_ne_m = np.asarray(station_ne_m, dtype=float)
        self.keep_ticks = keep_ticks
        self._times: list[int] = []
        self._positions: list[dict[int, np.ndarray]] = []

    def record(self, now_us: int, sysids, ne_m) -> None:
        if self._times and self._times[-1] == now_us:
            self._times.pop()
            self._positions.pop()
        self._times.append(now_us)
        self._positions.append({int(s): np.asarray(p, dtype=float) for s, p in zip(sysids, ne_m)})
        if len(self._times) > self.keep_ticks:
            del self._times[0], self._positions[0]

    def distance_m(self, a: int | None, b: int | None, at_us: int | None = None) -> float | None:
        """Distance between `a` and `b` (None: the station) as last recorded at or before
        `at_us` (None: the latest; older than every tick kept: the oldest kept); None before
        anything is recorded or for a sysid that is no boat of the fleet (a stranger on the
        key space: no range applies)."""
        if not self._times:
            return None
        k = len(self._times) - 1 if at_us is None else max(0, bisect.bisect_right(self._times, at_us) - 1)
        pos = self._positions[k]
        pa = self.station_ne_m if a is None else pos.get(a)
        pb = self.station_ne_m if b is None else pos.get(b)
        if pa is None or pb is None:
            return None
        return float(np.hypot(*(pa - pb)))


class StreamLinks:
    """What one receiver's data plane needs to emulate its incoming links."""

    def __init__(self, cfg: DataplaneLinkConfig, receiver: int | None, rng: RngStreams, now_us: Callable[[], int],
                 distance_m: DistanceFn) -> None:
        self.cfg = cfg
        self.receiver = receiver
        self.rng = rng
        self.now_us = now_us
        self.distance_m = distance_m
        #: Every emulator opened so far: (stream, sender, receiver, emulator), for accounting.
        self.emulators: list[tuple[str, int, int | None, LinkEmulator]] = []

    def for_stream(self, stream: str) -> StreamReceiver | None:
        """The links of one subscription to `stream` (None: nothing on it is emulated)."""
        if stream not in self.cfg.classes():
            return None
        return StreamReceiver(self, stream)


class StreamReceiver:
    """One subscription's incoming links, an emulator per sender opened on its first sample."""

    def __init__(self, links: StreamLinks, stream: str) -> None:
        self.links = links
        self.stream = stream
        self._stamped = stream in STAMPED_AT_SEND
        self._by_sender: dict[int, LinkEmulator | None] = {}
        self._held: list[tuple[LinkEmulator, int, int, str, bytes]] = []  # sent this tick: (em, sender, sent_us, ...)
        #: (due_us, sender) heap: every link with a sample in flight has an entry no later
        #: than its next delivery, so a tick looks at the links with something due. An
        #: entry is pushed after each delivery, and at a submit only when it brings that
        #: link's next delivery before its latest entry (`_entry_us`); entries left behind
        #: only cost a look.
        self._due: list[tuple[int, int]] = []
        self._entry_us: dict[int, int] = {}

    def _emulator(self, sender: int) -> LinkEmulator | None:
        """Open the link from `sender` (None: ideal) on its first sample."""
        links = self.links
        model = links.cfg.model(self.stream, sender, links.receiver)
        em = None
        if model is not None:
            to = "station" if links.receiver is None else links.receiver
            em = LinkEmulator(model, links.rng.stream(f"link/{self.stream}/{sender}->{to}"))
            links.emulators.append((self.stream, sender, links.receiver, em))
        self._by_sender[sender] = em
        return em

    def offer_many(self, entries: list, now_us: int) -> list:
        """Put the samples received at `now_us` on their links, in order: `entries` are
        (sender sysid, from a boat key, sample) as a subscription admits them. Returns the
        samples to deliver now (an ideal link, or a key that is no boat's)."""
        now_out: list = []
        by_sender, held, stamped = self._by_sender, self._held, self._stamped
        oldest_us = now_us - MAX_STAMP_AGE_US
        for sender, boat, sample in entries:
            em = by_sender.get(sender, _UNOPENED) if boat else None
            if em is _UNOPENED:
                em = self._emulator(sender)
            if em is None:
                now_out.append(sample)
                continue
            payload = sample.payload
            sent_us = now_us
            if stamped and len(payload) >= ENVELOPE.size:
                stamp = _STAMP.unpack_from(payload, _STAMP_OFFSET)[0]
                if stamp == now_us:  # sent this tick: enters at the next
                    held.append((em, sender, stamp, sample.key, payload))
                    continue
                if oldest_us <= stamp < now_us:
                    sent_us = stamp
            self._submit(em, sender, sent_us, sample.key, payload)
        return now_out

    def _submit(self, em: LinkEmulator, sender: int, sent_us: int, key: str, payload: bytes) -> None:
        # only a range model reads the distance: the others skip the position look-up
        distance_m = self.links.distance_m(sender, self.links.receiver, sent_us) if em.ranged else None
        em.submit(payload, sent_us, distance_m, (key, payload))
        due_us = em.next_due_us
        if due_us is not None and due_us < self._entry_us.get(sender, NO_ENTRY_US):
            heapq.heappush(self._due, (due_us, sender))
            self._entry_us[sender] = due_us

    def idle(self, now_us: int) -> bool:
        """Whether `due(now_us)` would do nothing: no sample held for a later tick that may
        enter now, and no link with something due."""
        held, heap = self._held, self._due
        return not (held and held[0][2] < now_us) and not (heap and heap[0][0] <= now_us)

    def due(self, now_us: int) -> list[tuple[str, bytes, bool]]:
        """(key, payload, intact) of the samples whose delivery time has come by `now_us`,
        sender by sender in sysid order (deterministic whatever the arrival order)."""
        if self._held and self._held[0][2] < now_us:
            held, self._held = self._held, []
            for entry in held:
                if entry[2] < now_us:
                    self._submit(*entry)
                else:
                    self._held.append(entry)
        out: list[tuple[str, bytes, bool]] = []
        heap = self._due
        if not heap or heap[0][0] > now_us:  # most ticks: nothing due on any link
            return out
        ready = [heapq.heappop(heap)[1]]
        while heap and heap[0][0] <= now_us:
            ready.append(heapq.heappop(heap)[1])
        if len(ready) > 1:
            ready = sorted(set(ready))
        entry_us, by_sender = self._entry_us, self._by_sender
        for sender in ready:
            em = by_sender[sender]
            out.extend([(key, data, data == sent) for (key, sent), data in em.due(now_us)])
            due_us = em.next_due_us
            if due_us is not None:
                heapq.heappush(heap, (due_us, sender))
                entry_us[sender] = due_us
            else:
                entry_us.pop(sender, None)
        return out
