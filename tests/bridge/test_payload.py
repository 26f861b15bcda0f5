"""Data-plane payload codec: round trips (hypothesis) and refusal of anything malformed."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bridge import payload as codec

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
small = st.floats(-1e6, 1e6, allow_nan=False)
seqs = st.integers(0, 2**32 - 1)
times = st.integers(-(2**63), 2**63 - 1)
sysids = st.integers(1, 65535)


def _arrays(k, shape, elements=small):
    return hnp.arrays(np.float64, (k, *shape), elements=elements)


@st.composite
def detection_batches(draw):
    k = draw(st.integers(0, 30))
    z = draw(_arrays(k, (2,)))
    a = draw(_arrays(k, (2, 2), st.floats(-100, 100)))
    cov = a @ np.swapaxes(a, 1, 2)
    radius = draw(st.one_of(st.just(math.nan), st.floats(0, 1e4, width=32)))
    return codec.DetectionBatch(draw(sysids), draw(times), draw(finite), draw(finite),
                                draw(st.sampled_from(list(codec.MeasurementModel))), z, cov, radius)


@st.composite
def track_batches(draw):
    k = draw(st.integers(0, 20))
    a = draw(_arrays(k, (4, 4), st.floats(-100, 100)))
    ids = draw(hnp.arrays(np.uint32, (k,)))
    return codec.TrackBatch(draw(sysids), draw(times), ids, draw(_arrays(k, (4,))),
                            a @ np.swapaxes(a, 1, 2))


@st.composite
def truth_batches(draw):
    k = draw(st.integers(0, 40))
    vel = draw(hnp.arrays(np.float32, (k, 2), elements=st.floats(-100, 100, width=32)))
    return codec.TruthBatch(draw(times), draw(hnp.arrays(np.uint16, (k,))), draw(_arrays(k, (2,))),
                            vel.astype(np.float64))


@st.composite
def states(draw):
    f32 = st.floats(-1e3, 1e3, width=32)
    return codec.NeighbourState(draw(sysids), draw(times), draw(finite), draw(finite), draw(f32),
                                draw(f32), draw(f32), draw(finite), draw(finite),
                                draw(st.floats(0, 1e6)), draw(st.integers(-1, 32767)), draw(finite), draw(finite))


@settings(max_examples=200)
@given(st.one_of(states(), detection_batches(), track_batches(), truth_batches()), seqs)
def test_every_message_round_trips_exactly(msg, seq):
    data = codec.encode(msg, seq)
    got_seq, got = codec.decode(data)
    assert got_seq == seq
    assert got == msg
    assert codec.encode(got, seq) == data


def test_state_without_a_best_keeps_nan_and_is_86_bytes():
    s = codec.NeighbourState(3, 10, 1.0, 2.0, 0.5, -0.5, 1.0)
    data = codec.encode(s, 7)
    assert len(data) == 86
    _, got = codec.decode(data)
    assert math.isnan(got.best_fitness_m) and got.target_index == -1


def test_detection_record_is_40_bytes():
    one = codec.DetectionBatch(1, 0, 0.0, 0.0, codec.MeasurementModel.POSITION_NE,
                               np.zeros((1, 2)), np.eye(2)[None])
    two = codec.DetectionBatch(1, 0, 0.0, 0.0, codec.MeasurementModel.POSITION_NE,
                               np.zeros((2, 2)), np.stack([np.eye(2)] * 2))
    assert len(codec.encode(two, 0)) - len(codec.encode(one, 0)) == 40


def test_sequence_numbers_wrap_at_32_bits():
    s = codec.NeighbourState(1, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert codec.decode(codec.encode(s, 2**32 + 5))[0] == 5


def _state_bytes():
    return codec.encode(codec.NeighbourState(1, 0, 0.0, 0.0, 0.0, 0.0, 0.0), 1)


def _det_bytes(cov):
    return codec.encode(codec.DetectionBatch(1, 0, 0.0, 0.0, codec.MeasurementModel.POSITION_NE,
                                             np.zeros((1, 2)), cov[None]), 1)


@pytest.mark.parametrize("data, reason", [
    (b"", "shorter than"),
    (bytes([2]) + _state_bytes()[1:], "schema version 2"),
    (_state_bytes()[:1] + bytes([99]) + _state_bytes()[2:], "unknown message type 99"),
    (_state_bytes()[:-1], "expected 70"),
    (_state_bytes() + b"\0", "expected 70"),
    (_det_bytes(np.eye(2))[:-3], "DETECTIONS with 1 records"),
    (_det_bytes(np.diag([-1.0, 1.0])), "negative variance"),
    (_det_bytes(np.diag([math.nan, 1.0])), "not finite"),
    (_det_bytes(np.eye(2))[:16 + 20] + bytes([9]) + _det_bytes(np.eye(2))[37:], "unknown measurement model"),
    (codec.ENVELOPE.pack(1, 1, 1, 0, 0) + struct.pack("<ddfffdddhdd", math.inf, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
     "not finite"),
])
def test_malformed_payloads_raise_payload_error(data, reason):
    with pytest.raises(codec.PayloadError, match=reason):
        codec.decode(data)


@given(st.binary(max_size=200))
def test_random_bytes_never_raise_anything_but_payload_error(data):
    try:
        codec.decode(data)
    except codec.PayloadError:
        pass


def test_encode_refuses_non_messages_and_oversized_batches():
    with pytest.raises(TypeError):
        codec.encode("x", 0)
    big = codec.TruthBatch(0, np.zeros(70000, np.uint16), np.zeros((70000, 2)), np.zeros((70000, 2)))
    with pytest.raises(ValueError, match="at most 65535"):
        codec.encode(big, 0)
