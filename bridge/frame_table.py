"""Many links' received chunks split into checked MAVLink 2 frames at once, as columns.

A fleet's links bring the same few messages from hundreds of boats each tick, one chunk per
link. A `FrameParser` per link spends Python on every frame; here the chunks of a tick are
joined and walked together:

- frame by frame, chunk after chunk, in one compiled pass (`_walk`; a chunk of more than
  `MAX_FRAMES_PER_CHUNK` frames, a burst such as a parameter list, is left to its parser),
  each header checked as the parser checks it: the MAVLink 2 start marker, flags, a length
  that fits, an id the dialect knows;
- the CRC-16/MCRF4XX of every frame with its CRC_EXTRA (`mavlink_batch.frame_check`).

A chunk is `whole` when it is exactly a run of such frames, every CRC good: its frames are
then exactly what a parser with an empty buffer returns for it (a parser takes a valid frame
at its start marker and moves past it). Any other chunk - garbage, a MAVLink 1 frame, a
frame split across chunks, a bad CRC, an unknown id - has no frames here and is left for its
link's parser, whose rules for false starts this does not repeat.

Frames come out as columns (start, length, msgid, sysid, compid, seq, signed, chunk); a
message with a batched layout decodes straight from them (`columns`, as `decode_rows` of the
same frames), and `frames` builds `Frame`s for what is handled message by message.
"""

from __future__ import annotations

import numpy as np

from bridge.jit import kernel
from bridge.mavlink_batch import batch_layout, frame_check
from bridge.mavlink_codec import (
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V2,
    MESSAGE_CLASSES,
    SIGNATURE_LEN,
    Frame,
)

#: A chunk of more frames than this is left to its parser: a burst (a parameter list, a
#: flood) is read as a stream, frame after frame, where a tick's telemetry is a few frames a
#: link.
MAX_FRAMES_PER_CHUNK = 16
#: Bytes past the joined chunks, so header and payload reads never run off the end.
_PAD = bytes(HEADER_LEN_V2 + 256 + 2)
_MAX_ID = max(MESSAGE_CLASSES)
_KNOWN = np.zeros(_MAX_ID + 2, dtype=bool)  # index _MAX_ID + 1 stands for every id above
_EXTRA = np.zeros(_MAX_ID + 2, dtype=np.uint8)
for _msgid, _cls in MESSAGE_CLASSES.items():
    _KNOWN[_msgid] = True
    _EXTRA[_msgid] = _cls.crc_extra
_new_frame = tuple.__new__


class FrameTable:
    """The checked frames of the whole chunks among `chunks`, in chunk order then byte
    order, as columns; `whole[c]` tells whether chunk c was split here."""

    def __init__(self, chunks: list[bytes]) -> None:
        blob = b"".join(chunks)
        self.blob = blob
        buf = np.frombuffer(blob + _PAD, dtype=np.uint8)
        self._buf = buf
        sizes = np.fromiter(map(len, chunks), dtype=np.int64, count=len(chunks))
        start, length, chunk, msgid, whole = _walk(buf, sizes, _KNOWN, _EXTRA)
        self.whole = whole
        self.start, self.length, self.chunk, self.msgid = start, length, chunk, msgid
        s = self.start
        self.seq, self.sysid, self.compid = buf[s + 4], buf[s + 5], buf[s + 6]
        self.signed = buf[s + 2] == IFLAG_SIGNED

    def __len__(self) -> int:
        return len(self.start)

    def frames(self, rows: np.ndarray | slice) -> list[Frame]:
        """The `Frame`s of `rows`, as a parser returns them."""
        blob = self.blob
        return [_new_frame(Frame, (blob[s:s + n], m, sy, co, sq, sg, 2)) for s, n, m, sy, co, sq, sg in zip(
            self.start[rows].tolist(), self.length[rows].tolist(), self.msgid[rows].tolist(),
            self.sysid[rows].tolist(), self.compid[rows].tolist(), self.seq[rows].tolist(),
            self.signed[rows].tolist())]

    def columns(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The fields of `rows`, all of one message with a batched layout, as columns (row k
        is `rows[k]`): `decode_rows` of their frames, payloads zero-extended past their
        truncation and cut to the layout."""
        if not len(rows):
            raise ValueError("no rows to decode: columns need at least one (their message gives the layout)")
        msgid = int(self.msgid[rows[0]])
        layout = batch_layout(msgid)
        if layout is None or not np.all(self.msgid[rows] == msgid):
            raise ValueError(f"rows are not all of one message with a batched layout (first: {msgid})")
        size = layout.dtype.itemsize
        width = np.arange(size)
        data = self._buf[(self.start[rows] + HEADER_LEN_V2)[:, None] + width]
        data[width >= self._buf[self.start[rows] + 1][:, None]] = 0  # past each payload's length
        payload = data.view(layout.dtype).reshape(len(rows))
        return {name: payload[name] for name in layout.field_names}


@kernel
def _walk(buf, sizes, known, extra):
    """(start, length, chunk, msgid) of the frames of the whole chunks, in byte order, and `whole`
    per chunk: the chunks lie end to end in `buf` (`sizes` bytes each, padding after), each
    walked from its start, frame by frame; its first frame that fails a check (marker,
    flags, a length that fits, a known id, the CRC) or one past `MAX_FRAMES_PER_CHUNK`
    makes the chunk not whole and drops its frames."""
    cap = len(buf) // (HEADER_LEN_V2 + 2) + 1
    start, length = np.empty(cap, np.int64), np.empty(cap, np.int64)
    chunk, msgid = np.empty(cap, np.int64), np.empty(cap, np.int64)
    whole = sizes > 0
    m, end = 0, 0
    for c in range(len(sizes)):
        pos, end = end, end + sizes[c]
        first, count = m, 0
        while pos < end:
            plen, flags = np.int64(buf[pos + 1]), buf[pos + 2]
            total = HEADER_LEN_V2 + 2 + plen + (SIGNATURE_LEN if flags == IFLAG_SIGNED else 0)
            if count == MAX_FRAMES_PER_CHUNK or buf[pos] != MAGIC_V2 or flags > IFLAG_SIGNED or total > end - pos:
                whole[c] = False
                break
            msgid[m] = np.int64(buf[pos + 7]) | (np.int64(buf[pos + 8]) << 8) | (np.int64(buf[pos + 9]) << 16)
            slot = min(msgid[m], _MAX_ID + 1)
            crc_at = pos + HEADER_LEN_V2 + plen
            if not known[slot] or frame_check(buf, pos + 1, crc_at, extra[slot]) != (
                    np.int64(buf[crc_at]) | (np.int64(buf[crc_at + 1]) << 8)):
                whole[c] = False
                break
            start[m], length[m], chunk[m] = pos, total, c
            m, count, pos = m + 1, count + 1, pos + total
        if not whole[c]:
            m = first
    return start[:m], length[:m], chunk[:m], msgid[:m], whole
