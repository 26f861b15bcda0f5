"""Which link model each emulated link of a scenario gets: one model per link class, and
per-boat overrides.

Link classes are the planner-boat MAVLink link in each direction (`mavlink_link.up`: planner
to boat, `.down`: boat to planner) and the data plane's streams heard over the boats' radios
(`dataplane_link.state`, `.tracks`, `.detections`). A class left empty is an ideal link.

An override names a boat, a class and a model; it replaces the class's model on every link of
that class to or from the boat (when both ends of a boat-boat link have one, the sender's
wins: it is the sender's radio that transmits). An override may degrade a class that is ideal
for everyone else.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from bridge.config import bounds
from bridge.linkem import LinkModel

MavlinkClass = Literal["up", "down"]
StreamClass = Literal["state", "tracks", "detections"]
MAVLINK_CLASSES = ("up", "down")
STREAM_CLASSES = ("state", "tracks", "detections")


@dataclass(frozen=True)
class LinkOverride:
    """Boat `sysid`'s own model for link class `link`."""

    sysid: int = field(metadata=bounds(ge=1, le=255))
    link: Literal["up", "down", "state", "tracks", "detections"]
    model: LinkModel


def _resolve(default: LinkModel | None, overrides: tuple[LinkOverride, ...], link: str,
             sender: int | None, receiver: int | None) -> LinkModel | None:
    mine = {o.sysid: o.model for o in overrides if o.link == link}
    for end in (sender, receiver):
        if end in mine:
            return mine[end]
    return default


def _check_overrides(overrides: tuple[LinkOverride, ...], allowed: tuple[str, ...], section: str) -> None:
    seen = set()
    for o in overrides:
        if o.link not in allowed:
            raise ValueError(f"{section}.overrides: link {o.link!r} (boat {o.sysid}) is not one of {', '.join(allowed)}")
        if (o.sysid, o.link) in seen:
            raise ValueError(f"{section}.overrides: boat {o.sysid} has two models for link {o.link!r}")
        seen.add((o.sysid, o.link))


def _classes(section, names: tuple[str, ...]) -> list[str]:
    """The classes of `names` that have a model or some boat's override in `section`."""
    return [n for n in names if getattr(section, n) is not None or any(o.link == n for o in section.overrides)]


def _ranged(section, names: tuple[str, ...]) -> bool:
    """Whether some model of `section` (a class's, or a boat's override) has a range: only
    then does any link need the distance between its ends."""
    models = [getattr(section, n) for n in names] + [o.model for o in section.overrides]
    return any(m is not None and m.ranged for m in models)


@dataclass(frozen=True)
class MavlinkLinkConfig:
    """The `mavlink_link:` section: every boat's planner-boat MAVLink link, each direction on
    its own emulator (RNG streams `link/mavlink/<sysid>/up|down`). The station end sits at
    `dataplane_link.station_ne_m` for range models."""

    up: LinkModel | None = None
    down: LinkModel | None = None
    overrides: tuple[LinkOverride, ...] = ()

    def __post_init__(self) -> None:
        _check_overrides(self.overrides, MAVLINK_CLASSES, "mavlink_link")

    def model(self, direction: MavlinkClass, sysid: int) -> LinkModel | None:
        default = self.up if direction == "up" else self.down
        return _resolve(default, self.overrides, direction, sysid, None)

    def classes(self) -> list[str]:
        """The accounting classes (`mavlink_up`, `mavlink_down`) that some boat emulates."""
        return [f"mavlink_{d}" for d in _classes(self, MAVLINK_CLASSES)]

    def ranged(self) -> bool:
        """Whether some boat's link has a range model (needs the boat-station distance)."""
        return _ranged(self, MAVLINK_CLASSES)


@dataclass(frozen=True)
class DataplaneLinkConfig:
    """The `dataplane_link:` section: the radio links the data plane's streams cross, from
    the publishing boat to each receiver - another boat's planner (per-boat mode: neighbour
    state, shared tracks) or the station (central mode: detections), which sits at
    `station_ne_m` in the fleet's frame. A boat's own detections reach its own planner on
    board, unemulated; the simulation-only truth stream is never emulated."""

    state: LinkModel | None = None
    tracks: LinkModel | None = None
    detections: LinkModel | None = None
    station_ne_m: tuple[float, float] = (0.0, 0.0)
    overrides: tuple[LinkOverride, ...] = ()

    def __post_init__(self) -> None:
        _check_overrides(self.overrides, STREAM_CLASSES, "dataplane_link")

    def model(self, stream: str, sender: int, receiver: int | None) -> LinkModel | None:
        """The model of `stream` from boat `sender` to `receiver` (None: the station)."""
        if stream not in STREAM_CLASSES or sender == receiver:
            return None
        return _resolve(getattr(self, stream), self.overrides, stream, sender, receiver)

    def classes(self) -> list[str]:
        """The streams that some link emulates."""
        return _classes(self, STREAM_CLASSES)

    def ranged(self) -> bool:
        """Whether some link has a range model (needs the distances between boats)."""
        return _ranged(self, STREAM_CLASSES)


def with_radio(radio: LinkModel | None, central: bool, mavlink: MavlinkLinkConfig,
               dataplane: DataplaneLinkConfig) -> tuple[MavlinkLinkConfig, DataplaneLinkConfig]:
    """The link sections with the swarm's `radio` model filled into every class that crosses
    the radio in this deployment and has no model of its own. Central: the planner-boat
    MAVLink links (both directions) and detections to the station; per boat: neighbour
    state and shared tracks between boats (a per-boat planner talks to its own autopilot
    on board)."""
    if radio is None:
        return mavlink, dataplane
    if central:
        return (dataclasses.replace(mavlink, up=mavlink.up or radio, down=mavlink.down or radio),
                dataclasses.replace(dataplane, detections=dataplane.detections or radio))
    return mavlink, dataclasses.replace(dataplane, state=dataplane.state or radio, tracks=dataplane.tracks or radio)
