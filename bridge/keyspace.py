"""The data plane's key space (docs/dataplane.md).

    usv/<fleet>/<sysid>/state        neighbour state, one publisher per boat
    usv/<fleet>/<sysid>/detections   one detection batch per sensor scan
    usv/<fleet>/<sysid>/tracks       a boat's shared tracks
    usv/<fleet>/<sysid>/alive        liveliness token, held while the boat's session lives
    usv/<fleet>/sim/truth            ground truth, simulation only (metrics, never planners)

`<sysid>` is the boat's MAVLink system id (index + 1); in-process fleets larger than 255 keep
counting (the payload holds 16 bits). Wildcards follow Zenoh: `*` one chunk, `**` any number.
"""

from __future__ import annotations

import functools
import re

STREAMS = ("state", "detections", "tracks")
_FLEET = re.compile(r"[A-Za-z0-9_\-.]+")
_BOAT_KEY = re.compile(r"usv/([^/]+)/(\d+)/(state|detections|tracks|alive)")


def check_fleet(fleet: str) -> str:
    """A fleet name is one key chunk of letters, digits, `_`, `-` and `.`."""
    if not isinstance(fleet, str) or not _FLEET.fullmatch(fleet):
        raise ValueError(f"fleet name must be letters, digits, '_', '-' or '.', got {fleet!r}")
    return fleet


def boat_key(fleet: str, sysid: int | str, stream: str) -> str:
    """Key of `stream` of boat `sysid`; sysid "*" gives the every-boat wildcard."""
    if stream not in STREAMS and stream != "alive":
        raise ValueError(f"unknown stream {stream!r}, expected one of {(*STREAMS, 'alive')}")
    if sysid != "*" and (not isinstance(sysid, int) or not 0 < sysid <= 0xFFFF):
        raise ValueError(f"sysid must be 1..65535 or '*', got {sysid!r}")
    return f"usv/{check_fleet(fleet)}/{sysid}/{stream}"


def truth_key(fleet: str) -> str:
    return f"usv/{check_fleet(fleet)}/sim/truth"


@functools.lru_cache(maxsize=4096)  # a fleet's keys repeat every tick; hostile ones are bounded
def parse_boat_key(key: str) -> tuple[str, int, str] | None:
    """(fleet, sysid, stream) of a concrete boat key, None for any other key."""
    m = _BOAT_KEY.fullmatch(key)
    return (m.group(1), int(m.group(2)), m.group(3)) if m else None
