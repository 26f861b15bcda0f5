"""MAVLink 2 framing, encoding, decoding and signing, byte-identical to pymavlink.

pymavlink (ardupilotmega dialect) stays the source of truth for message layouts: its generated
classes give each message's wire order, struct format and CRC extra. This module adds what a
simulator hosting hundreds of boats needs from a codec and pymavlink's parser lacks:

- a frame splitter that survives hostile bytes: garbage, truncated frames, unknown ids and bad
  CRCs are counted and skipped, and every false start resumes the scan one byte after its start
  marker, so a good frame behind garbage is found (>= 99 % behind random false headers where
  pymavlink finds almost none; `benchmarks/bench_codec.py`);
- an encoder with per-class compiled field getters (about 2x pymavlink's `pack`) and a
  decoder that unpacks fixed-layout payloads directly (about 1.3-1.4x `parse_buffer`;
  figures from `benchmarks/bench_codec.py`);
- MAVLink 2 signing and signature checks with replay protection, per (link id, sysid, compid)
  stream, as in the mavlink.io signing guide and pymavlink's `check_signature`, plus a bound
  on stamps ahead of the receiver's clock (which the C library lacks).

Tests check every message class encodes to the same bytes as pymavlink's `pack` and decodes
to the same fields as `parse_buffer`.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import fastcrc
from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
IFLAG_SIGNED = 0x01
HEADER_LEN_V2 = 10
HEADER_LEN_V1 = 6
SIGNATURE_LEN = 13
#: Signing timestamps count 10 us units since 2015-01-01T00:00:00Z.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new signing stream may start at most this far behind the receiver (60 s in 10 us units).
SIGNING_NEW_STREAM_WINDOW = 6_000_000
#: A signed frame may be stamped at most this far ahead of the receiver's clock (1 h in 10 us
#: units): a client whose clock runs ahead is still served, one a day ahead is refused.
SIGNING_FUTURE_WINDOW = 360_000_000

_crc16 = fastcrc.crc16.mcrf4xx
_EXTRA_BYTE = [bytes((b,)) for b in range(256)]  # a CRC_EXTRA as the byte the CRC continues with
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_HEADER_V1 = struct.Struct("<BBBBBB")
_CRC = struct.Struct("<H")
_SIG_TS = struct.Struct("<BQ")

MESSAGE_CLASSES: dict[int, type] = dict(mavlink.mavlink_map)


# ---------------------------------------------------------------------------------------
# Per-class compiled payload getters and field decoders


def _compile_getter(cls: type) -> Callable[[Any], tuple]:
    """A function returning a message's struct values in wire order (arrays flattened)."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    parts = []
    for wire_index, name in enumerate(cls.ordered_fieldnames):
        if types[name] == "char":
            parts.append(f"m._{name}_raw")
        elif cls.array_lengths[wire_index] > 0:
            parts.append(f"*m.{name}")
        else:
            parts.append(f"m.{name}")
    src = f"lambda m: ({', '.join(parts)},)"
    return eval(src, {})  # noqa: S307 - source built above from pymavlink's own field names


_GETTERS: dict[int, Callable[[Any], tuple]] = {}
# Classes with only scalar, non-char fields decode with one unpack and a reorder.
_SIMPLE: dict[int, tuple[struct.Struct, tuple[int, ...], int]] = {}
for _msgid, _cls in MESSAGE_CLASSES.items():
    if sum(_cls.lengths) == len(_cls.lengths) and "char" not in _cls.fieldtypes:
        _SIMPLE[_msgid] = (_cls.unpacker, tuple(_cls.orders), _cls.unpacker.size)


def payload_of(msg: Any) -> bytes:
    """The untruncated MAVLink payload of a pymavlink message object."""
    cls = type(msg)  # not `msg.id`: STATUSTEXT has a field named `id`
    getter = _GETTERS.get(cls.id)
    if getter is None:
        getter = _GETTERS[cls.id] = _compile_getter(cls)
    return cls.unpacker.pack(*getter(msg))


# ---------------------------------------------------------------------------------------
# Signing


def signing_timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 us units since 2015-01-01 UTC) for a Unix time in seconds."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


@dataclass
class SigningKey:
    """A 32-byte secret and the signer's outgoing state (link id, last timestamp)."""

    secret: bytes
    link_id: int = 0
    timestamp: int = 0

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(self.secret)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {self.link_id}")


def sign_frame(unsigned_with_flag: bytearray, key: SigningKey, timestamp: int) -> bytes:
    """Append link id, timestamp and the 48-bit SHA-256 signature to a frame whose header
    already carries `IFLAG_SIGNED` and whose CRC is computed."""
    unsigned_with_flag += _SIG_TS.pack(key.link_id, timestamp)[:7]
    sig = hashlib.sha256(key.secret + unsigned_with_flag).digest()[:6]
    unsigned_with_flag += sig
    return bytes(unsigned_with_flag)


@dataclass
class SignatureVerifier:
    """Checks incoming signatures against one key, rejecting replays per stream.

    A stream is (link id, sysid, compid). Its timestamps must strictly increase; a new stream
    may start at most 60 s behind `timestamp`, and no frame may be stamped more than 1 h
    (`SIGNING_FUTURE_WINDOW`) ahead of it. `timestamp` is the receiver's own signing clock,
    which its owner advances; unlike the MAVLink C library, accepted frames do not move it, so
    one frame stamped far ahead cannot make every new client's stream look stale.
    """

    secret: bytes
    timestamp: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def check(self, frame: bytes, sysid: int, compid: int) -> str | None:
        """None if the signature is good and fresh, else the reason it is refused."""
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        key = (link_id, sysid, compid)
        last = self.streams.get(key)
        if last is not None and ts <= last:
            return "replayed or old timestamp"
        if last is None and ts + SIGNING_NEW_STREAM_WINDOW < self.timestamp:
            return "new stream timestamp more than 60 s old"
        if ts > self.timestamp + SIGNING_FUTURE_WINDOW:
            return "timestamp more than 1 h ahead"
        if hashlib.sha256(self.secret + frame[:-6]).digest()[:6] != frame[-6:]:
            return "signature mismatch"
        self.streams[key] = ts
        return None


# ---------------------------------------------------------------------------------------
# Encoding


class MavlinkEncoder:
    """Packs messages as one MAVLink 2 system/component with its own sequence counter.

    With a `SigningKey`, every frame is signed; `timestamp_fn` supplies the signer's clock
    (10 us units since 2015); timestamps strictly increase per frame regardless.
    """

    def __init__(self, sysid: int, compid: int, signing: SigningKey | None = None,
                 timestamp_fn: Callable[[], int] | None = None) -> None:
        if not 0 <= sysid <= 255 or not 0 <= compid <= 255:
            raise ValueError(f"MAVLink ids must be 0..255, got sysid={sysid} compid={compid}")
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self.signing = signing
        self.timestamp_fn = timestamp_fn

    def encode(self, msg: Any) -> bytes:
        """The MAVLink 2 frame of pymavlink message `msg` (trailing zeros truncated)."""
        cls = type(msg)
        return self.encode_payload(cls.id, cls.crc_extra, payload_of(msg))

    def encode_payload(self, msgid: int, extra: int, payload: bytes) -> bytes:
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        signing = self.signing
        if signing is None:  # the usual frame: header and payload in one bytes, the CRC continued
            body = _HEADER_V2.pack(MAGIC_V2, plen, 0, 0, self.seq, self.sysid, self.compid, msgid & 0xFFFF,
                                   msgid >> 16) + payload[:plen]
            self.seq = (self.seq + 1) & 0xFF
            return body + _CRC.pack(_crc16(_EXTRA_BYTE[extra], _crc16(body[1:])))
        buf = bytearray(_HEADER_V2.pack(MAGIC_V2, plen, IFLAG_SIGNED, 0, self.seq, self.sysid,
                                        self.compid, msgid & 0xFFFF, msgid >> 16))
        buf += payload[:plen]
        crc = _crc16(_EXTRA_BYTE[extra], _crc16(bytes(buf[1:])))
        buf += _CRC.pack(crc)
        self.seq = (self.seq + 1) & 0xFF
        ts = signing.timestamp + 1
        if self.timestamp_fn is not None:
            ts = max(ts, self.timestamp_fn())
        signing.timestamp = ts
        return sign_frame(buf, signing, ts)


# ---------------------------------------------------------------------------------------
# Parsing


@dataclass
class ParserCounters:
    """What a frame parser saw: good frames, and every kind of bad input, counted."""

    frames: int = 0
    bytes: int = 0
    garbage_bytes: int = 0
    crc_errors: int = 0
    unknown_ids: int = 0
    bad_flags: int = 0
    bad_lengths: int = 0


class Frame(NamedTuple):
    """One checked MAVLink frame (CRC verified; signature, if any, not yet checked). A named
    tuple: immutable (one frame may reach many receivers) and about 3x cheaper to build than
    a frozen dataclass, which matters at a frame per boat per message."""

    raw: bytes
    msgid: int
    sysid: int
    compid: int
    seq: int
    signed: bool
    version: int


#: Per known message id: its CRC_EXTRA as one byte (continued into the frame's CRC register)
#: and its payload size (the longest payload a MAVLink 1 frame of it may have).
_CHECK: dict[int, tuple[bytes, int]] = {msgid: (bytes((cls.crc_extra,)), cls.unpacker.size)
                                        for msgid, cls in MESSAGE_CLASSES.items()}


def frame_source(raw: bytes) -> tuple[int, int] | None:
    """(sysid, msgid) from the header of a MAVLink 1 or 2 frame's bytes; None when they do
    not start with a whole header (nothing is checked past it)."""
    magic = raw[0] if raw else None
    if magic == MAGIC_V2 and len(raw) >= HEADER_LEN_V2:
        _, _, _, _, _, sysid, _, msgid_lo, msgid_hi = _HEADER_V2.unpack_from(raw)
        return sysid, msgid_lo | (msgid_hi << 16)
    if magic == MAGIC_V1 and len(raw) >= HEADER_LEN_V1:
        _, _, _, sysid, _, msgid = _HEADER_V1.unpack_from(raw)
        return sysid, msgid
    return None


class FrameParser:
    """Splits a byte stream into CRC-checked MAVLink 1/2 frames; never raises on input.

    Bytes before a start marker are garbage. A start marker begins a frame only if its header
    has valid flags, names an id the dialect knows and its CRC matches; any other start is
    false (a bad CRC, an unknown id - which cannot be checked, so its declared length cannot
    be trusted either - bad flags, or a MAVLink 1 length beyond the message's payload, which
    no real v1 frame has; v2 frames may carry extensions newer than this dialect, so their
    length is not bounded): it is counted, its marker byte counts as garbage, and
    the scan resumes one byte after it. A false header's declared length therefore never
    swallows the good frame behind it. Every byte fed is accounted for:
    `bytes == sum of returned frame lengths + garbage_bytes + bytes still buffered`.
    A frame is returned once its last byte has arrived and no earlier start is still waiting
    for its declared length (at most 280 bytes, the longest frame, past that start).
    """

    def __init__(self) -> None:
        self.counters = ParserCounters()
        self._buf = b""

    @property
    def buffered_bytes(self) -> int:
        """Bytes received but not yet returned in a frame or counted as garbage."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame]:
        counters = self.counters
        counters.bytes += len(data)
        # What is left over is at most one frame's worth (<= 280 bytes), so joining is cheap;
        # immutable bytes slice without a second copy.
        buf = self._buf + data if self._buf else bytes(data)
        frames: list[Frame] = []
        new_frame = tuple.__new__  # what Frame(...) calls, without its Python-level __new__
        header_v2, header_v1 = _HEADER_V2.unpack_from, _HEADER_V1.unpack_from  # a header in one call
        pos = 0
        n = len(buf)
        while pos < n:
            magic = buf[pos]
            if magic == MAGIC_V2:
                if n - pos < HEADER_LEN_V2:
                    break
                _, plen, flags, _, seq, sysid, compid, msgid_lo, msgid_hi = header_v2(buf, pos)
                if flags & ~IFLAG_SIGNED:
                    counters.bad_flags += 1
                    counters.garbage_bytes += 1
                    pos += 1
                    continue
                total = HEADER_LEN_V2 + plen + 2 + (SIGNATURE_LEN if flags else 0)
                if n - pos < total:
                    break
                msgid = msgid_lo | (msgid_hi << 16)
                crc_end = pos + HEADER_LEN_V2 + plen
                version = 2
            elif magic == MAGIC_V1:
                if n - pos < HEADER_LEN_V1:
                    break
                _, plen, seq, sysid, compid, msgid = header_v1(buf, pos)
                flags = 0
                total = HEADER_LEN_V1 + plen + 2
                if n - pos < total:
                    break
                crc_end = pos + HEADER_LEN_V1 + plen
                version = 1
            else:
                nxt_v2 = buf.find(MAGIC_V2, pos)
                nxt_v1 = buf.find(MAGIC_V1, pos)
                nxt = n if nxt_v2 < 0 and nxt_v1 < 0 else \
                    nxt_v2 if nxt_v1 < 0 else nxt_v1 if nxt_v2 < 0 else min(nxt_v2, nxt_v1)
                counters.garbage_bytes += nxt - pos
                pos = nxt
                continue
            check = _CHECK.get(msgid)
            if check is None:
                counters.unknown_ids += 1
                counters.garbage_bytes += 1
                pos += 1
                continue
            if version == 1 and plen > check[1]:
                counters.bad_lengths += 1
                counters.garbage_bytes += 1
                pos += 1
                continue
            if _crc16(check[0], _crc16(buf[pos + 1:crc_end])) != (buf[crc_end] | (buf[crc_end + 1] << 8)):
                counters.crc_errors += 1
                counters.garbage_bytes += 1
                pos += 1
                continue
            frames.append(new_frame(Frame, (buf[pos:pos + total], msgid, sysid, compid, seq, flags == IFLAG_SIGNED,
                                            version)))
            pos += total
        counters.frames += len(frames)
        self._buf = buf[pos:] if pos < n else b""
        return frames


_fallback = mavlink.MAVLink(None)
_fallback.robust_parsing = False


def decode(frame: Frame) -> Any:
    """The pymavlink message object of a checked frame, as `parse_buffer` would build it."""
    simple = _SIMPLE.get(frame.msgid)
    if simple is None:
        return _fallback.decode(bytearray(frame.raw))
    unpacker, orders, size = simple
    raw = frame.raw
    header_len = HEADER_LEN_V2 if frame.version == 2 else HEADER_LEN_V1
    plen = raw[1]
    payload = raw[header_len:header_len + plen]
    if plen < size:
        payload = payload + bytes(size - plen)
    elif plen > size:
        payload = payload[:size]
    values = unpacker.unpack(payload)
    cls = MESSAGE_CLASSES[frame.msgid]
    msg = cls(*[values[o] for o in orders])
    sig_len = SIGNATURE_LEN if frame.signed else 0
    msg._signed = frame.signed
    if frame.signed:
        msg._link_id = raw[-13]
    msg._msgbuf = bytearray(raw)
    msg._payload = raw[6:len(raw) - 2 - sig_len]
    msg._crc = raw[len(raw) - 2 - sig_len] | (raw[len(raw) - 1 - sig_len] << 8)
    flags = raw[2] if frame.version == 2 else 0
    msg._header = mavlink.MAVLink_header(frame.msgid, flags, raw[3] if frame.version == 2 else 0,
                                         plen, frame.seq, frame.sysid, frame.compid)
    return msg
