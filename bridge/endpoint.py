"""Parse the endpoint strings users paste into one typed description.

Accepted spellings (an unknown scheme is an error, never a guess):

=========================  =======================================  ======================
kind                       MAVSDK-style URL                         pymavlink / MAVProxy
=========================  =======================================  ======================
UDP, listen                ``udpin://0.0.0.0:14550``, ``udp://:14550``  ``udpin:0.0.0.0:14550``, ``udp:0.0.0.0:14550``
UDP, send to               ``udpout://127.0.0.1:14550``              ``udpout:127.0.0.1:14550``
TCP, connect               ``tcpout://127.0.0.1:5760``, ``tcp://…``  ``tcp:127.0.0.1:5760``
TCP, listen                ``tcpin://0.0.0.0:5760``                  ``tcpin:0.0.0.0:5760``
serial                     ``serial:///dev/ttyUSB0:57600``           ``/dev/ttyUSB0,57600``, ``/dev/ttyUSB0``
=========================  =======================================  ======================

As in MAVSDK and mavutil, plain ``udp`` listens and plain ``tcp`` connects out. Port 0 on a
listening endpoint asks the OS for a free port.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

EndpointKind = Literal["udp_listen", "udp_out", "tcp_client", "tcp_server", "serial"]

DEFAULT_SERIAL_BAUD = 57600

_SCHEMES: dict[str, EndpointKind] = {
    "udpin": "udp_listen",
    "udp": "udp_listen",
    "udpout": "udp_out",
    "tcp": "tcp_client",
    "tcpout": "tcp_client",
    "tcpin": "tcp_server",
}

_LISTENING = ("udp_listen", "tcp_server")


@dataclass(frozen=True)
class Endpoint:
    """Where a transport sends or listens. `device`/`baud` are set only for serial."""

    kind: EndpointKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def listens(self) -> bool:
        return self.kind in _LISTENING

    def url(self) -> str:
        """The MAVSDK-style spelling of this endpoint."""
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        scheme = {"udp_listen": "udpin", "udp_out": "udpout", "tcp_client": "tcpout",
                  "tcp_server": "tcpin"}[self.kind]
        return f"{scheme}://{self.host}:{self.port}"


class EndpointError(ValueError):
    """An endpoint string that cannot be understood."""

    #: The most of an endpoint string an error quotes (a hostile one can be megabytes).
    QUOTED_CHARS = 80

    def __init__(self, text: str, why: str) -> None:
        shown = text if len(text) <= self.QUOTED_CHARS else f"{text[:self.QUOTED_CHARS]}... ({len(text)} characters)"
        super().__init__(
            f"endpoint {shown!r}: {why}; expected e.g. udpin://0.0.0.0:14550, "
            "udpout:127.0.0.1:14550, tcp:127.0.0.1:5760, tcpin://0.0.0.0:5760 or "
            "serial:///dev/ttyUSB0:57600")


_SERIAL_PATH = re.compile(r"^(/dev/[^,:]+|COM\d+)(?:[,:](\d+))?$")


def parse_endpoint(text: str) -> Endpoint:
    """Parse one endpoint string (see module docstring for the accepted forms)."""
    if not isinstance(text, str) or not text.strip():
        raise EndpointError(str(text), "empty")
    s = text.strip()
    serial = _SERIAL_PATH.match(s)
    if serial:
        return _serial(text, serial.group(1), serial.group(2))
    if s.startswith("serial://"):
        rest = s[len("serial://"):]
        m = _SERIAL_PATH.match(rest)
        if not m:
            raise EndpointError(text, "serial URL needs a device like /dev/ttyUSB0[:baud]")
        return _serial(text, m.group(1), m.group(2))
    if "://" in s:
        scheme, rest = s.split("://", 1)
    elif ":" in s:
        scheme, rest = s.split(":", 1)
    else:
        raise EndpointError(text, "no scheme")
    kind = _SCHEMES.get(scheme.lower())
    if kind is None:
        raise EndpointError(text, f"unknown scheme {scheme!r}")
    host, port = _host_port(text, rest)
    if not host:
        if kind in _LISTENING:
            host = "0.0.0.0"
        else:
            raise EndpointError(text, "a sending endpoint needs a host")
    if port == 0 and kind not in _LISTENING:
        raise EndpointError(text, "a sending endpoint needs a port in 1..65535")
    return Endpoint(kind=kind, host=host, port=port)


def _host_port(text: str, rest: str) -> tuple[str, int]:
    if rest.startswith("["):
        host, sep, tail = rest[1:].partition("]")
        if not sep or not tail.startswith(":"):
            raise EndpointError(text, "IPv6 host needs [addr]:port")
        port_text = tail[1:]
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise EndpointError(text, "missing port")
    if not port_text.isdigit():
        raise EndpointError(text, f"port {port_text!r} is not a number")
    port = int(port_text)
    if not 0 <= port <= 65535:
        raise EndpointError(text, f"port {port} out of range 0..65535")
    return host, port


def _serial(text: str, device: str, baud_text: str | None) -> Endpoint:
    baud = int(baud_text) if baud_text else DEFAULT_SERIAL_BAUD
    if baud <= 0:
        raise EndpointError(text, f"baud must be > 0, got {baud}")
    return Endpoint(kind="serial", device=device, baud=baud)
