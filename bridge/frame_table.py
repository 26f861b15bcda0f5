"""Many links' received chunks split into checked MAVLink 2 frames at once, as columns.

A fleet's links bring the same few messages from hundreds of boats each tick, one chunk per
link. A `FrameParser` per link spends Python on every frame; here the chunks of a tick are
joined and walked together:

- frame by frame in lock-step across the chunks (one numpy step per frame position, so a
  chunk of three frames takes three, and one of more than `MAX_FRAMES_PER_CHUNK` is left to
  its parser), each header checked as the parser checks it: the MAVLink 2 start marker,
  flags, a length that fits, an id the dialect knows;
- the CRC-16/MCRF4XX of every frame with its CRC_EXTRA, over all frames at once
  (`crc_x25_rows`), one C call a frame for the rare frames longer than `VECTOR_CRC_MAX_BYTES`.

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

import fastcrc
import numpy as np

from bridge.mavlink_batch import batch_layout, crc_x25_rows
from bridge.mavlink_codec import (
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V2,
    MESSAGE_CLASSES,
    SIGNATURE_LEN,
    Frame,
)

#: Frames of up to this many checked bytes (header after the marker, payload, CRC_EXTRA) get
#: the vectorised CRC; longer ones (parameter lists, FTP, text) one fastcrc call each.
VECTOR_CRC_MAX_BYTES = 64
#: A chunk of more frames than this is left to its parser: the walk takes one step per frame
#: position, so a burst (a parameter list, a flood) in one chunk would cost a numpy step a
#: frame here, several times a parser's cost.
MAX_FRAMES_PER_CHUNK = 16
#: Bytes past the joined chunks, so header and payload reads never run off the end.
_PAD = bytes(HEADER_LEN_V2 + 256 + 2)
_MAX_ID = max(MESSAGE_CLASSES)
_KNOWN = np.zeros(_MAX_ID + 2, dtype=bool)  # index _MAX_ID + 1 stands for every id above
_EXTRA = np.zeros(_MAX_ID + 2, dtype=np.uint8)
for _msgid, _cls in MESSAGE_CLASSES.items():
    _KNOWN[_msgid] = True
    _EXTRA[_msgid] = _cls.crc_extra
_crc16 = fastcrc.crc16.mcrf4xx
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
        ends = np.cumsum(sizes)
        whole = sizes > 0
        owner = np.flatnonzero(whole)
        pos = (ends - sizes)[owner]
        starts, owners, totals = [], [], []
        for _ in range(MAX_FRAMES_PER_CHUNK):  # the k-th frame of every chunk still going, at once
            if not pos.size:
                break
            plen = buf[pos + 1].astype(np.int64)
            flags = buf[pos + 2]
            total = HEADER_LEN_V2 + 2 + plen + np.where(flags == IFLAG_SIGNED, SIGNATURE_LEN, 0)
            ok = (buf[pos] == MAGIC_V2) & (flags <= IFLAG_SIGNED) & (total <= ends[owner] - pos)
            if not ok.all():
                whole[owner[~ok]] = False
                pos, owner, total = pos[ok], owner[ok], total[ok]
            starts.append(pos)
            owners.append(owner)
            totals.append(total)
            pos = pos + total
            going = pos < ends[owner]
            pos, owner = pos[going], owner[going]
        whole[owner] = False  # chunks of more frames than that: left to their parsers
        start = np.concatenate(starts) if starts else np.zeros(0, dtype=np.int64)
        chunk = np.concatenate(owners) if owners else np.zeros(0, dtype=np.int64)
        length = np.concatenate(totals) if totals else np.zeros(0, dtype=np.int64)
        order = np.argsort(start, kind="stable")  # chunks lie in order in the blob
        start, chunk, length = start[order], chunk[order], length[order]
        msgid = (buf[start + 7].astype(np.int64) | (buf[start + 8].astype(np.int64) << 8)
                 | (buf[start + 9].astype(np.int64) << 16))
        slot = np.minimum(msgid, _MAX_ID + 1)
        known = _KNOWN[slot]
        plen = buf[start + 1].astype(np.int64)
        crc_at = start + HEADER_LEN_V2 + plen
        got = buf[crc_at].astype(np.int64) | (buf[crc_at + 1].astype(np.int64) << 8)
        good = known & (_crcs(buf, blob, start, plen, _EXTRA[slot]) == got)
        whole[chunk[~good]] = False
        keep = whole[chunk]
        self.whole = whole
        self.start, self.length, self.chunk = start[keep], length[keep], chunk[keep]
        self.msgid = msgid[keep]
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


def _crcs(buf: np.ndarray, blob: bytes, start: np.ndarray, plen: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """The MAVLink frame check of every frame at `start`: CRC-16/MCRF4XX of its header after
    the marker and its payload, then its CRC_EXTRA byte."""
    rows = len(start)
    crc = np.empty(rows, dtype=np.int64)
    checked = HEADER_LEN_V2 - 1 + plen + 1  # bytes through the CRC_EXTRA
    short = checked <= VECTOR_CRC_MAX_BYTES
    for r in np.flatnonzero(~short).tolist():
        s, e = int(start[r]), int(start[r] + HEADER_LEN_V2 + plen[r])
        crc[r] = _crc16(bytes((int(extra[r]),)), _crc16(blob[s + 1:e]))
    sel = np.flatnonzero(short)
    if sel.size:
        n = checked[sel] - 1  # bytes before the CRC_EXTRA
        data = buf[(start[sel] + 1)[:, None] + np.arange(int(n.max()))]
        crc[sel] = crc_x25_rows(data, n, extra[sel])
    return crc
