"""Tlogs of a writer that died: every whole record kept, a record cut short dropped."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from bridge.mavlink_codec import MavlinkEncoder, SigningKey
from bridge.recording import TLOG_STAMP, salvage_tlog


def _frames(n: int, signed: bool) -> list[bytes]:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    enc = MavlinkEncoder(3, 1, signing=SigningKey(bytes(range(32)), 1) if signed else None)
    return [enc.encode(mavlink.MAVLink_named_value_float_message(i, b"x" * (i % 10), float(i)))
            for i in range(n)]


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 30), signed=st.booleans(), cut=st.floats(0, 1))
def test_a_log_cut_anywhere_keeps_exactly_its_whole_records(n, signed, cut):
    frames = _frames(n, signed)
    data = b"".join(TLOG_STAMP.pack(1_700_000_000_000_000 + i) + f for i, f in enumerate(frames))
    cut_at = int(cut * len(data))  # what a killed writer had flushed: a prefix cut anywhere
    whole, size = 0, 0
    while whole < n and size + TLOG_STAMP.size + len(frames[whole]) <= cut_at:
        size += TLOG_STAMP.size + len(frames[whole])
        whole += 1
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d) / ".boat1.tlog.tmp"
        tmp.write_bytes(data[:cut_at])
        path = salvage_tlog(tmp)
        assert path == Path(d) / "boat1.tlog" and not tmp.exists()
        assert path.read_bytes() == data[:size]
        back = mavutil.mavlink_connection(str(path))
        got = []
        while (m := back.recv_match()) is not None:
            got.append(m.value)
        assert got == [float(i) for i in range(whole)]


def test_only_a_temporary_log_is_salvaged(tmp_path):
    (tmp_path / "boat1.tlog").write_bytes(b"")
    with pytest.raises(ValueError, match="not a temporary log"):
        salvage_tlog(tmp_path / "boat1.tlog")


def test_a_recording_link_logs_each_frame_it_hears_and_sends_with_its_time(tmp_path):
    from bridge.mavlink_link import MavlinkLink
    from bridge.recording import RecordingLink, TlogWriter
    from bridge.transport import InProcessTransport

    boat, gcs = InProcessTransport.pair()
    clock = {"us": 1_700_000_000_000_000}
    link = RecordingLink(MavlinkLink(gcs), TlogWriter(tmp_path / "boat1.tlog"), lambda: clock["us"])
    frames = _frames(5, signed=False)
    boat.send(b"".join(frames[:3]))  # three frames heard in one poll, at one time
    assert [f.raw for _, f in link.poll()] == frames[:3]
    clock["us"] += 20_000
    link.send(frames[3])
    clock["us"] += 20_000
    boat.send(frames[4])
    link.poll()
    link.close()
    data = (tmp_path / "boat1.tlog").read_bytes()
    stamps, at = [], 0
    for f in frames:
        stamps.append(TLOG_STAMP.unpack_from(data, at)[0])
        assert data[at + TLOG_STAMP.size:at + TLOG_STAMP.size + len(f)] == f
        at += TLOG_STAMP.size + len(f)
    assert at == len(data) and link.log.frames == 5
    t0 = 1_700_000_000_000_000
    assert stamps == [t0, t0, t0, t0 + 20_000, t0 + 40_000]
    back = mavutil.mavlink_connection(str(tmp_path / "boat1.tlog"))
    got = []
    while (m := back.recv_match()) is not None:
        got.append(m.value)
    assert got == [0.0, 1.0, 2.0, 3.0, 4.0]
