"""A read-only MAVLink FTP server (the FILE_TRANSFER_PROTOCOL microservice), as ArduPilot's
`libraries/GCS_MAVLink/GCS_FTP.cpp` answers it, over a small virtual filesystem.

The server only sees FTP payloads: `handle(payload, sender, now_us)` takes the 251-byte
payload of one FILE_TRANSFER_PROTOCOL message and an opaque, hashable `sender` (the link,
peer and source system/component it came from) and returns the reply payloads to send back
to that sender, in order. It never raises on a payload: anything wrong is a NAK.

Payload: uint16 seq_number, uint8 session, opcode, size, req_opcode, burst_complete,
padding, uint32 offset, data[239], all little-endian. A reply carries the request's session
and opcode (as req_opcode) and seq_number + 1 (mod 2^16); a burst's packets count on from
there. A NAK's data is the error code, followed by errno for FailErrno (errno ENOENT is sent
as FileNotFound, EEXIST as FileExists).

Sessions (ArduPilot's, 5 of them): a session is claimed by the first request naming a
(sender, session id) pair not yet known, taking over the session idle the longest unless
even that one replied within the last 3 s (then NAK NoSessionsAvailable). A session idle
for 20 s has its file closed. ResetSessions closes every session of its sender and is always
ACKed. A request repeating the sequence number of the last reply sent (same sender and
session) gets that reply again instead of running twice. Time is the caller's (sim time).
"""

from __future__ import annotations

import errno
import struct
import zlib
from collections.abc import Hashable
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Protocol

from autopilot_sim.ftp_files import FsError, FtpFile

PAYLOAD_LEN = 251
DATA_LEN = 239
MAX_SESSIONS = 5
SESSION_TIMEOUT_US = 3_000_000
SESSION_KILL_TIMEOUT_US = 20_000_000
#: Packets one BurstReadFile sends at most ("enough for a full parameter file").
BURST_PACKETS_MAX = 2000
#: CalcFileCRC32 reads the file in blocks of this size (`AP_Filesystem::crc32`).
CRC_BLOCK = 64
_HEADER = struct.Struct("<HBBBBBxI")


class Op(IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(IntEnum):
    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


class FtpFilesystem(Protocol):
    """What the server reads: sizes, read-only files and directory listings."""

    def stat(self, path: str) -> int: ...

    def open(self, path: str) -> FtpFile: ...

    def listdir(self, path: str) -> list[tuple[str, int | None]]: ...


@dataclass
class Packet:
    """One FTP payload (request or reply); `data` holds the meaningful bytes."""

    seq: int
    session: int
    opcode: int
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""

    @classmethod
    def parse(cls, payload: bytes) -> Packet:
        """A payload of any length, zero-extended (or cut) to 251 bytes; data is all 239."""
        raw = bytes(payload[:PAYLOAD_LEN]).ljust(PAYLOAD_LEN, b"\0")
        seq, session, opcode, size, req_opcode, burst, offset = _HEADER.unpack_from(raw)
        return cls(seq, session, opcode, size, req_opcode, burst, offset, raw[_HEADER.size:])

    def pack(self) -> bytes:
        head = _HEADER.pack(self.seq, self.session, self.opcode, self.size, self.req_opcode,
                            self.burst_complete, self.offset)
        return head + self.data[:DATA_LEN].ljust(DATA_LEN, b"\0")


@dataclass
class FtpCounters:
    requests: int = 0
    naks: int = 0
    no_session: int = 0


@dataclass
class _Session:
    owner: Hashable = None
    session_id: int = -1
    file: FtpFile | None = None
    last_send_us: int | None = None  # None: idle, free to take over

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None
        self.last_send_us = None


def _nak(reply: Packet, error: FtpError, code: int = 0) -> None:
    """Make `reply` a NAK; FailErrno carries `code` (ENOENT/EEXIST become their own errors)."""
    reply.opcode = Op.NAK
    if error == FtpError.FAIL_ERRNO and code == errno.ENOENT:
        error = FtpError.FILE_NOT_FOUND
    elif error == FtpError.FAIL_ERRNO and code == errno.EEXIST:
        error = FtpError.FILE_EXISTS
    if error == FtpError.FAIL_ERRNO:
        reply.data, reply.size = bytes((error, code & 0xFF)), 2
    else:
        reply.data, reply.size = bytes((error,)), 1


def _name_ok(req: Packet) -> bool:
    """`check_name_len`: size is the path length, or one more with a NUL in the last byte."""
    name_len = req.data.find(b"\0")
    name_len = DATA_LEN if name_len < 0 else name_len
    if req.size == 0:
        return False
    return name_len == req.size or (req.size - name_len == 1 and req.data[DATA_LEN - 1] == 0)


def _path(req: Packet) -> str:
    """The NUL-terminated path in the first 238 bytes (the last data byte is forced to 0)."""
    return req.data[:DATA_LEN - 1].split(b"\0", 1)[0].decode("latin-1")


def _dir_entry(name: str, size: int | None) -> bytes:
    """One listing entry, "F<name>\\t<size>" or "D<name>", with its terminating NUL."""
    text = f"D{name}" if size is None else f"F{name}\t{size}"
    return text.encode("latin-1") + b"\0"


def crc32_ardupilot(data: bytes, crc: int = 0) -> int:
    """ArduPilot's `crc_crc32`: the reflected CRC-32 table from seed `crc`, no final
    inversion (zlib's pre- and post-inversion cancelled)."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


class FtpServer:
    """The FTP server of one boat over `fs` (see the module docstring)."""

    def __init__(self, fs: FtpFilesystem, max_sessions: int = MAX_SESSIONS) -> None:
        self.fs = fs
        self.sessions = [_Session() for _ in range(max_sessions)]
        self.counters = FtpCounters()
        self._last: tuple[Hashable, Packet] | None = None

    def handle(self, payload: bytes, sender: Hashable, now_us: int) -> list[bytes]:
        """Reply payloads to one request payload from `sender` at sim time `now_us`."""
        self.counters.requests += 1
        req = Packet.parse(payload)
        for s in self.sessions:
            if s.last_send_us is not None and now_us - s.last_send_us > SESSION_KILL_TIMEOUT_US:
                s.close()
        out: list[Packet] = []
        if req.opcode == Op.RESET_SESSIONS:
            for s in self.sessions:
                if s.owner == sender:
                    s.close()
            reply = self._reply_to(req)
            reply.opcode = Op.ACK
            return self._sent(sender, [reply])
        session = self._session_for(sender, req, now_us)
        if session is None:
            reply = self._reply_to(req)
            _nak(reply, FtpError.NO_SESSIONS_AVAILABLE)
            self.counters.no_session += 1
            return self._sent(sender, [reply])
        last = self._last
        if (last is not None and last[0] == sender and last[1].session == req.session
                and (req.seq + 1) & 0xFFFF == last[1].seq):
            out = [last[1]]
        else:
            reply = self._reply_to(req)
            out = self._dispatch(session, req, reply, now_us)
        for reply in out:
            session.last_send_us = None if reply.req_opcode == Op.TERMINATE_SESSION else now_us
        return self._sent(sender, out)

    @staticmethod
    def _reply_to(req: Packet) -> Packet:
        return Packet((req.seq + 1) & 0xFFFF, req.session, Op.NONE, req_opcode=req.opcode)

    def _sent(self, sender: Hashable, replies: list[Packet]) -> list[bytes]:
        for reply in replies:
            self.counters.naks += reply.opcode == Op.NAK
        if replies and not (replies[-1].opcode == Op.NAK
                            and replies[-1].data[:1] == bytes((FtpError.NO_SESSIONS_AVAILABLE,))):
            self._last = (sender, replies[-1])
        return [r.pack() for r in replies]

    def _session_for(self, sender: Hashable, req: Packet, now_us: int) -> _Session | None:
        """The session of (sender, id), or a newly claimed one; None if all are busy."""
        for s in self.sessions:
            if s.owner == sender and s.session_id == req.session:
                return s

        def idle_us(s: _Session) -> float:
            return float("inf") if s.last_send_us is None else now_us - s.last_send_us

        oldest = max(self.sessions, key=idle_us)
        if idle_us(oldest) < SESSION_TIMEOUT_US:
            return None
        oldest.close()
        oldest.owner, oldest.session_id = sender, req.session
        return oldest

    def _dispatch(self, session: _Session, req: Packet, reply: Packet, now_us: int) -> list[Packet]:
        """Run one request on its session: the replies to send (empty for client ACK/NAKs)."""
        if req.size > DATA_LEN:
            _nak(reply, FtpError.INVALID_DATA_SIZE)
            return [reply]
        op = req.opcode
        if op in (Op.ACK, Op.NAK):
            return []
        if op == Op.BURST_READ_FILE:
            return self._burst_read(session, req, reply)
        if op == Op.NONE:
            reply.opcode = Op.ACK
        elif op == Op.TERMINATE_SESSION:
            session.close()
            reply.opcode = Op.ACK
        elif op == Op.LIST_DIRECTORY:
            self._list(req, reply)
        elif op == Op.OPEN_FILE_RO:
            self._open(session, req, reply, now_us)
        elif op == Op.READ_FILE:
            self._read(session, req, reply)
        elif op == Op.CALC_FILE_CRC32:
            self._crc(req, reply)
        elif op in (Op.OPEN_FILE_WO, Op.CREATE_FILE):
            if session.file is not None:
                _nak(reply, FtpError.FAIL)
            else:
                self._refuse_write(req, reply)
        elif op == Op.WRITE_FILE:
            # an open file here is open for reading
            _nak(reply, FtpError.FILE_NOT_FOUND if session.file is None else FtpError.FAIL)
        elif op in (Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY, Op.REMOVE_FILE):
            self._refuse_write(req, reply)
        elif op == Op.RENAME:
            self._rename(req, reply)
        else:  # TruncateFile and unknown opcodes, as ArduPilot
            _nak(reply, FtpError.FAIL)
        return [reply]

    @staticmethod
    def _refuse_write(req: Packet, reply: Packet) -> None:
        """Everything here is read-only: as ArduPilot's ROMFS backend, FailErrno EROFS."""
        if not _name_ok(req):
            _nak(reply, FtpError.INVALID_DATA_SIZE)
        else:
            _nak(reply, FtpError.FAIL_ERRNO, errno.EROFS)

    @staticmethod
    def _rename(req: Packet, reply: Packet) -> None:
        """Two NUL-separated paths filling `size` (or one byte less), else InvalidDataSize."""
        data = req.data
        len1 = data[:DATA_LEN - 2].find(b"\0")
        len1 = DATA_LEN - 2 if len1 < 0 else len1
        len2 = data[len1 + 1:].find(b"\0")
        len2 = DATA_LEN - (len1 + 1) if len2 < 0 else len2
        with_nul = req.size - (len1 + len2) == 2 and data[DATA_LEN - 1] == 0
        if data[len1] != 0 or (len1 + len2 + 1 != req.size and not with_nul) or req.size == 0:
            _nak(reply, FtpError.INVALID_DATA_SIZE)
        else:
            _nak(reply, FtpError.FAIL_ERRNO, errno.EROFS)

    def _list(self, req: Packet, reply: Packet) -> None:
        """ListDirectory: skip `offset` entries, then as many as fit (each followed by two
        NULs, as ArduPilot's snprintf packing leaves them); EOF past the last."""
        reply.offset = req.offset
        if not _name_ok(req):
            _nak(reply, FtpError.INVALID_DATA_SIZE)
            return
        path = _path(req)
        if len(path) > 1 and path.endswith("/"):
            path = path[:-1]
        try:
            entries = [_dir_entry(n, s) for n, s in self.fs.listdir(path)]
        except FsError as exc:
            _nak(reply, FtpError.FAIL_ERRNO, exc.errno)
            return
        remaining, i = req.offset, 0
        while remaining > 0:
            if i == len(entries):
                _nak(reply, FtpError.EOF)
                return
            if len(entries[i]) <= DATA_LEN:
                remaining -= 1
            i += 1
        data = bytearray(DATA_LEN)
        index = 0
        for entry in entries[i:]:
            if DATA_LEN - index < 3:
                continue
            if len(entry) + index >= DATA_LEN:
                break
            data[index:index + len(entry)] = entry
            index += len(entry) + 1
        if index == 0:
            _nak(reply, FtpError.EOF)
            return
        reply.opcode, reply.size, reply.data = Op.ACK, index, bytes(data)

    def _open(self, session: _Session, req: Packet, reply: Packet, now_us: int) -> None:
        """OpenFileRO: one file per session (a stale one, 3 s without a reply, is closed);
        the ACK's data is the file size (uint32)."""
        if (session.file is not None and session.last_send_us is not None
                and now_us - session.last_send_us > SESSION_TIMEOUT_US):
            session.close()
        if session.file is not None:
            _nak(reply, FtpError.FAIL)
            return
        if not _name_ok(req):
            _nak(reply, FtpError.INVALID_DATA_SIZE)
            return
        path = _path(req)
        try:
            size = self.fs.stat(path)
            session.file = self.fs.open(path)
        except FsError as exc:
            _nak(reply, FtpError.FAIL_ERRNO, exc.errno)
            return
        reply.opcode, reply.size, reply.data = Op.ACK, 4, struct.pack("<I", size & 0xFFFFFFFF)

    @staticmethod
    def _chunk(session: _Session, offset: int, size: int, reply: Packet) -> bytes | None:
        """Up to `size` bytes of the session's file at `offset`; None after NAKing `reply`
        (FAIL_ERRNO with the errno, or EOF past the end)."""
        try:
            data = session.file.read(offset, size)
        except FsError as exc:
            _nak(reply, FtpError.FAIL_ERRNO, exc.errno)
            return None
        if not data:
            _nak(reply, FtpError.EOF)
            return None
        return data

    def _read(self, session: _Session, req: Packet, reply: Packet) -> None:
        if session.file is None:
            _nak(reply, FtpError.FILE_NOT_FOUND)
            return
        data = self._chunk(session, req.offset, min(DATA_LEN, req.size), reply)
        if data is not None:
            reply.opcode, reply.offset, reply.size, reply.data = Op.ACK, req.offset, len(data), data

    def _burst_read(self, session: _Session, req: Packet, reply: Packet) -> list[Packet]:
        """BurstReadFile: packets of `size` bytes (0 = 239) from `offset` on, each with the
        next sequence number; burst_complete on a short packet (or the 2000th); then a NAK
        EOF (at the end offset after a short packet) unless the packet limit came first."""
        if session.file is None:
            _nak(reply, FtpError.FILE_NOT_FOUND)
            return [reply]
        max_read = req.size or DATA_LEN
        out: list[Packet] = []
        pos = req.offset
        for i in range(BURST_PACKETS_MAX):
            data = self._chunk(session, pos, max_read, reply)
            if data is None:
                break
            reply.opcode, reply.size, reply.data = Op.ACK, len(data), data
            reply.offset = req.offset + i * max_read
            reply.burst_complete = int(len(data) < max_read or i == BURST_PACKETS_MAX - 1)
            out.append(replace(reply))
            pos += len(data)
            if len(data) < max_read:
                reply.offset += len(data)
            reply.seq = (reply.seq + 1) & 0xFFFF
        if reply.opcode == Op.NAK:  # keeps the last packet's burst_complete, as ArduPilot's
            out.append(reply)
        return out

    def _crc(self, req: Packet, reply: Packet) -> None:
        """CalcFileCRC32 of the whole file, read in 64-byte blocks from a fresh open."""
        if not _name_ok(req):
            _nak(reply, FtpError.INVALID_DATA_SIZE)
            return
        try:
            file = self.fs.open(_path(req))
        except FsError as exc:
            _nak(reply, FtpError.FAIL_ERRNO, exc.errno)
            return
        crc, pos = 0, 0
        try:
            while block := file.read(pos, CRC_BLOCK):
                crc = crc32_ardupilot(block, crc)
                pos += len(block)
        except FsError as exc:
            _nak(reply, FtpError.FAIL_ERRNO, exc.errno)
            return
        finally:
            file.close()
        reply.opcode, reply.size, reply.data = Op.ACK, 4, struct.pack("<I", crc)
