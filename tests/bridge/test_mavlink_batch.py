"""Batched MAVLink 2 encoding: byte-identical to pymavlink for every batchable message, any
ids, sequence numbers and values; the compiled frame check against fastcrc."""

from __future__ import annotations

import fastcrc
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.mavlink_batch import batch_layout, decode_rows, encode_rows, frame_check
from bridge.mavlink_codec import MESSAGE_CLASSES, FrameParser, decode

BATCHABLE = sorted(i for i in MESSAGE_CLASSES if batch_layout(i) is not None)
_INT_RANGES = {"u1": (0, 255), "i1": (-128, 127), "u2": (0, 65535), "i2": (-32768, 32767),
               "u4": (0, 2**32 - 1), "i4": (-(2**31), 2**31 - 1), "u8": (0, 2**64 - 1), "i8": (-(2**63), 2**63 - 1)}


def _value(kind: str):
    if kind in ("f4", "f8"):
        width = 32 if kind == "f4" else 64
        return st.one_of(st.just(0.0), st.floats(allow_nan=False, width=width))
    lo, hi = _INT_RANGES[kind]
    return st.one_of(st.just(0), st.integers(lo, hi))


@st.composite
def batches(draw):
    msgid = draw(st.sampled_from(BATCHABLE))
    layout = batch_layout(msgid)
    rows = draw(st.integers(1, 6))
    values = [{name: draw(_value(layout.dtype[name].str.lstrip("<|")))
               for name in layout.field_names} for _ in range(rows)]
    ids = [(draw(st.integers(0, 255)), draw(st.integers(0, 255)), draw(st.integers(0, 255))) for _ in range(rows)]
    return msgid, values, ids


def test_most_messages_of_the_dialect_have_a_batched_layout():
    assert len(BATCHABLE) > 100
    for msgid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                  M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_VFR_HUD):
        assert msgid in BATCHABLE
    assert batch_layout(M.MAVLINK_MSG_ID_STATUSTEXT) is None  # a string field: the scalar path


@settings(max_examples=300, deadline=None)
@given(batches())
def test_batched_frames_equal_pymavlink_pack(case):
    msgid, values, ids = case
    cls = MESSAGE_CLASSES[msgid]
    layout = batch_layout(msgid)
    columns = {name: np.array([v[name] for v in values], dtype=layout.dtype[name]) for name in layout.field_names}
    seq, sysid, compid = (np.array(c) for c in zip(*ids))
    got = encode_rows(msgid, columns, seq, sysid, compid)
    for row, (v, (s, sy, co)) in enumerate(zip(values, ids)):
        mav = M.MAVLink(None, srcSystem=sy, srcComponent=co)
        mav.seq = s
        msg = cls(**{name: v[name] for name in cls.fieldnames})
        assert got[row] == msg.pack(mav), (cls.__name__, row)


@settings(max_examples=25, deadline=None)
@given(batches(), st.integers(100, 700))
def test_a_big_batch_gives_each_row_the_frame_it_gets_alone(case, rows):
    """A fleet's batch (rows drawn, then repeated to hundreds): each row's frame is the one
    its row alone gives, and pymavlink's."""
    msgid, values, ids = case
    cls = MESSAGE_CLASSES[msgid]
    layout = batch_layout(msgid)
    reps = -(-rows // len(values))
    values, ids = values * reps, ids * reps
    columns = {name: np.array([v[name] for v in values], dtype=layout.dtype[name]) for name in layout.field_names}
    seq, sysid, compid = (np.array(c) for c in zip(*ids))
    got = encode_rows(msgid, columns, seq, sysid, compid)
    small = encode_rows(msgid, {n: c[:len(values) // reps] for n, c in columns.items()},
                        seq[:len(values) // reps], sysid[:len(values) // reps], compid[:len(values) // reps])
    assert got == small * reps
    v, (s, sy, co) = values[-1], ids[-1]
    mav = M.MAVLink(None, srcSystem=sy, srcComponent=co)
    mav.seq = s
    assert got[-1] == cls(**{name: v[name] for name in cls.fieldnames}).pack(mav)


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=0, max_size=300), st.integers(0, 255), st.data())
def test_the_compiled_frame_check_equals_fastcrc(data, extra, draw):
    start = draw.draw(st.integers(0, len(data)))
    end = draw.draw(st.integers(start, len(data)))
    got = frame_check(np.frombuffer(data, dtype=np.uint8), start, end, extra)
    assert got == fastcrc.crc16.mcrf4xx(data[start:end] + bytes((extra,)))


@settings(max_examples=200, deadline=None)
@given(batches())
def test_batched_decode_gives_the_fields_decode_gives(case):
    msgid, values, ids = case
    layout = batch_layout(msgid)
    columns = {name: np.array([v[name] for v in values], dtype=layout.dtype[name]) for name in layout.field_names}
    seq, sysid, compid = (np.array(c) for c in zip(*ids))
    parser = FrameParser()
    frames = parser.feed(b"".join(encode_rows(msgid, columns, seq, sysid, compid)))
    assert len(frames) == len(values)
    got = decode_rows(frames)
    for k, frame in enumerate(frames):
        msg = decode(frame)
        for name in layout.field_names:
            want = getattr(msg, name)
            assert got[name][k] == want or (want != want and got[name][k] != got[name][k]), (name, k)


def test_ids_broadcast_from_one_value_and_an_id_that_is_no_byte_is_refused():
    """One sysid or compid for every row is every row's; a sequence number, system or
    component id outside 0-255 is an error naming it, not a frame with its low byte."""
    msgid = M.MAVLINK_MSG_ID_HEARTBEAT
    layout = batch_layout(msgid)
    columns = {name: np.zeros(3, dtype=layout.dtype[name]) for name in layout.field_names}
    frames = encode_rows(msgid, columns, np.arange(3), 7, 190)
    assert [f[5] for f in frames] == [7, 7, 7] and [f[6] for f in frames] == [190, 190, 190]
    for seq, sysid, compid, name in ((np.arange(3), 7, 300, "compid"), (np.arange(3), np.array([1, -1, 2]), 1, "sysid"),
                                     (np.array([0, 1, 256]), 1, 1, "seq")):
        with pytest.raises(ValueError, match=name):
            encode_rows(msgid, columns, seq, sysid, compid)
