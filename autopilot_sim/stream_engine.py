"""The fleet's telemetry streams, sent once per tick for every boat at once.

Every port (a boat on one link) has its schedule (from `SRn_*` rates and per-message
intervals), kept here as a row of fleet arrays: an interval and a due time per message, and
the soonest time anything is due on each port, so a tick touches only the ports with
something due and advances all their schedules in a few array operations.
What is due is grouped by message: each message type is built for all its boats in one batch
(`telemetry.ROW_BUILDERS` columns, or the boats' message objects) and encoded as MAVLink 2
frames in one go (`bridge.mavlink_batch`), with each port's own sequence numbers; a signed
port's frames go through its encoder. Each port then sends its tick's frames as one chunk, in
the order the messages are scheduled, so every link carries exactly the stream a per-boat
loop would have sent. When every message of the tick was encoded in one block for all its
ports and no link can back up (in-process links), the chunks are laid end to end in one
buffer by array operations and each port sends a slice of it; a tick of one message on such
links sends each port's frame as it is; otherwise frame by frame (streamed frames are dropped
for a backed-up peer).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autopilot_sim import telemetry
from autopilot_sim.port import NEVER_US
from bridge.jit import kernel
from bridge.mavlink_batch import FrameBlock, batch_layout, encode_rows

if TYPE_CHECKING:
    from autopilot_sim.autopilot import RoverAutopilot
    from autopilot_sim.port import Port


class StreamEngine:
    """Schedules and sends the telemetry of every registered port.

    The schedule is fleet arrays, a row per port and a column per message
    (`telemetry.STREAMED`): `due_us` (the next time each is due), `interval_us` (0: not
    streamed) and `next_any_us` (each row's soonest due time), advanced for all due ports in
    a few array operations per tick."""

    #: From this many ports due in a tick, their chunks are laid end to end in one buffer;
    #: below it numpy's fixed cost per step outweighs joining a few frames per port.
    laid_end_to_end_min_ports = 64

    def __init__(self) -> None:
        self.entries: list[tuple[RoverAutopilot, Port]] = []
        width = len(telemetry.STREAMED)
        self.due_us = np.zeros((0, width), dtype=np.int64)
        self.interval_us = np.zeros((0, width), dtype=np.int64)
        self.next_any_us = np.zeros(0, dtype=np.int64)

    def add(self, boat: RoverAutopilot, port: Port) -> None:
        """Serve `port`'s streams from now on (its schedule then lives here)."""
        slot = len(self.entries)
        self.entries.append((boat, port))
        grow = np.zeros((1, self.due_us.shape[1]), dtype=np.int64)
        self.due_us = np.concatenate([self.due_us, grow])
        self.interval_us = np.concatenate([self.interval_us, grow])
        self.next_any_us = np.append(self.next_any_us, NEVER_US)
        port.attach_schedule(self, slot)
        self.refresh(slot)

    def refresh(self, slot: int) -> None:
        """Row `slot`'s schedule was rewritten (`Port.set_intervals`)."""
        self.next_any_us[slot] = self.entries[slot][1].next_any_us()

    def remove_link(self, link) -> None:
        """A closed link's ports send nothing more."""
        for slot, (_, port) in enumerate(self.entries):
            if port.link is link and port.slot == slot:
                port.detach_schedule()
                self.interval_us[slot] = 0
                self.next_any_us[slot] = NEVER_US

    def send_due(self, now_us: int, on_error: Callable[[RoverAutopilot, str, Exception], None]) -> None:
        """Send every streamed message due at `now_us` on every port. A boat whose message
        cannot be built is left out of the batch and reported to `on_error(boat, doing, exc)`
        (the host stops that boat alone); the others' frames go out. A port of a boat that
        is not transmitting stays due, and sends once it is again."""
        due = np.flatnonzero(self.next_any_us <= now_us)
        if not due.size:
            return
        entries = self.entries
        slots = []
        for slot in due.tolist():
            boat = entries[slot][0]
            if boat.transmitting:
                boat.now_us = now_us
                slots.append(slot)
        if not slots:
            return
        hit = _advance(self.due_us, self.interval_us, self.next_any_us, np.array(slots), now_us)
        rows_all = [entries[s] for s in slots]
        links = [port.link for _, port in rows_all]
        laid = len(slots) >= self.laid_end_to_end_min_ports and all(link.never_backed_up for link in links)
        tick = _TickSeq([port for _, port in rows_all], laid)
        built: list[tuple[int, np.ndarray, FrameBlock | list[bytes | None]]] = []  # (msgid, positions, frames)
        streamed = telemetry.STREAMED
        #: Ports of boats stopped this tick (a message they could not build), by position: the
        #: index in `built` of that message. Its frames from then on stay home; those built
        #: before it go out.
        stopped_at: dict[int, int] = {}
        for j in np.flatnonzero(hit.any(axis=0)).tolist():
            msgid = streamed[j]
            pos = np.flatnonzero(hit[:, j])
            rows = [rows_all[k] for k in pos.tolist()]
            try:
                built.append((msgid, pos, self._frames(msgid, rows, pos, tick, now_us)))
            except Exception:  # find the boat(s) at fault, one by one
                frames: list[bytes | None] = [None] * len(rows)
                for i, (k, row) in enumerate(zip(pos.tolist(), rows)):
                    try:
                        frames[i] = _listed(self._frames(msgid, [row], pos[pos == k], tick, now_us))[0]
                    except Exception as exc:
                        mine = [m for m, (b, _) in enumerate(rows_all) if b is row[0]]
                        tick.settle(mine)  # what the boat sends while it is stopped follows on
                        on_error(row[0], f"building message {msgid}", exc)
                        tick.resume(mine)
                        for m in mine:
                            stopped_at.setdefault(m, len(built))
                built.append((msgid, pos, frames))
        tick.settle(range(len(slots)))
        if laid and not stopped_at and all(isinstance(f, FrameBlock) for _, _, f in built):
            _send_laid_end_to_end(links, built)
            return
        if len(built) == 1 and not stopped_at and all(link.never_backed_up for link in links):
            _send_each(links, built[0])
            return
        chunks: list[tuple[list[bytes], list[bool]] | None] = [None] * len(slots)
        order: list[int] = []  # positions in the order their first frame came (the send order)
        for at, (msgid, pos, frames) in enumerate(built):
            droppable = msgid != telemetry.M.MAVLINK_MSG_ID_HEARTBEAT  # heartbeats always queue
            for k, frame in zip(pos.tolist(), _listed(frames)):
                if frame is None or stopped_at.get(k, at + 1) <= at:
                    continue
                chunk = chunks[k]
                if chunk is None:
                    chunk = chunks[k] = ([], [])
                    order.append(k)
                chunk[0].append(frame)
                chunk[1].append(droppable)
        for k in order:
            frames, droppable = chunks[k]
            links[k].send_frames(frames, droppable)

    @staticmethod
    def _frames(msgid: int, rows: list[tuple[RoverAutopilot, Port]], pos: np.ndarray, tick: _TickSeq,
                now_us: int) -> FrameBlock | list[bytes | None]:
        """Frames of one message for `rows` (the tick's due ports at `pos`): a block when
        they are all built and encoded in one batch, else a list, None where a builder has
        nothing to say this time."""
        boats = [b for b, _ in rows]
        row_builder = telemetry.ROW_BUILDERS.get(msgid)
        if row_builder is not None:
            return StreamEngine._encode(msgid, pos, tick, row_builder(boats, now_us), None)
        messages = [telemetry.BUILDERS[msgid](b, now_us) for b in boats]
        if all(m is not None for m in messages):
            return StreamEngine._frames_of(msgid, pos, tick, messages)
        keep = [k for k, m in enumerate(messages) if m is not None]
        frames = _listed(StreamEngine._frames_of(msgid, pos[keep], tick, [messages[k] for k in keep]))
        out: list[bytes | None] = [None] * len(rows)
        for k, f in zip(keep, frames):
            out[k] = f
        return out

    @staticmethod
    def _frames_of(msgid: int, pos: np.ndarray, tick: _TickSeq, messages: list) -> FrameBlock | list[bytes]:
        layout = batch_layout(msgid)
        columns = None if layout is None or not messages else {
            name: np.array([getattr(m, name) for m in messages], dtype=layout.dtype[name])
            for name in layout.field_names}
        return StreamEngine._encode(msgid, pos, tick, columns, messages)

    @staticmethod
    def _encode(msgid: int, pos: np.ndarray, tick: _TickSeq, columns: dict | None,
                messages: list | None) -> FrameBlock | list[bytes]:
        """Frames of one message for the due ports at `pos`, each with its next sequence
        number: unsigned ports in one batch (all of them: a block when the tick is laid end to
        end, else its frames), signed ones (and messages with no batched layout) each through
        its encoder."""
        seq = tick.seq(pos)
        signed = tick.signed[pos]
        if columns is not None and not signed.any():
            block = FrameBlock.encode(msgid, columns, seq, tick.sysid[pos], tick.compid[pos])
            tick.sent[pos] += 1
            return block if tick.blocks else block.frames()
        frames: list[bytes | None] = [None] * len(pos)
        if columns is not None:
            plain = np.flatnonzero(~signed)
            if plain.size:
                at = pos[plain]
                batch_cols = {n: (v[plain] if isinstance(v, np.ndarray) and v.ndim else v) for n, v in columns.items()}
                for k, frame in zip(plain.tolist(), encode_rows(msgid, batch_cols, seq[plain], tick.sysid[at],
                                                                tick.compid[at])):
                    frames[k] = frame
        for k, frame in enumerate(frames):
            if frame is None:
                enc = tick.encoders[int(pos[k])]
                enc.seq = int(seq[k])
                msg = messages[k] if messages is not None else telemetry.message_of_row(msgid, columns, k)
                frames[k] = enc.encode(msg)
        tick.sent[pos] += 1
        return frames  # type: ignore[return-value]


@kernel
def _advance(due_us, interval_us, next_any_us, slots, now_us):
    """The schedules of rows `slots` at `now_us`, in place: each message due (streamed, its
    time come) moves one interval on, or to one interval from now if that still leaves it
    behind, and each row's soonest due time follows. Returns which messages were due
    (len(slots) x messages)."""
    width = due_us.shape[1]
    hit = np.zeros((len(slots), width), np.bool_)
    for k in range(len(slots)):
        s = slots[k]
        soonest = NEVER_US
        for j in range(width):
            interval = interval_us[s, j]
            if interval <= 0:
                continue
            t = due_us[s, j]
            if t <= now_us:
                hit[k, j] = True
                t += interval
                if t <= now_us:  # fell behind: one interval from now
                    t = now_us + interval
                due_us[s, j] = t
            soonest = min(soonest, t)
        next_any_us[s] = soonest
    return hit


def _listed(frames: FrameBlock | list[bytes | None]) -> list[bytes | None]:
    """One message's frames as a list, a block's cut into bytes."""
    return frames.frames() if isinstance(frames, FrameBlock) else frames


def _send_each(links: list, built: tuple[int, np.ndarray, FrameBlock | list[bytes | None]]) -> None:
    """A tick of one message (the position streams' ticks) on links that never back up: each
    due port's frame is its chunk, sent as it is, in port order as the frame-by-frame
    assembly sends them; nothing is marked droppable, as such a link drops nothing."""
    _, pos, frames = built
    for k, frame in zip(pos.tolist(), _listed(frames)):
        if frame is not None:
            links[k].send_joined(frame, 1)


def _send_laid_end_to_end(links: list, built: list[tuple[int, np.ndarray, FrameBlock]]) -> None:
    """Each due port's frames of the tick, message after message, as one chunk on its link:
    every block's rows laid end to end per port in one buffer (a few array operations per
    message), each port's chunk a slice of it. Ports send in the order their first frame
    came, as the frame-by-frame assembly does. Only for links that never back up, where
    no frame is ever dropped."""
    n = len(links)
    total = np.zeros(n, dtype=np.int64)
    count = np.zeros(n, dtype=np.int64)
    first = np.full(n, len(built), dtype=np.int64)
    for j in range(len(built) - 1, -1, -1):
        _, pos, block = built[j]
        total[pos] += block.lengths
        count[pos] += 1
        first[pos] = j
    start = np.cumsum(total) - total
    out = np.empty(int(total.sum()), dtype=np.uint8)
    cursor = start.copy()
    for _, pos, block in built:
        width = np.arange(block.data.shape[1])
        inside = width < block.lengths[:, None]
        out[(cursor[pos][:, None] + width)[inside]] = block.data[inside]
        cursor[pos] += block.lengths
    blob = out.tobytes()
    sending = np.flatnonzero(count)
    sending = sending[np.argsort(first[sending], kind="stable")]
    for k, a, b, c in zip(sending.tolist(), start[sending].tolist(), cursor[sending].tolist(), count[sending].tolist()):
        links[k].send_joined(blob[a:b], c)


class _TickSeq:
    """The encoders of one tick's due ports: the sequence number each had at the tick's
    start and how many frames it has sent since (its next is their sum, mod 256), with
    their ids and signing, read once a tick instead of once a message. `settle` writes the
    sequence numbers back (at the tick's end, or before a stopped boat sends its report);
    `resume` reads them again after."""

    def __init__(self, ports: list[Port], blocks: bool) -> None:
        #: Whether messages encoded in one batch come as a `FrameBlock` (to be laid end to end).
        self.blocks = blocks
        encs = [p.encoder for p in ports]
        n = len(encs)
        self.encoders = encs
        self.seq0 = np.fromiter((e.seq for e in encs), dtype=np.int64, count=n)
        self.sent = np.zeros(n, dtype=np.int64)
        self.sysid = np.fromiter((e.sysid for e in encs), dtype=np.int64, count=n)
        self.compid = np.fromiter((e.compid for e in encs), dtype=np.int64, count=n)
        self.signed = np.fromiter((e.signing is not None for e in encs), dtype=bool, count=n)

    def seq(self, pos: np.ndarray) -> np.ndarray:
        return (self.seq0[pos] + self.sent[pos]) & 0xFF

    def settle(self, positions) -> None:
        nxt = ((self.seq0 + self.sent) & 0xFF).tolist()
        for k in positions:
            self.encoders[k].seq = nxt[k]

    def resume(self, positions) -> None:
        for k in positions:
            self.seq0[k] = self.encoders[k].seq - self.sent[k]
