"""The in-process lock-step mission: simulated boats, world, planner(s), wired together.

This module is a composition root: it joins `autopilot_sim` (boats, world) and
`swarm_planner` (planners), which never import each other. Every planner-boat exchange is real
MAVLink 2 bytes, over in-process links (the default) or over TCP on loopback (`links: tcp`,
the code path a real ArduPilot endpoint takes). Neighbour state goes over the data plane
(in-process bus by default, Zenoh when configured).

Boats publish their detections on the data plane; the planner's targets are the confirmed
tracks of a `CentralPicture` (central mode) or of each boat's own `BoatPicture` with its
neighbours' shared tracks fused in (per-boat mode). `targets_from: sensed_truth` replaces the
tracker with an oracle (a target's true position, once any boat has sensed it) to study the
planner alone. Tracking quality (GOSPA and its parts, id switches, time to the first track of
each target) is scored against the truth every planner iteration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import SERIAL0, SitlHost
from autopilot_sim.world import World, WorldConfig
from autopilot_sim.world_publisher import WorldPublisher
from bridge.clock import LockstepClock
from bridge.config import bounds
from bridge.dataplane import DataPlaneConfig, DataPlaneFactory
from bridge.endpoint import parse_endpoint
from bridge.mavlink_link import MavlinkLink
from bridge.mavlink_vehicle import GcsConfig, GcsLink
from bridge.net import TcpClientTransport
from bridge.rng import RngStreams
from bridge.transport import InProcessTransport
from swarm_planner.central import CentralPlanner
from swarm_planner.per_boat import BoatPlanner
from swarm_planner.planner import PlannerConfig, SwarmPlanner
from swarm_planner.ports import BoatSpec, TargetSource
from swarm_planner.tracking.metrics import TrackScorer
from swarm_planner.tracking.picture import BoatPicture, CentralPicture
from swarm_planner.tracking.tracker import TrackerConfig

MAX_BOATS = 255


@dataclass(frozen=True)
class MissionConfig:
    """A mission: the boats, the world, the planner and how they are connected."""

    seed: int = field(default=1, metadata=bounds(ge=0))
    duration_s: float = field(default=300.0, metadata=bounds(gt=0))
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


class SensedTruth:
    """Target estimates before a tracker: the truth of every target some boat has sensed."""

    def __init__(self, world: World, boats_ne_m) -> None:
        self.world = world
        self._boats_ne_m = boats_ne_m
        self.known = np.zeros(len(world.targets), dtype=bool)

    def update(self) -> None:
        boats = self._boats_ne_m()
        targets = self.world.targets.pos_ne_m
        d = np.linalg.norm(boats[:, None, :] - targets[None, :, :], axis=2)
        self.known |= np.any(d <= self.world.sensors.radius_m[:, None], axis=0)

    def estimates(self, now_us: int, viewer_sysid: int | None = None) -> np.ndarray:
        return self.world.targets.pos_ne_m[self.known]


class Mission:
    """Step with `step()`; sim time in `now_us`."""

    def __init__(self, cfg: MissionConfig, targets: TargetSource | None = None, source: str = "mission") -> None:
        self.cfg = cfg
        rng = RngStreams(cfg.seed)
        if len(cfg.fleet.resolved_boats()) > MAX_BOATS:
            raise ValueError(f"{source}: a mission addresses boats by MAVLink sysid: at most {MAX_BOATS} boats")
        self.host = SitlHost(cfg.fleet, cfg.seed, LockstepClock(), base_port=0 if cfg.links == "tcp" else None,
                             source=f"{source}: fleet")
        boats = self.host.boats
        self.sysids = [b.sysid for b in boats]
        self.world = World(cfg.world, self.sysids, rng, source)
        self.links = [self._link(i) for i in range(len(boats))]
        hulls = [b.hull_params() for b in cfg.fleet.resolved_boats()]
        self.specs = {b.sysid: BoatSpec(b.sysid, min(h.max_speed_mps, b.speed_default_mps()),
                                        float(self.world.sensors.radius_m[i]))
                      for i, (b, h) in enumerate(zip(boats, hulls))}
        self.sensed = SensedTruth(self.world, self.true_positions)
        area = cfg.world.area
        self.dataplane = DataPlaneFactory(cfg.dataplane)
        self.world_publisher = WorldPublisher(self.host.fleet, self.world, self.dataplane.open(), None)
        self.pictures: dict[int | None, CentralPicture | BoatPicture] = {}
        if cfg.mode == "central":
            if targets is None and cfg.targets_from == "tracks":
                self.pictures[None] = CentralPicture(self.dataplane.open(), cfg.tracking)
            source = targets or self.pictures.get(None) or self.sensed
            self.central = CentralPlanner(self.links, SwarmPlanner(cfg.planner, area, self.sysids, rng),
                                          self.specs, source)
            self.boat_planners: list[BoatPlanner] = []
        else:
            self.central = None
            self.boat_planners = []
            for link, s in zip(self.links, self.sysids):
                plane = self.dataplane.open()
                if targets is None and cfg.targets_from == "tracks":
                    self.pictures[s] = BoatPicture(plane, s, cfg.tracking, cfg.track_share_hz, cfg.neighbour_timeout_s)
                source = targets or self.pictures.get(s) or self.sensed
                self.boat_planners.append(BoatPlanner(
                    link, self.specs[s], plane, SwarmPlanner(cfg.planner, area, self.sysids, rng, f"planner/{s}"),
                    source, cfg.dataplane.state_rate_hz, cfg.neighbour_timeout_s))
        self.scorers = {k: TrackScorer(cfg.gospa_cutoff_m) for k in self.pictures}
        self._score_period_us = int(round(cfg.planner.iteration_s * 1e6))
        self._next_score_us = 0
        self.host.tick_hooks.append(self._tick)
        self.killed: set[int] = set()

    def _link(self, i: int) -> GcsLink:
        if self.cfg.links == "tcp":
            _, url = self.host.endpoints[i]
            transport = TcpClientTransport(parse_endpoint(url))
        else:
            boat_end, transport = InProcessTransport.pair()
            self.host.attach(i, boat_end, SERIAL0)
        return GcsLink(MavlinkLink(transport, f"gcs/boat{i + 1}"), self.host.plane, self.cfg.gcs)

    @property
    def now_us(self) -> int:
        return self.host.now_us

    def true_positions(self) -> np.ndarray:
        dyn = self.host.fleet.dyn
        return np.stack([dyn.north_m, dyn.east_m], axis=1)

    def _tick(self, now_us: int) -> None:
        self.world_publisher.step(now_us)
        self.sensed.update()
        for key, picture in self.pictures.items():
            if key not in self.killed:
                picture.step(now_us)
        if self.central is not None:
            self.central.step(now_us)
        for p in self.boat_planners:
            if p.sysid not in self.killed:
                p.step(now_us)
        if self.scorers and now_us >= self._next_score_us:
            self._next_score_us = now_us + self._score_period_us
            self._score(now_us)

    def _score(self, now_us: int) -> None:
        truth = self.world.truth(now_us)
        for key, scorer in self.scorers.items():
            if key in self.killed:
                continue
            picture = self.pictures[key]
            if isinstance(picture, CentralPicture):
                ids, x, _ = picture.tracks(now_us)
            else:  # a fused picture has no track ids of its own: rows stand in (no switch count)
                x = picture.tracks(now_us)[0]
                ids = np.arange(len(x))
            scorer.score(now_us, truth.target_id, truth.pos_ne_m, ids, x[:, :2])

    def tracking_metrics(self) -> dict:
        """Mean GOSPA (and over boats' own pictures in per-boat mode), id switches, and the
        sim time of each target's first track (the earliest over pictures)."""
        if not self.scorers:
            return {}
        scorers = list(self.scorers.values())
        first: dict[int, int] = {}
        for sc in scorers:
            for t, us in sc.first_track_us.items():
                first[t] = min(us, first.get(t, us))
        return {"gospa_mean_m": float(np.mean([np.mean(sc.gospa) for sc in scorers if sc.gospa])),
                "id_switches": int(sum(sc.switches for sc in scorers)),
                "first_track_s": {t: us / 1e6 for t, us in sorted(first.items())},
                "targets_never_tracked": int(len(self.world.targets) - len(first))}

    def step(self) -> None:
        self.host.step()

    def run_for(self, seconds: float) -> None:
        self.host.run_for(seconds)

    def run_until(self, done, timeout_s: float) -> bool:
        return self.host.run_until(done, timeout_s)

    def kill_boat(self, sysid: int) -> None:
        """The boat's autopilot goes silent (its links close), as a boat lost at sea; in
        per-boat mode its planner dies with it."""
        self.host.detach(self.sysids.index(sysid))
        self.killed.add(sysid)
        for p in self.boat_planners:
            if p.sysid == sysid:
                p.plane.close()

    def vehicles(self):
        """The planner side's view of every boat (MavlinkVehicle), by sysid."""
        return {v.sysid: v for link in self.links for v in link.vehicles.values()}

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.host.close()
        self.dataplane.close()
