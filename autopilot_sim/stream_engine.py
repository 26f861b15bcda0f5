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
loop would have sent.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autopilot_sim import telemetry
from autopilot_sim.port import NEVER_US
from bridge.mavlink_batch import batch_layout, encode_rows

if TYPE_CHECKING:
    from autopilot_sim.autopilot import RoverAutopilot
    from autopilot_sim.port import Port



class StreamEngine:
    """Schedules and sends the telemetry of every registered port.

    The schedule is fleet arrays, a row per port and a column per message
    (`telemetry.STREAMED`): `due_us` (the next time each is due), `interval_us` (0: not
    streamed) and `next_any_us` (each row's soonest due time), advanced for all due ports in
    a few array operations per tick."""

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
        sel = np.array(slots)
        t = self.due_us[sel]
        interval = self.interval_us[sel]
        on = interval > 0
        hit = on & (t <= now_us)
        t = np.where(hit, t + interval, t)
        t = np.where(hit & (t <= now_us), now_us + interval, t)  # fell behind: one interval from now
        self.due_us[sel] = t
        self.next_any_us[sel] = np.where(on, t, NEVER_US).min(axis=1)
        by_msg: dict[int, list[tuple[RoverAutopilot, Port]]] = {}
        streamed = telemetry.STREAMED
        for j in np.flatnonzero(hit.any(axis=0)).tolist():
            by_msg[streamed[j]] = [entries[s] for s in sel[hit[:, j]].tolist()]
        out: dict[int, tuple[Port, list[bytes], list[bool]]] = {}
        for msgid in telemetry.STREAMED:
            rows = by_msg.get(msgid)
            if not rows:
                continue
            try:
                built = list(zip(rows, self._frames(msgid, rows, now_us)))
            except Exception:  # find the boat(s) at fault, one by one
                built = []
                for row in rows:
                    try:
                        built.append((row, self._frames(msgid, [row], now_us)[0]))
                    except Exception as exc:
                        on_error(row[0], f"building message {msgid}", exc)
            droppable = msgid != telemetry.M.MAVLINK_MSG_ID_HEARTBEAT  # heartbeats always queue
            for (boat, port), frame in built:
                if frame is None or not boat.transmitting:
                    continue
                entry = out.setdefault(port.slot, (port, [], []))
                entry[1].append(frame)
                entry[2].append(droppable)
        for port, frames, droppable in out.values():
            port.link.send_frames(frames, droppable)

    @staticmethod
    def _frames(msgid: int, rows: list[tuple[RoverAutopilot, Port]], now_us: int) -> list[bytes]:
        boats = [b for b, _ in rows]
        row_builder = telemetry.ROW_BUILDERS.get(msgid)
        if row_builder is not None:
            columns = row_builder(boats, now_us)
            messages = None
        else:
            messages = [telemetry.BUILDERS[msgid](b, now_us) for b in boats]
            if any(m is None for m in messages):  # a builder with nothing to say this time
                keep = [k for k, m in enumerate(messages) if m is not None]
                frames = StreamEngine._frames_of([rows[k] for k in keep], [messages[k] for k in keep], msgid)
                out: list[bytes | None] = [None] * len(rows)
                for k, f in zip(keep, frames):
                    out[k] = f
                return out
            return StreamEngine._frames_of(rows, messages, msgid)
        return StreamEngine._encode(msgid, rows, columns, None)

    @staticmethod
    def _frames_of(rows: list[tuple[RoverAutopilot, Port]], messages: list, msgid: int) -> list[bytes]:
        layout = batch_layout(msgid)
        columns = None if layout is None or not messages else {
            name: np.array([getattr(m, name) for m in messages], dtype=layout.dtype[name])
            for name in layout.field_names}
        return StreamEngine._encode(msgid, rows, columns, messages)

    @staticmethod
    def _encode(msgid: int, rows: list[tuple[RoverAutopilot, Port]], columns: dict | None,
                messages: list | None) -> list[bytes]:
        """Frames of one message for `rows`: unsigned ports in one batch, signed ones each
        through its encoder."""
        frames: list[bytes | None] = [None] * len(rows)
        plain = [k for k, (_, p) in enumerate(rows) if p.encoder.signing is None] if columns is not None else []
        if plain:
            encs = [rows[k][1].encoder for k in plain]
            sel = np.array(plain)
            batch_cols = {n: (v[sel] if isinstance(v, np.ndarray) and v.ndim else v) for n, v in columns.items()}
            seq = np.fromiter((e.seq for e in encs), dtype=np.int64, count=len(encs))
            sysid = np.fromiter((e.sysid for e in encs), dtype=np.int64, count=len(encs))
            compid = np.fromiter((e.compid for e in encs), dtype=np.int64, count=len(encs))
            for k, frame, e in zip(plain, encode_rows(msgid, batch_cols, seq, sysid, compid), encs):
                frames[k] = frame
                e.seq = (e.seq + 1) & 0xFF
        for k, (_, port) in enumerate(rows):
            if frames[k] is None:
                msg = messages[k] if messages is not None else telemetry.message_of_row(msgid, columns, k)
                frames[k] = port.encoder.encode(msg)
        return frames  # type: ignore[return-value]
