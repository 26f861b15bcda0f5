"""Recording a run: files that are complete or absent, and MAVLink telemetry logs.

Every output file is written to a temporary name beside its destination and renamed into
place (`os.replace` is atomic on POSIX), so an interrupted run leaves complete files or none.
MAVLink logs use the `.tlog` format of MAVProxy and QGroundControl: each frame preceded by
its time as 8 bytes, big-endian microseconds since the Unix epoch, readable by pymavlink's
`mavutil.mavlink_connection(path)` and `mavlogdump.py`.
"""

from __future__ import annotations

import csv
import io
import json
import os
import struct
from pathlib import Path

from bridge.mavlink_codec import (
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    SIGNATURE_LEN,
    Frame,
)
from bridge.mavlink_link import MavlinkLink
from bridge.transport import PeerId

TLOG_STAMP = struct.Struct(">Q")


def write_atomic(path: str | Path, data: bytes | str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data.encode("utf-8") if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json(path: str | Path, obj) -> None:
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=True) + "\n")


def write_csv(path: str | Path, header: list[str], rows: list[list]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    write_atomic(path, buf.getvalue())


class TlogWriter:
    """Frames appended to a temporary file, renamed into place by `close()`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.tmp")
        self._f = open(self._tmp, "wb")
        self.frames = 0

    def write(self, unix_us: int, data: bytes) -> None:
        self._f.write(TLOG_STAMP.pack(unix_us) + data)
        self.frames += 1

    def write_many(self, unix_us: int, frames: list[bytes]) -> None:
        """Frames received at one time, in order: one write for all."""
        stamp = TLOG_STAMP.pack(unix_us)
        self._f.write(b"".join(stamp + f for f in frames))
        self.frames += len(frames)

    def close(self) -> None:
        if self._f.closed:
            return
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        os.replace(self._tmp, self.path)


def _whole_records_len(data: bytes) -> int:
    """Bytes of `data` that are whole tlog records (stamp + a MAVLink 1 or 2 frame) from the
    start: where a record is cut short or does not start with a frame's magic, the log ends."""
    at, n, stamp = 0, len(data), TLOG_STAMP.size
    while at + stamp + 2 <= n:
        magic, length = data[at + stamp], data[at + stamp + 1]
        if magic == MAGIC_V2:
            if at + stamp + 3 > n:
                break
            size = HEADER_LEN_V2 + length + 2 + (SIGNATURE_LEN if data[at + stamp + 2] & IFLAG_SIGNED else 0)
        elif magic == MAGIC_V1:
            size = HEADER_LEN_V1 + length + 2
        else:
            break
        if at + stamp + size > n:
            break
        at += stamp + size
    return at


def salvage_tlog(tmp: str | Path) -> Path:
    """The temporary log of a writer that died (its process killed): its whole records kept,
    a record cut short by the death dropped, renamed into place. Returns the log's path."""
    tmp = Path(tmp)
    if not (tmp.name.startswith(".") and tmp.name.endswith(".tmp")):
        raise ValueError(f"{tmp}: not a temporary log (expected .<name>.tmp)")
    path = tmp.with_name(tmp.name[1:-len(".tmp")])
    with open(tmp, "r+b") as f:
        f.truncate(_whole_records_len(f.read()))
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


class RecordingLink:
    """A `MavlinkLink` wrapper that logs every frame of both directions to a `TlogWriter`,
    stamped with the Unix time the run's clock gives (`unix_us()`)."""

    def __init__(self, link: MavlinkLink, log: TlogWriter, unix_us) -> None:
        self.link = link
        self.log = log
        self.name = link.name
        self.counters = link.counters
        self.transport = link.transport
        self._unix_us = unix_us

    @property
    def admit_frames(self) -> int | None:
        """The recorded link's admission cap (`MavlinkLink.admit_frames`): what it hands out
        is what is logged."""
        return self.link.admit_frames

    @admit_frames.setter
    def admit_frames(self, cap: int | None) -> None:
        self.link.admit_frames = cap

    def send(self, frame: bytes, peer: PeerId | None = None) -> None:
        self.log.write(self._unix_us(), frame)
        self.link.send(frame, peer)

    def prefetch(self) -> None:
        """Staged frames are logged when polled, as if they had arrived then."""
        self.link.prefetch()

    def poll(self) -> list[tuple[PeerId, Frame]]:
        got = self.link.poll()
        if got:
            self.log.write_many(self._unix_us(), [frame.raw for _peer, frame in got])
        return got

    def close(self) -> None:
        self.link.close()
        self.log.close()
