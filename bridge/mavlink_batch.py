"""MAVLink 2 frames for many senders at once: one message type, a row per frame.

A fleet's telemetry is the same few messages from hundreds of boats each tick, so they are
built as arrays instead of one pymavlink object each:

- payloads: a numpy structured array in the message's wire order (pymavlink's generated
  layout), filled column by column, so each field is cast once for all rows exactly as
  `struct.pack` casts it (float32 rounding, little-endian integers);
- MAVLink 2 trailing-zero truncation per row (at least one payload byte);
- headers with each row's own sequence number, system and component id;
- CRC-16/MCRF4XX over header and payload plus the message's CRC_EXTRA: vectorised over the
  rows (`crc_x25_rows`, a byte-pair table: two bytes per numpy step, rows of any lengths at
  once) for big batches, one C call per row below `VECTOR_CRC_MIN_ROWS`, where numpy's fixed
  cost per step dominates.

Rows come out as a list of frame bytes, byte-identical to pymavlink's `pack` of the same
values (tested with hypothesis over messages, ids, sequence numbers and values). Signed frames
go through `MavlinkEncoder` (a SHA-256 per frame either way). Only messages whose fields are
all scalars (no arrays or strings) have a batched layout: `batch_layout` tells.
"""

from __future__ import annotations

from dataclasses import dataclass

import fastcrc
import numpy as np

from bridge.mavlink_codec import HEADER_LEN_V2, MAGIC_V2, MESSAGE_CLASSES

_STRUCT_TO_NUMPY = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
                    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8"}


def _byte_table() -> np.ndarray:
    """CRC-16/MCRF4XX (reflected 0x1021, i.e. 0x8408) of each byte from a zero register."""
    table = np.zeros(256, dtype=np.uint32)
    for b in range(256):
        crc = b
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[b] = crc
    return table


_T1 = _byte_table()
_crc16 = fastcrc.crc16.mcrf4xx
#: From this many rows of one message the numpy CRC beats a C CRC call per row (fastcrc,
#: pymavlink's own CRC library): a numpy step per byte pair costs a few microseconds whatever
#: the rows, so it pays only for hundreds of them (about 500 measured on this 2-core machine,
#: where fastcrc takes 21 us for 20 rows).
VECTOR_CRC_MIN_ROWS = 512
# Two bytes at once: for a 16-bit register, crc' = T2[crc ^ (b0 | b1 << 8)].
_w = np.arange(65536, dtype=np.uint32)
_step = (_w >> 8) ^ _T1[_w & 0xFF]
_T2 = ((_step >> 8) ^ _T1[_step & 0xFF]).astype(np.uint32)
del _w, _step


def crc_x25_rows(data: np.ndarray, lengths: np.ndarray, extra: int | np.ndarray) -> np.ndarray:
    """CRC-16/MCRF4XX of `data[i, :lengths[i]]` followed by the byte `extra` (one for all
    rows, or one per row), for every row of `data` (uint8, rows x width); the MAVLink frame
    check. Rows are taken longest first, so each numpy step (a byte pair) runs over the rows
    still going: rows of any mix of lengths in one pass."""
    rows = data.shape[0]
    out = np.empty(rows, dtype=np.uint16)
    if not rows:
        return out
    n = np.asarray(lengths, dtype=np.int64) + 1  # with the extra byte
    order = np.argsort(-n, kind="stable")
    n = n[order]
    width = int(n[0])
    block = np.zeros((rows, width), dtype=np.uint32)
    block[:, :min(width, data.shape[1])] = data[order, :width]
    block[np.arange(rows), n - 1] = np.broadcast_to(extra, (rows,))[order]
    crc = np.full(rows, 0xFFFF, dtype=np.uint32)
    pairs = n // 2
    going = np.searchsorted(-pairs, -np.arange(int(pairs[0])), side="left")  # rows with more than k pairs
    for k, m in enumerate(going.tolist()):
        crc[:m] = _T2[crc[:m] ^ (block[:m, 2 * k] | (block[:m, 2 * k + 1] << 8))]
    odd = np.flatnonzero(n % 2 == 1)
    crc[odd] = (crc[odd] >> 8) ^ _T1[(crc[odd] ^ block[odd, n[odd] - 1]) & 0xFF]
    out[order] = crc
    return out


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
    frame, ends, extra = _unchecked(msgid, columns, seq, sysid, compid)
    if len(ends) >= VECTOR_CRC_MIN_ROWS:
        return FrameBlock(_checked(frame, ends, extra), ends + 2).frames()
    width = frame.shape[1]  # few rows: each frame cut and its CRC appended, no array steps
    blob = memoryview(frame.tobytes())
    return [blob[i * width:i * width + e].tobytes() + crc.to_bytes(2, "little")
            for i, (e, crc) in enumerate(zip(ends.tolist(), _row_crcs(blob, width, ends, extra)))]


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
        frame, ends, extra = _unchecked(msgid, columns, seq, sysid, compid)
        return FrameBlock(_checked(frame, ends, extra), ends + 2)


def _unchecked(msgid: int, columns: dict[str, object], seq: np.ndarray, sysid: np.ndarray,
               compid: np.ndarray | int) -> tuple[np.ndarray, np.ndarray, int]:
    """The frames of `encode_rows` without their CRC, a row each (a row as wide as the
    longest frame), each row's end of payload, and the message's CRC_EXTRA."""
    layout = batch_layout(msgid)
    if layout is None:
        raise ValueError(f"message {msgid} has array or string fields: no batched layout")
    rows = len(seq)
    payload = np.zeros(rows, dtype=layout.dtype)
    for name in layout.field_names:
        payload[name] = columns[name]
    raw = payload.view(np.uint8).reshape(rows, layout.dtype.itemsize)
    nonzero = raw != 0
    last = layout.dtype.itemsize - np.argmax(nonzero[:, ::-1], axis=1)
    plen = np.where(nonzero.any(axis=1), last, 1).astype(np.intp)
    frame = np.zeros((rows, HEADER_LEN_V2 + layout.dtype.itemsize + 2), dtype=np.uint8)
    frame[:, 0] = MAGIC_V2
    frame[:, 1] = plen
    frame[:, 4] = seq
    frame[:, 5] = sysid
    frame[:, 6] = compid
    frame[:, 7] = msgid & 0xFF
    frame[:, 8] = (msgid >> 8) & 0xFF
    frame[:, 9] = msgid >> 16
    frame[:, HEADER_LEN_V2:HEADER_LEN_V2 + layout.dtype.itemsize] = raw
    return frame, HEADER_LEN_V2 + plen, layout.crc_extra


def _checked(frame: np.ndarray, ends: np.ndarray, extra: int) -> np.ndarray:
    """`frame` (from `_unchecked`) with each row's CRC written after its payload: vectorised
    for `VECTOR_CRC_MIN_ROWS` rows and more, one C call a row below."""
    rows, width = frame.shape
    if rows >= VECTOR_CRC_MIN_ROWS:
        crc = crc_x25_rows(frame[:, 1:], ends - 1, extra).astype(np.int64)
    else:
        crc = np.array(_row_crcs(memoryview(frame.tobytes()), width, ends, extra), dtype=np.int64)
    r = np.arange(rows)
    frame[r, ends] = crc & 0xFF
    frame[r, ends + 1] = crc >> 8
    return frame


def _row_crcs(blob: memoryview, width: int, ends: np.ndarray, extra: int) -> list[int]:
    """The frame check of each row of a `_unchecked` matrix's bytes (`width` a row), one C
    call a row."""
    extra_byte = bytes((extra,))
    return [_crc16(extra_byte, _crc16(blob[i * width + 1:i * width + e])) for i, e in enumerate(ends.tolist())]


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
