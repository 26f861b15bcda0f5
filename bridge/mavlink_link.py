"""A MAVLink link: one transport, a frame parser per peer, and the link's counters.

Several clients can share one link (a planner and a ground station on one TCP port, or many
ground stations on one UDP port): each peer gets its own parser, so a client vanishing
mid-frame leaves nothing half-parsed for the others. Replies go to the peer that asked
(`send(frame, peer)`), telemetry to all (`send(frame)`).
"""

from __future__ import annotations

from dataclasses import dataclass

from bridge.mavlink_codec import Frame, FrameParser, ParserCounters
from bridge.transport import PeerId, Transport, idle_test


@dataclass
class LinkCounters:
    """Frames and bytes in and out, and every kind of rejected input, for one link."""

    frames_in: int = 0
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    garbage_bytes: int = 0
    crc_errors: int = 0
    unknown_ids: int = 0
    bad_flags: int = 0
    bad_lengths: int = 0
    signature_failures: int = 0
    unsigned_rejected: int = 0
    decode_errors: int = 0
    stale_dropped: int = 0
    peers_gone: int = 0


class MavlinkLink:
    """Frames over any `Transport`, parsed per peer, counted."""

    def __init__(self, transport: Transport, name: str = "") -> None:
        self.transport = transport
        self.name = name
        self.counters = LinkCounters()
        self._parsers: dict[PeerId, FrameParser] = {}
        self._retired = ParserCounters()
        self._staged: list[tuple[PeerId, Frame]] = []
        #: A transport that can tell it has nothing (in-process) spares an empty poll its
        #: reads; any other is read at every poll.
        self._idle = idle_test(transport)

    def send(self, frame: bytes, peer: PeerId | None = None, droppable: bool = False) -> None:
        """Send to `peer` (None: every peer). A `droppable` frame (streamed telemetry, which
        the next one supersedes) is dropped for a peer whose output is backed up, and
        counted in `stale_dropped`, so that peer's queue keeps room for heartbeats and
        command replies, and the host does no more work for a client that does not read."""
        transport = self.transport
        if droppable:
            peers = transport.peers() if peer is None else (peer,)
            backed_up = [p for p in peers if transport.backlog_bytes(p) > 0]
            if backed_up:
                self.counters.stale_dropped += len(backed_up)
                for p in peers:
                    if p not in backed_up:
                        self._send(frame, p)
                return
        self._send(frame, peer)

    def _send(self, frame: bytes, peer: PeerId | None) -> None:
        self.transport.send(frame, peer)
        self.counters.frames_out += 1
        self.counters.bytes_out += len(frame)

    def send_frames(self, frames: list[bytes], droppable: list[bool]) -> None:
        """Several frames to every peer as one chunk (one datagram, one write), counted frame
        by frame; a peer whose output is backed up gets only the frames not `droppable`
        (as `send`), the others counted in `stale_dropped`."""
        transport = self.transport
        peers = transport.peers()
        backed_up = [p for p in peers if transport.backlog_bytes(p) > 0]
        if not backed_up:
            self._send_chunk(frames, None)
            return
        kept = [f for f, d in zip(frames, droppable) if not d]
        for p in peers:
            if p in backed_up:
                self.counters.stale_dropped += len(frames) - len(kept)
                if kept:
                    self._send_chunk(kept, p)
            else:
                self._send_chunk(frames, p)

    def _send_chunk(self, frames: list[bytes], peer: PeerId | None) -> None:
        chunk = b"".join(frames)
        self.transport.send(chunk, peer)
        self.counters.frames_out += len(frames)
        self.counters.bytes_out += len(chunk)

    def prefetch(self) -> None:
        """Read and parse what has arrived, keeping the frames for the next `poll` (so a
        lock-step participant can wait for an announced number of frames without
        consuming them early); `counters.frames_in` counts them at once."""
        self._staged.extend(self._read())

    def poll(self) -> list[tuple[PeerId, Frame]]:
        if not self._staged and self._idle():
            return []
        out, self._staged = self._staged, []
        out.extend(self._read())
        return out

    def _read(self) -> list[tuple[PeerId, Frame]]:
        out: list[tuple[PeerId, Frame]] = []
        for peer, data in self.transport.poll():
            if not data:
                gone = self._parsers.pop(peer, None)
                if gone is not None:
                    self._retire(gone)
                self.counters.peers_gone += 1
                continue
            parser = self._parsers.get(peer)
            if parser is None:
                parser = self._parsers[peer] = FrameParser()
            self.counters.bytes_in += len(data)
            frames = parser.feed(data)
            self.counters.frames_in += len(frames)
            out.extend((peer, f) for f in frames)
        return out

    def parser_counters(self) -> ParserCounters:
        """Sum of the bad-input counts of every parser this link has had."""
        total = ParserCounters(**vars(self._retired))
        for p in self._parsers.values():
            for k, v in vars(p.counters).items():
                setattr(total, k, getattr(total, k) + v)
        return total

    def snapshot(self) -> LinkCounters:
        """The link's counters with the parsers' bad-input counts folded in."""
        pc = self.parser_counters()
        c = LinkCounters(**vars(self.counters))
        c.garbage_bytes, c.crc_errors = pc.garbage_bytes, pc.crc_errors
        c.unknown_ids, c.bad_flags = pc.unknown_ids, pc.bad_flags
        c.bad_lengths = pc.bad_lengths
        return c

    def peers(self) -> tuple[PeerId, ...]:
        return self.transport.peers()

    def backlog_bytes(self, peer: PeerId) -> int:
        """Bytes queued for `peer` that its transport has not handed to the OS yet."""
        return self.transport.backlog_bytes(peer)

    def close(self) -> None:
        self.transport.close()

    def _retire(self, parser: FrameParser) -> None:
        for k, v in vars(parser.counters).items():
            setattr(self._retired, k, getattr(self._retired, k) + v)


class FrameSplitter:
    """A byte stream regrouped into whole MAVLink frames (raw bytes), a parser per peer: what
    a link emulator in front of a stream transport treats as packets. Bytes that are no
    frame are left out (and counted by the splitter's parsers)."""

    def __init__(self) -> None:
        self._parsers: dict[PeerId, FrameParser] = {}

    def __call__(self, peer: PeerId, data: bytes) -> list[bytes]:
        parser = self._parsers.get(peer)
        if parser is None:
            parser = self._parsers[peer] = FrameParser()
        return [f.raw for f in parser.feed(data)]

    def forget(self, peer: PeerId) -> None:
        """The peer left: its half-read frame goes with it."""
        self._parsers.pop(peer, None)
