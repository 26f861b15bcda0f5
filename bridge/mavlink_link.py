"""A MAVLink link: one transport, a frame parser per peer, and the link's counters.

Several clients can share one link (a planner and a ground station on one TCP port, or many
ground stations on one UDP port): each peer gets its own parser, so a client vanishing
mid-frame leaves nothing half-parsed for the others. Replies go to the peer that asked
(`send(frame, peer)`), telemetry to all (`send(frame)`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.frame_table import FrameTable
from bridge.mavlink_batch import decode_rows
from bridge.mavlink_codec import Frame, FrameParser, ParserCounters
from bridge.transport import PeerId, Transport, idle_test

#: From this many chunks in one `read_links`, they are split in one `FrameTable`; below it a
#: parser per link is cheaper (numpy's fixed cost per step outweighs its Python per frame).
TABLE_MIN_CHUNKS = 64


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
        #: How many frames `poll` may hand out in all (None: every one): a lock-step reader
        #: behind its peer in sim time takes what the peer had sent by the tick it steps,
        #: and later frames stay staged for a later poll.
        self.admit_frames: int | None = None
        self._handed_out = 0
        #: A transport that can tell it has nothing (in-process) spares an empty poll its
        #: reads; any other is read at every poll.
        self._idle = idle_test(transport)
        #: A transport whose output never backs up (in-process) spares each send its checks.
        self.never_backed_up: bool = getattr(transport, "NEVER_BACKED_UP", False)

    def send(self, frame: bytes, peer: PeerId | None = None, droppable: bool = False) -> None:
        """Send to `peer` (None: every peer). A `droppable` frame (streamed telemetry, which
        the next one supersedes) is dropped for a peer whose output is backed up, and
        counted in `stale_dropped`, so that peer's queue keeps room for heartbeats and
        command replies, and the host does no more work for a client that does not read."""
        transport = self.transport
        if droppable and not self.never_backed_up:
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
        if self.never_backed_up:
            self._send_chunk(frames, None)
            return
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

    def send_joined(self, chunk: bytes, frames: int) -> None:
        """A chunk of `frames` whole frames to every peer, on a link that never backs up
        (`never_backed_up`), counted as `send_frames` counts them."""
        self.transport.send(chunk, None)
        self.counters.frames_out += frames
        self.counters.bytes_out += len(chunk)

    def _send_chunk(self, frames: list[bytes], peer: PeerId | None) -> None:
        chunk = b"".join(frames)
        self.transport.send(chunk, peer)
        self.counters.frames_out += len(frames)
        self.counters.bytes_out += len(chunk)

    @property
    def staged(self) -> bool:
        """Whether frames read ahead (`prefetch`) wait for the next `poll`."""
        return bool(self._staged)

    def prefetch(self) -> None:
        """Read and parse what has arrived, keeping the frames for the next `poll` (so a
        lock-step participant can wait for an announced number of frames without
        consuming them early); `counters.frames_in` counts them at once."""
        self._staged.extend(self._read())

    def poll(self) -> list[tuple[PeerId, Frame]]:
        # The transport is read only when it may hold something: a lock-step reader behind
        # its peer holds staged frames at most polls, and a read of nothing still costs a
        # look at the socket.
        idle = self._idle()
        if idle and not self._staged:
            return []
        out, self._staged = self._staged, []
        if not idle:
            out.extend(self._read())
        cap = self.admit_frames
        if cap is not None and self._handed_out + len(out) > cap:
            keep = max(0, cap - self._handed_out)
            out, self._staged = out[:keep], out[keep:]
        self._handed_out += len(out)
        return out

    def _read(self, chunks: list[tuple[PeerId, bytes]] | None = None) -> list[tuple[PeerId, Frame]]:
        """Parse `chunks` (by default what the transport has now), peer by peer."""
        out: list[tuple[PeerId, Frame]] = []
        for peer, data in self.transport.poll() if chunks is None else chunks:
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


class LinkReads:
    """What `read_links` read: each link's frames in arrival order (`frames`). Those of the
    chunks split in one `FrameTable` stay columns there until asked for: `table_rows` are
    every such frame, link by link, for readers that decode them in batches."""

    def __init__(self, table: FrameTable | None, rows: list[slice | None], peers: list[PeerId],
                 parsed: list[list[tuple[PeerId, Frame]]], table_rows: np.ndarray) -> None:
        self.table = table
        self._rows = rows
        self._peers = peers  # per table chunk
        self._parsed = parsed
        self.table_rows = table_rows
        self._built: list[tuple[PeerId, Frame]] | None = None
        self._counts: list[int] | None = None

    def frames(self, k: int) -> list[tuple[PeerId, Frame]]:
        """Link `k`'s frames, as its `poll` would have returned them (the table's built
        once for every link, at the first ask)."""
        rows = self._rows[k]
        if rows is None:
            return self._parsed[k]
        if self._built is None:
            table, peers = self.table, self._peers
            self._built = list(zip([peers[c] for c in table.chunk.tolist()], table.frames(slice(None))))
        return self._built[rows]

    def counts(self) -> list[int]:
        """How many frames each link brought (counted at the first ask)."""
        if self._counts is None:
            self._counts = [len(self._parsed[k]) if r is None else r.stop - r.start for k, r in enumerate(self._rows)]
        return self._counts

    def only(self, msgid: int) -> list[bool]:
        """Per link: it brought frames, every one of them `msgid`."""
        if self.table is not None:
            hits = np.concatenate([[0], np.cumsum(self.table.msgid == msgid)]).tolist()
        out = []
        for k, rows in enumerate(self._rows):
            if rows is None:
                frames = self._parsed[k]
                out.append(bool(frames) and all(f.msgid == msgid for _, f in frames))
            else:
                out.append(rows.stop > rows.start and hits[rows.stop] - hits[rows.start] == rows.stop - rows.start)
        return out

    def columns(self, links: list[int]) -> dict[str, np.ndarray]:
        """The fields of the frames of `links` (in that order, each link's in arrival
        order; at least one frame), all of one message with a batched layout, as columns:
        straight from the table when it holds them all, else `decode_rows` of their
        frames."""
        if all(self._rows[k] is not None for k in links):
            starts = np.array([self._rows[k].start for k in links], dtype=np.intp)
            sizes = np.array([self._rows[k].stop - self._rows[k].start for k in links], dtype=np.intp)
            ends = np.cumsum(sizes)
            rows = np.repeat(starts - (ends - sizes), sizes) + np.arange(int(ends[-1]) if len(ends) else 0)
            return self.table.columns(rows)
        return decode_rows([f for k in links for _, f in self.frames(k)])

    def parsed(self, k: int) -> list[tuple[PeerId, Frame]]:
        """Link `k`'s frames that are not in `table_rows` (all of them for a link its parsers
        read)."""
        return self._parsed[k] if self._rows[k] is None else []


_NO_ROWS = np.zeros(0, dtype=np.intp)


def read_links(links: list, min_chunks: int = TABLE_MIN_CHUNKS) -> LinkReads:
    """`poll` of every link of `links` at once, with the same frames and counts. When there
    are `min_chunks` links or more and they bring that many chunks, they are split in one
    `FrameTable`, and a link whose chunks are all whole there and whose parsers hold
    nothing takes its frames from it; any other link (a chunk the table cannot take whole,
    a parser holding the start of a frame, staged frames, a peer gone) is read by its
    parsers, as `poll` reads it. Links that are not a `MavlinkLink` (a recording wrapper),
    and links with an admission cap (`admit_frames`), are polled."""
    if len(links) < min_chunks:  # too few to fill a table: each link polled, at no extra cost
        return LinkReads(None, [None] * len(links), [], [link.poll() for link in links], _NO_ROWS)
    polled: list[list[tuple[PeerId, bytes]] | None] = []
    for link in links:
        if type(link) is not MavlinkLink or link._staged or link.admit_frames is not None:
            polled.append(None)
        else:
            polled.append([] if link._idle() else link.transport.poll())
    n_chunks = sum(len(p) for p in polled if p)
    parsed: list[list[tuple[PeerId, Frame]]] = [[] for _ in links]
    rows: list[slice | None] = [None] * len(links)
    if n_chunks < min_chunks:
        for k, (link, chunks) in enumerate(zip(links, polled)):
            parsed[k] = link.poll() if chunks is None else link._read(chunks) if chunks else []
        return LinkReads(None, rows, [], parsed, _NO_ROWS)
    data: list[bytes] = []
    peers: list[PeerId] = []
    for chunks in polled:
        if chunks:
            for p, d in chunks:
                peers.append(p)
                data.append(d)
    table = FrameTable(data)
    bounds = np.searchsorted(table.chunk, np.arange(len(data) + 1)).tolist()
    whole = table.whole.tolist()
    from_table = [False] * len(data)
    c1 = 0
    for k, (link, chunks) in enumerate(zip(links, polled)):
        if not chunks:
            if chunks is None:
                parsed[k] = link.poll()
            continue
        c0, c1 = c1, c1 + len(chunks)
        parsers = link._parsers
        ok = True
        for c in range(c0, c1):  # plain loops: cheaper here than all()/any() over generators
            parser = parsers.get(peers[c])
            if not whole[c] or (parser is not None and parser.buffered_bytes):
                ok = False
                break
        if not ok:
            parsed[k] = link._read(chunks)  # not all whole, or a parser holds the start of a frame
            continue
        rows[k] = slice(bounds[c0], bounds[c1])
        counters = link.counters
        for c in range(c0, c1):
            parser = parsers.get(peers[c])
            if parser is None:
                parser = parsers[peers[c]] = FrameParser()
            size, count = len(data[c]), bounds[c + 1] - bounds[c]
            parser.counters.bytes += size
            parser.counters.frames += count
            counters.bytes_in += size
            counters.frames_in += count
            from_table[c] = True
    table_rows = np.flatnonzero(np.array(from_table, dtype=bool)[table.chunk])
    return LinkReads(table, rows, peers, parsed, table_rows)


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
