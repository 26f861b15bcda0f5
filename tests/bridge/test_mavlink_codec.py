"""The frame codec against pymavlink, the reference: same bytes out, same fields in."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.mavlink_codec import (
    MESSAGE_CLASSES,
    SIGNING_FUTURE_WINDOW,
    FrameParser,
    MavlinkEncoder,
    SignatureVerifier,
    SigningKey,
    decode,
)

_INT_RANGES = {
    "uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
    "uint8_t_mavlink_version": (0, 255),
}
_f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
_f64 = st.floats(allow_nan=False, allow_infinity=False)


def _scalar(ftype: str):
    if ftype == "float":
        return _f32
    if ftype == "double":
        return _f64
    lo, hi = _INT_RANGES[ftype]
    return st.integers(lo, hi)


@st.composite
def messages(draw):
    cls = draw(st.sampled_from(sorted(MESSAGE_CLASSES.values(), key=lambda c: c.id)))
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = []
    for name in cls.fieldnames:
        ftype, alen = types[name], lengths[name]
        if ftype == "char":
            n = max(alen, 1)
            values.append(draw(st.binary(max_size=n).map(lambda b: bytes(x % 95 + 32 for x in b))))
        elif alen:
            values.append(draw(st.lists(_scalar(ftype), min_size=alen, max_size=alen)))
        else:
            values.append(draw(_scalar(ftype)))
    return cls(*values)


@settings(max_examples=400, deadline=None)
@given(messages(), st.integers(0, 255), st.integers(1, 255), st.integers(0, 255))
def test_encoding_is_byte_identical_to_pymavlink(msg, seq, sysid, compid):
    ref = mavlink.MAVLink(None, sysid, compid)
    ref.seq = seq
    enc = MavlinkEncoder(sysid, compid)
    enc.seq = seq
    assert enc.encode(msg) == msg.pack(ref)


@settings(max_examples=400, deadline=None)
@given(messages(), st.integers(0, 255), st.integers(1, 255), st.integers(0, 255), st.booleans())
def test_decoding_matches_pymavlink(msg, seq, sysid, compid, mavlink1):
    """A frame's header as the parser reads it (ids, sequence, version) and its message,
    against pymavlink's parse of the same bytes, MAVLink 2 and 1 (ids up to 255)."""
    mavlink1 = mavlink1 and type(msg).id <= 255  # (an instance's `id` may be a field of its own)
    sender = mavlink.MAVLink(None, sysid, compid)
    sender.seq = seq
    frame_bytes = msg.pack(sender, force_mavlink1=mavlink1)
    expected = mavlink.MAVLink(None).parse_buffer(frame_bytes)[0]
    frames = FrameParser().feed(frame_bytes)
    assert len(frames) == 1
    f = frames[0]
    assert (f.msgid, f.sysid, f.compid, f.seq, f.version, f.signed) == (
        expected.get_msgId(), expected.get_srcSystem(), expected.get_srcComponent(), expected.get_seq(),
        1 if mavlink1 else 2, False)
    got = decode(f)
    assert got.get_type() == expected.get_type()
    assert got.to_dict() == expected.to_dict()


@settings(max_examples=200, deadline=None)
@given(messages(), st.binary(min_size=32, max_size=32), st.integers(0, 255),
       st.integers(1, 2**47))
def test_signing_is_byte_identical_to_pymavlink(msg, key, link_id, timestamp):
    ref = mavlink.MAVLink(None, 3, 1)
    ref.signing.secret_key = key
    ref.signing.link_id = link_id
    ref.signing.timestamp = timestamp
    ref.signing.sign_outgoing = True
    enc = MavlinkEncoder(3, 1, SigningKey(key, link_id, timestamp - 1))
    assert enc.encode(msg) == msg.pack(ref)


def _hb(enc: MavlinkEncoder) -> bytes:
    return enc.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))


def test_signature_verifier_accepts_fresh_and_rejects_replay_and_forgery():
    key = bytes(range(32))
    enc = MavlinkEncoder(255, 190, SigningKey(key, 0, 1000))
    first, second = _hb(enc), _hb(enc)
    verifier = SignatureVerifier(key)
    parse = lambda b: FrameParser().feed(b)[0]  # noqa: E731
    assert verifier.check(parse(first).raw, 255, 190) is None
    assert verifier.check(parse(second).raw, 255, 190) is None
    assert verifier.check(parse(first).raw, 255, 190) == "replayed or old timestamp"
    forged = MavlinkEncoder(255, 191, SigningKey(bytes(32 * [7]), 0, 5000))
    assert verifier.check(parse(_hb(forged)).raw, 255, 191) == "signature mismatch"
    stale = MavlinkEncoder(255, 192, SigningKey(key, 0, 1))
    verifier.timestamp = 10_000_000
    assert verifier.check(parse(_hb(stale)).raw, 255, 192) == "new stream timestamp more than 60 s old"


def test_signature_verifier_bounds_stamps_ahead_and_is_not_moved_by_them():
    key = bytes(range(32))
    now = 10_000_000
    verifier = SignatureVerifier(key, now)
    parse = lambda b: FrameParser().feed(b)[0]  # noqa: E731
    far = MavlinkEncoder(255, 190, SigningKey(key, 0, now + SIGNING_FUTURE_WINDOW))
    assert verifier.check(parse(_hb(far)).raw, 255, 190) == "timestamp more than 1 h ahead"
    near = MavlinkEncoder(255, 191, SigningKey(key, 0, now + SIGNING_FUTURE_WINDOW - 2))
    assert verifier.check(parse(_hb(near)).raw, 255, 191) is None
    fresh = MavlinkEncoder(255, 192, SigningKey(key, 0, now))
    assert verifier.check(parse(_hb(fresh)).raw, 255, 192) is None
    assert verifier.timestamp == now


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=64), max_size=20), st.lists(messages(), min_size=1, max_size=5),
       st.data())
def test_parser_survives_garbage_and_recovers_every_good_frame(garbage, msgs, data):
    enc = MavlinkEncoder(1, 1)
    good = [enc.encode(m) for m in msgs]
    stream = b""
    for i, frame in enumerate(good):
        junk = garbage[i] if i < len(garbage) else b""
        # Junk must not itself end in a frame start that swallows the good frame.
        stream += junk.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00") + frame
    parser = FrameParser()
    cut = data.draw(st.integers(0, len(stream)))
    frames = parser.feed(stream[:cut]) + parser.feed(stream[cut:])
    assert [f.raw for f in frames] == good


#: The longest MAVLink 2 frame: a false start may hold the scan this far past its marker.
_MAX_FRAME_LEN = 10 + 255 + 2 + 13


@st.composite
def false_headers(draw):
    """A start marker and up to a whole header of random bytes: random length, flags, ids."""
    return bytes([draw(st.sampled_from([0xFD, 0xFE]))]) + draw(st.binary(max_size=12))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(messages(), st.booleans()), min_size=1, max_size=8),
       st.lists(st.lists(st.one_of(false_headers(), st.binary(max_size=40)), max_size=4),
                min_size=8, max_size=8),
       st.lists(st.integers(0, 4000), max_size=6), st.binary(min_size=32, max_size=32))
def test_parser_resynchronises_behind_false_headers(msgs, junk, cuts, key):
    """Good frames (any message, signed or not) behind garbage and false headers, fed in
    chunks cut at random points, followed by `_MAX_FRAME_LEN` bytes of padding.

    Property: the frames returned are exactly the good frames in order, except that a frame
    made by chance from garbage bytes with a valid CRC may also appear, and a good frame may
    be missing only if such a garbage-made frame overlaps its bytes. And every byte fed is
    accounted for: frames + garbage + still buffered.
    """
    plain, signed = MavlinkEncoder(1, 1), MavlinkEncoder(2, 1, SigningKey(key, 3, 1000))
    stream, spans = b"", []
    for i, (msg, is_signed) in enumerate(msgs):
        stream += b"".join(junk[i])
        frame = (signed if is_signed else plain).encode(msg)
        spans.append((len(stream), frame))
        stream += frame
    stream += bytes(_MAX_FRAME_LEN)
    parser = FrameParser()
    frames, start = [], 0
    for cut in sorted(c % (len(stream) + 1) for c in cuts) + [len(stream)]:
        frames += parser.feed(stream[start:cut])
        start = cut
    got = [f.raw for f in frames]
    good = [frame for _, frame in spans]
    made = [(stream.find(raw), raw) for raw in got if raw not in good]
    overlapped = {frame for at, frame in spans
                  if any(m_at < at + len(frame) and at < m_at + len(m) for m_at, m in made)}
    assert [raw for raw in got if raw in good] == [f for f in good if f not in overlapped]
    c = parser.counters
    assert c.bytes == len(stream) == sum(map(len, got)) + c.garbage_bytes + parser.buffered_bytes
    assert c.frames == len(got)


def test_parser_finds_frames_behind_the_issue_false_header():
    """`FD 14 00` before each good frame: the unknown id read from the next frame's bytes
    used to skip the declared 20-byte payload, losing every frame."""
    enc = MavlinkEncoder(1, 1)
    good = [_hb(enc) for _ in range(200)]
    parser = FrameParser()
    frames = parser.feed(b"".join(b"\xfd\x14\x00" + g for g in good) + bytes(_MAX_FRAME_LEN))
    assert [f.raw for f in frames] == good
    assert parser.counters.garbage_bytes == 3 * 200 + _MAX_FRAME_LEN


def test_mavlink1_length_beyond_the_message_is_a_false_start():
    """No real MAVLink 1 HEARTBEAT is 200 bytes long: the header is skipped by one byte, so
    the frame inside its declared length is found."""
    good = _hb(MavlinkEncoder(1, 1))
    parser = FrameParser()
    frames = parser.feed(bytes([0xFE, 200, 0, 1, 1, 0]) + good + bytes(_MAX_FRAME_LEN))
    assert [f.raw for f in frames] == [good]
    assert parser.counters.bad_lengths == 1 and parser.counters.crc_errors == 0


def test_parser_counts_crc_errors_unknown_ids_and_bad_flags():
    enc = MavlinkEncoder(1, 1)
    good = _hb(enc)
    corrupted = bytearray(good)
    corrupted[12] ^= 0xFF
    unknown = bytearray(b"\xfd\x01\x00\x00\x00\x01\x01") + struct.pack("<I", 0xABCDEF)[:3] + b"\x00\x00\x00"
    bad_flags = bytearray(good)
    bad_flags[2] = 0x80
    parser = FrameParser()
    frames = parser.feed(bytes(corrupted) + bytes(unknown) + bytes(bad_flags) + good)
    assert [f.raw for f in frames] == [good]
    c = parser.counters
    assert c.crc_errors >= 1 and c.unknown_ids == 1 and c.bad_flags >= 1


def test_truncated_frame_waits_for_the_rest():
    good = _hb(MavlinkEncoder(1, 1))
    parser = FrameParser()
    assert parser.feed(good[:7]) == []
    assert [f.raw for f in parser.feed(good[7:])] == [good]


def test_mavlink1_frames_are_accepted():
    ref = mavlink.MAVLink(None, 4, 1)
    msg = ref.heartbeat_encode(6, 8, 0, 0, 0)
    raw = msg.pack(ref, force_mavlink1=True)
    frames = FrameParser().feed(raw)
    assert frames and frames[0].version == 1
    assert decode(frames[0]).to_dict() == ref.parse_buffer(raw)[0].to_dict()


def test_encoder_rejects_out_of_range_ids():
    with pytest.raises(ValueError, match="0..255"):
        MavlinkEncoder(256, 1)
