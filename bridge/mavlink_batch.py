"""MAVLink 2 frames for many senders at once: one message type, a row per frame.

A fleet's telemetry is the same few messages from hundreds of boats each tick, so they are
built as arrays instead of one pymavlink object each:

- payloads: a numpy structured array in the message's wire order (pymavlink's generated
  layout), filled column by column, so each field is cast once for all rows exactly as
  `struct.pack` casts it (float32 rounding, little-endian integers);
- MAVLink 2 trailing-zero truncation per row (at least one payload byte);
- headers with each row's own sequence number, system and component id, and the
  CRC-16/MCRF4XX over header and payload plus the message's CRC_EXTRA, in one compiled pass
  over the rows (`_framed`; `frame_check` is pymavlink's X.25 accumulation).

Rows come out as a list of frame bytes, byte-identical to pymavlink's `pack` of the same
values (tested with hypothesis over messages, ids, sequence numbers and values). Signed frames
go through `MavlinkEncoder` (a SHA-256 per frame either way). Only messages whose fields are
all scalars (no arrays or strings) have a batched layout: `batch_layout` tells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.jit import kernel
from bridge.mavlink_codec import HEADER_LEN_V2, MAGIC_V2, MESSAGE_CLASSES

_STRUCT_TO_NUMPY = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
                    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8"}


@kernel(inline="always")
def x25_accumulate(crc, byte):
    """One byte into a CRC-16/MCRF4XX register (MAVLink's X.25 frame check, as
    `mavcrc.x25crc.accumulate`)."""
    tmp = byte ^ (crc & 0xFF)
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@kernel(inline="always")
def frame_check(buf, start, end, extra):
    """The frame check of buf[start:end] followed by the byte `extra`, from 0xFFFF."""
    crc = 0xFFFF
    for i in range(start, end):
        crc = x25_accumulate(crc, np.int64(buf[i]))
    return x25_accumulate(crc, np.int64(extra))


@dataclass(frozen=True)
class BatchLayout:
    """One message type's wire layout as a numpy dtype (fields in wire order)."""

    msgid: int
    crc_extra: int
    dtype: np.dtype
    field_names: tuple[str, ...]


_LAYOUTS: dict[int, BatchLayout | None] = {}


def batch_layout(msgid: int) -> BatchLayout | None:
    """The batched layout of `msgid`, or None if it has array or string fields."""
    if msgid not in _LAYOUTS:
        cls = MESSAGE_CLASSES[msgid]
        if any(n > 0 for n in cls.array_lengths) or "char" in cls.fieldtypes:
            _LAYOUTS[msgid] = None
        else:
            codes = cls.unpacker.format.lstrip("<")
            fields = [(name, _STRUCT_TO_NUMPY[c]) for name, c in zip(cls.ordered_fieldnames, codes)]
            _LAYOUTS[msgid] = BatchLayout(msgid, cls.crc_extra, np.dtype(fields), tuple(cls.ordered_fieldnames))
    return _LAYOUTS[msgid]


def encode_rows(msgid: int, columns: dict[str, object], seq: np.ndarray, sysid: np.ndarray,
                compid: np.ndarray | int) -> list[bytes]:
    """Unsigned MAVLink 2 frames of message `msgid`, one per row: `columns` maps every field
    name to an array (or a scalar for all rows); `seq`, `sysid`, `compid` per row."""
    return FrameBlock.encode(msgid, columns, seq, sysid, compid).frames()


@dataclass(frozen=True)
class FrameBlock:
    """Frames of one message, a row each: `data` (rows x the longest frame, uint8) holds
    row i's frame in its first `lengths[i]` bytes. Kept as a matrix, the frames of many
    messages can be laid end to end per sender in a few array operations
    (`autopilot_sim.stream_engine`), or cut into frames (`frames`)."""

    data: np.ndarray
    lengths: np.ndarray

    def frames(self) -> list[bytes]:
        """Each row's frame as bytes."""
        blob = self.data.tobytes()
        width = self.data.shape[1]
        return [blob[i * width:i * width + n] for i, n in enumerate(self.lengths.tolist())]

    @staticmethod
    def encode(msgid: int, columns: dict[str, object], seq: np.ndarray, sysid: np.ndarray,
               compid: np.ndarray | int) -> FrameBlock:
        """The unsigned MAVLink 2 frames of `encode_rows`, as a block."""
        layout = batch_layout(msgid)
        if layout is None:
            raise ValueError(f"message {msgid} has array or string fields: no batched layout")
        rows = len(seq)
        payload = np.zeros(rows, dtype=layout.dtype)
        for name in layout.field_names:  # each field cast as struct.pack casts it
            payload[name] = columns[name]
        raw = payload.view(np.uint8).reshape(rows, layout.dtype.itemsize)
        ids = np.empty((3, rows), dtype=np.int64)
        ids[0], ids[1], ids[2] = seq, sysid, compid  # each an array of the rows, or one for all
        data, lengths, bad = _framed(raw, ids, msgid, layout.crc_extra)
        if bad >= 0:
            name = ("seq", "sysid", "compid")[bad // rows]
            raise ValueError(f"message {msgid}, row {bad % rows}: {name} {ids.flat[bad]} is not a byte (0-255)")
        return FrameBlock(data, lengths)


@kernel
def _framed(raw, ids, msgid, crc_extra):
    """Frames of the payload rows `raw` (rows x payload size, uint8, in wire order) with
    each row's sequence number, system and component id (`ids`, 3 x rows): a matrix of rows x
    (header + payload + CRC) holding row i's frame in its first lengths[i] bytes, zeros
    after, and -1 (or the flat index in `ids` of the first id that is no byte, the frames
    then unfinished). Each payload is cut after its last non-zero byte (MAVLink 2's
    truncation, at least one byte kept), and its frame check written after it."""
    rows, size = raw.shape
    data = np.zeros((rows, HEADER_LEN_V2 + size + 2), np.uint8)
    lengths = np.empty(rows, np.int64)
    for which in range(3):
        for r in range(rows):
            if not 0 <= ids[which, r] <= 255:
                return data, lengths, which * rows + r
    seq, sysid, compid = ids[0], ids[1], ids[2]
    for r in range(rows):
        plen = size
        while plen > 1 and raw[r, plen - 1] == 0:
            plen -= 1
        frame = data[r]
        frame[0], frame[1], frame[4], frame[5], frame[6] = MAGIC_V2, plen, seq[r], sysid[r], compid[r]
        frame[7], frame[8], frame[9] = msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16
        frame[HEADER_LEN_V2:HEADER_LEN_V2 + plen] = raw[r, :plen]
        end = HEADER_LEN_V2 + plen
        crc = frame_check(frame, 1, end, crc_extra)
        frame[end], frame[end + 1] = crc & 0xFF, crc >> 8
        lengths[r] = end + 2
    return data, lengths, -1


def decode_rows(frames: list) -> dict[str, np.ndarray]:
    """The fields of checked frames of one batchable message type as columns (row k is
    `frames[k]`), values as `decode` would give them: MAVLink 2's truncated payloads are
    zero-extended, longer ones (a newer dialect's extensions) cut to this layout."""
    layout = batch_layout(frames[0].msgid)
    if layout is None:
        raise ValueError(f"message {frames[0].msgid} has array or string fields: no batched layout")
    size = layout.dtype.itemsize
    parts = []
    for f in frames:
        raw = f.raw
        header = HEADER_LEN_V2 if f.version == 2 else 6
        plen = min(raw[1], size)
        parts.append(raw[header:header + plen])
        if plen < size:
            parts.append(bytes(size - plen))
    payload = np.frombuffer(b"".join(parts), dtype=layout.dtype)
    return {name: payload[name] for name in layout.field_names}
