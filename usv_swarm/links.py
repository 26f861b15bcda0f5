"""How a mission's parts are linked: each boat's MAVLink link as the planner's GCS end
(logged to a tlog when recording), behind its emulated radio link if the scenario has one,
and the emulated data-plane links each receiver hears over."""

from __future__ import annotations

from pathlib import Path

from bridge.geodesy import LocalTangentPlane
from bridge.link_accounting import LinkEntry
from bridge.link_classes import DataplaneLinkConfig, MavlinkLinkConfig
from bridge.linkem import EmulatedTransport, LinkEmulator
from bridge.mavlink_link import FrameSplitter, MavlinkLink
from bridge.mavlink_vehicle import GcsLink
from bridge.recording import RecordingLink, TlogWriter
from bridge.rng import RngStreams
from bridge.stream_links import RadioPositions, StreamLinks
from usv_swarm.mission_config import MissionConfig


def emulate_mavlink(links: MavlinkLinkConfig, transport, sysid: int, seed: int, now_us,
                    positions: RadioPositions, directions: tuple[str, ...] = ("up", "down"),
                    at: str = "planner") -> tuple[object, list[LinkEntry]]:
    """Boat `sysid`'s transport behind its emulated MAVLink link (frame by frame, streams
    `link/mavlink/<sysid>/up|down`, range to the station), and the link's entries; the
    transport itself when the `directions` emulated here are ideal. The planner's end (`at`)
    sends up and receives down, the boat's end the other way round (the processes deployment
    emulates the uplink there, so a frame the radio holds needs no planner to release it)."""
    rng = RngStreams(seed)
    ems = {d: LinkEmulator(m, rng.stream(f"link/mavlink/{sysid}/{d}"))
           for d in directions if (m := links.model(d, sysid)) is not None}
    if not ems:
        return transport, []
    outbound, inbound = (ems.get("up"), ems.get("down")) if at == "planner" else (ems.get("down"), ems.get("up"))
    wrapped = EmulatedTransport(transport, outbound, inbound, now_us, lambda: positions.distance_m(sysid, None),
                                split=FrameSplitter())
    entries = [(f"mavlink_{d}", *((None, sysid) if d == "up" else (sysid, None)), em) for d, em in ems.items()]
    return wrapped, entries


def stream_links_for(links: DataplaneLinkConfig, seed: int, now_us, positions: RadioPositions, opened: list):
    """`links_for(receiver)` of a planner side: the emulated data-plane links a receiver
    hears over (None when every stream is ideal), each appended to `opened`."""
    def links_for(receiver: int | None) -> StreamLinks | None:
        if not links.classes():
            return None
        sl = StreamLinks(links, receiver, RngStreams(seed), now_us, positions.distance_m)
        opened.append(sl)
        return sl
    return links_for


def gcs_link(cfg: MissionConfig, transport, sysid: int, plane: LocalTangentPlane, record_dir: Path | None,
             unix_us) -> GcsLink:
    """The planner's end of boat `sysid`'s MAVLink link, logged to a tlog when recording."""
    link = MavlinkLink(transport, f"gcs/boat{sysid}")
    if record_dir is not None:
        link = RecordingLink(link, TlogWriter(Path(record_dir) / "mavlink" / f"boat{sysid}.tlog"), unix_us)
    return GcsLink(link, plane, cfg.gcs)


