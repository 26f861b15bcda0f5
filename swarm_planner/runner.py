"""The in-process lock-step mission: simulated boats, world, planner(s), wired together.

This module is a composition root: it joins `autopilot_sim` (boats, world) and
`swarm_planner` (planners), which never import each other. Every planner-boat exchange is real
MAVLink 2 bytes, over in-process links (the default) or over TCP on loopback (`links: tcp`,
the code path a real ArduPilot endpoint takes). Neighbour state goes over the data plane
(in-process bus by default, Zenoh when configured).

Until the tracker lands, targets are known to the planner through `SensedTruth`: a target's
true position becomes available once any boat has had it within sensing range.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import SERIAL0, SitlHost
from autopilot_sim.world import World, WorldConfig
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
        self.targets = targets if targets is not None else self.sensed
        area = cfg.world.area
        self.dataplane: DataPlaneFactory | None = None
        if cfg.mode == "central":
            self.central = CentralPlanner(self.links, SwarmPlanner(cfg.planner, area, self.sysids, rng),
                                          self.specs, self.targets)
            self.boat_planners: list[BoatPlanner] = []
        else:
            self.central = None
            self.dataplane = DataPlaneFactory(cfg.dataplane)
            self.boat_planners = [
                BoatPlanner(link, self.specs[s], self.dataplane.open(),
                            SwarmPlanner(cfg.planner, area, self.sysids, rng, f"planner/{s}"), self.targets,
                            cfg.dataplane.state_rate_hz, cfg.neighbour_timeout_s)
                for link, s in zip(self.links, self.sysids)]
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
        fleet = self.host.fleet
        self.world.step(now_us, self.true_positions(), np.stack([fleet.est_n_m, fleet.est_e_m], axis=1))
        self.sensed.update()
        if self.central is not None:
            self.central.step(now_us)
        for p in self.boat_planners:
            if p.sysid not in self.killed:
                p.step(now_us)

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
        if self.dataplane is not None:
            self.dataplane.close()
