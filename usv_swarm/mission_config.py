"""A mission scenario: the top level of a scenario YAML, as one frozen dataclass."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import sysid_of
from autopilot_sim.world import WorldConfig
from bridge.config import bounds
from bridge.dataplane import DataPlaneConfig
from bridge.link_classes import DataplaneLinkConfig, MavlinkLinkConfig, with_radio
from bridge.linkem import LinkModel
from bridge.mavlink_vehicle import GcsConfig
from swarm_planner.planner import PlannerConfig
from swarm_planner.tracking.tracker import TrackerConfig
from usv_swarm.external import ExternalBoat, external_sysids
from usv_swarm.faults import FaultEvent, check_faults

#: A mission addresses boats by MAVLink system id.
MAX_BOATS = 255
#: The longest mission, s of sim time (7 days): far beyond any experiment, and short enough
#: that the per-iteration record of a run stays within memory.
MAX_DURATION_S = 7 * 86400.0


@dataclass(frozen=True)
class MissionConfig:
    """A mission: the boats, the world, the planner and how they are connected (a scenario
    YAML's top level)."""

    name: str = "mission"
    #: One line saying what the scenario is for (`usv-swarm scenarios` lists it).
    description: str = ""
    seed: int = field(default=1, metadata=bounds(ge=0))
    duration_s: float = field(default=300.0, metadata=bounds(gt=0, le=MAX_DURATION_S))
    mode: Literal["central", "per_boat"] = "central"
    links: Literal["inprocess", "tcp"] = "inprocess"
    fleet: FleetConfig = FleetConfig(count=5)
    world: WorldConfig = WorldConfig()
    planner: PlannerConfig = PlannerConfig()
    gcs: GcsConfig = GcsConfig()
    dataplane: DataPlaneConfig = DataPlaneConfig()
    #: Per-boat planners forget a neighbour not heard from for this long.
    neighbour_timeout_s: float = field(default=3.0, metadata=bounds(gt=0))
    targets_from: Literal["tracks", "sensed_truth"] = "tracks"
    tracking: TrackerConfig = TrackerConfig()
    #: Per-boat mode: how often each boat shares its confirmed tracks.
    track_share_hz: float = field(default=1.0, metadata=bounds(gt=0))
    #: GOSPA cutoff c (m), order p = 2, alpha = 2.
    gospa_cutoff_m: float = field(default=20.0, metadata=bounds(gt=0))
    #: Real boats instead of simulated ones (then `fleet` only gives the frame's origin).
    external: tuple[ExternalBoat, ...] = ()
    #: External boats: how long to wait for GUIDED, armed and placed before starting, s.
    ready_timeout_s: float = field(default=120.0, metadata=bounds(gt=0))
    #: Emulated planner-boat MAVLink links: `up` (planner to boat) and `down`, each boat its
    #: own pair of emulators (streams `link/mavlink/<sysid>/up|down`); empty: ideal links.
    mavlink_link: MavlinkLinkConfig = MavlinkLinkConfig()
    #: Emulated radio links of the data plane (neighbour state, shared tracks, detections to
    #: the station), with range from the boats' true positions; empty: ideal links.
    dataplane_link: DataplaneLinkConfig = DataplaneLinkConfig()
    #: The swarm's radio, for whatever crosses it in this mode with no model of its own
    #: (`bridge.link_classes.with_radio`): one knob to sweep loss and latency fairly across
    #: central and per-boat planning.
    radio: LinkModel | None = None
    #: Faults on purpose, timed in sim time (`usv_swarm.faults`): planner crashes and
    #: restarts, boat reboots, GPS losses, radio outages, boats falling silent.
    faults: tuple[FaultEvent, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.fleet.resolved_boats())
        if not self.external and not 1 <= n <= MAX_BOATS:
            raise ValueError(f"fleet: a mission needs 1 to {MAX_BOATS} boats (MAVLink system ids), got {n}")
        check_faults(self.faults, self.mode, self.sysids(), self.duration_s, bool(self.external))

    def link_sections(self) -> tuple[MavlinkLinkConfig, DataplaneLinkConfig]:
        """The effective `mavlink_link` and `dataplane_link`, the radio filled in."""
        return with_radio(self.radio, self.mode == "central", self.mavlink_link, self.dataplane_link)

    def emulated_classes(self) -> list[str]:
        """The link classes some link emulates (empty: every link is ideal)."""
        mavlink, dataplane = self.link_sections()
        return mavlink.classes() + dataplane.classes()

    def ranged_links(self) -> bool:
        """Whether some emulated link has a range model: only then are the boats' positions
        recorded for the links (every other model ignores the distance)."""
        mavlink, dataplane = self.link_sections()
        return mavlink.ranged() or dataplane.ranged()

    def sysids(self) -> list[int]:
        """The boats' MAVLink system ids: external boats' own, else the simulated fleet's."""
        if self.external:
            return external_sysids(self.external)
        return [sysid_of(i) for i in range(len(self.fleet.resolved_boats()))]
