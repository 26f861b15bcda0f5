"""Emulated radio links under the data plane, applied where a sample is received.

A receiver (a boat's planner, or the station) hears every other boat over its own link: one
`LinkEmulator` per (subscription, sender), with the model `DataplaneLinkConfig` gives that
stream and pair, drawing from the RNG stream `link/<stream>/<sender>-><receiver>` (the
receiver "station" for None) and fed with the distance between the two ends at the time of
sending, for range models. Emulating at the receiver keeps a broadcast honest: one boat's
publication can reach one neighbour and be lost to another.

A sample the link corrupts fails the radio's frame check at the receiver: it is counted as a
decode error and dropped, as a MAVLink receiver drops a frame with a bad CRC.
"""

from __future__ import annotations

from collections.abc import Callable

from bridge.link_classes import DataplaneLinkConfig
from bridge.linkem import LinkEmulator
from bridge.rng import RngStreams

#: (sender sysid, receiver sysid or None for the station) -> distance in metres, or None.
DistanceFn = Callable[[int, int | None], float | None]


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
        if stream == "truth":
            return None
        return StreamReceiver(self, stream)


class StreamReceiver:
    """One subscription's incoming links, an emulator per sender opened on its first sample."""

    def __init__(self, links: StreamLinks, stream: str) -> None:
        self.links = links
        self.stream = stream
        self._by_sender: dict[int, LinkEmulator | None] = {}
        self._active: list[LinkEmulator] = []  # the emulated senders' links, in sysid order

    def _emulator(self, sender: int) -> LinkEmulator | None:
        if sender not in self._by_sender:
            links = self.links
            model = links.cfg.model(self.stream, sender, links.receiver)
            em = None
            if model is not None:
                to = "station" if links.receiver is None else links.receiver
                em = LinkEmulator(model, links.rng.stream(f"link/{self.stream}/{sender}->{to}"))
                links.emulators.append((self.stream, sender, links.receiver, em))
            self._by_sender[sender] = em
            self._active = [e for _, e in sorted(self._by_sender.items()) if e is not None]
        return self._by_sender[sender]

    def offer(self, sender: int, key: str, payload: bytes) -> bool:
        """Put a received sample on its link; False if the link is ideal (deliver it now)."""
        em = self._emulator(sender)
        if em is None:
            return False
        now = self.links.now_us()
        em.submit(payload, now, self.links.distance_m(sender, self.links.receiver), tag=(key, payload))
        return True

    def due(self) -> list[tuple[str, bytes, bool]]:
        """(key, payload, intact) of the samples whose delivery time has come, sender by
        sender in sysid order (deterministic whatever the arrival order)."""
        now = self.links.now_us()
        out = []
        for em in self._active:
            if em.next_due_us is not None and em.next_due_us <= now:
                out.extend((key, data, data == sent) for (key, sent), data in em.due(now))
        return out
