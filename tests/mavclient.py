"""A minimal pymavlink client over a real socket, driven from a lock-step test loop.

Frames are packed and parsed by pymavlink itself (not by usv-swarm's codec), so the tests
check the simulator against the reference implementation.
"""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class MavClient:
    def __init__(self, sock: socket.socket, peer=None, sysid: int = 255, compid: int = 190) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.peer = peer
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self.received: list = []

    @classmethod
    def tcp(cls, port: int, **kw) -> MavClient:
        s = socket.create_connection(("127.0.0.1", port), timeout=2)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(s, **kw)

    @classmethod
    def udp_listen(cls, **kw) -> MavClient:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        return cls(s, **kw)

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def send_raw(self, data: bytes) -> None:
        if self.sock.type == socket.SOCK_DGRAM:
            self.sock.sendto(data, self.peer)
        else:
            self.sock.sendall(data)

    def send(self, msg) -> None:
        self.send_raw(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def poll(self) -> list:
        new = []
        while True:
            try:
                if self.sock.type == socket.SOCK_DGRAM:
                    data, addr = self.sock.recvfrom(65536)
                    self.peer = self.peer or addr
                else:
                    data = self.sock.recv(65536)
                    if not data:
                        break
            except (BlockingIOError, InterruptedError):
                break
            msgs = self.mav.parse_buffer(data) or []
            new.extend(m for m in msgs if m.get_type() != "BAD_DATA")
        self.received.extend(new)
        return new

    def of_type(self, name: str) -> list:
        return [m for m in self.received if m.get_type() == name]

    def clear(self) -> None:
        self.received.clear()

    def close(self) -> None:
        self.sock.close()


def run_until(host, clients, done, timeout_s: float) -> bool:
    """Step the host in sim time, polling the clients each tick, until `done()`."""
    end = host.now_us + int(timeout_s * 1e6)
    while host.now_us < end:
        for c in clients:
            c.poll()
        if done():
            return True
        host.step()
    for c in clients:
        c.poll()
    return done()
