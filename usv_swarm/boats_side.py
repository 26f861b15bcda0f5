"""The boats' side of a mission: the simulated fleet (or the real boats), the world and its
sensors publishing on the data plane, and the truth-based part of the record."""

from __future__ import annotations

import dataclasses

import numpy as np

from autopilot_sim.modes import RoverMode
from autopilot_sim.sitl_host import SitlHost
from autopilot_sim.world import World
from autopilot_sim.world_publisher import WorldPublisher
from bridge.clock import LockstepClock
from bridge.dataplane import DataPlaneFactory
from bridge.geodesy import LocalTangentPlane
from bridge.rng import RngStreams
from swarm_planner.ports import BoatSpec
from usv_swarm.external import ExternalFleet
from usv_swarm.faults import BoatFaults, FaultMonitor, FaultSchedule
from usv_swarm.mission_config import MissionConfig
from usv_swarm.recorder import TruthRecorder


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


class BoatsSide:
    """Everything that is the boats': the SITL host (or the real boats), the world and its
    sensors publishing on the data plane, and the truth-based part of the record."""

    def __init__(self, cfg: MissionConfig, rng: RngStreams, factory: DataPlaneFactory, source: str,
                 base_port: int | None, record: bool, wrap_port=None) -> None:
        """`wrap_port` as `SitlHost`'s: what stands in front of each boat's TCP port."""
        self.cfg = cfg
        if cfg.external:
            plane = LocalTangentPlane(cfg.fleet.origin_lat_deg, cfg.fleet.origin_lon_deg, cfg.fleet.origin_alt_m)
            self.host = ExternalFleet(cfg.external, plane)
            self.sysids = list(self.host.sysids)
            world_cfg = dataclasses.replace(cfg.world, sensing=dataclasses.replace(
                cfg.world.sensing, radii_m=tuple(b.radius_m for b in cfg.external), radius_range_m=None))
            self.world = World(world_cfg, self.sysids, rng, source)
            self.specs = {s: BoatSpec(s, b.max_speed_mps, b.radius_m) for s, b in zip(self.sysids, cfg.external)}
            self.snapshot = self.host.snapshot
        else:
            self.host = SitlHost(cfg.fleet, cfg.seed, LockstepClock(), base_port=base_port, wrap_port=wrap_port)
            boats = self.host.boats
            self.sysids = [b.sysid for b in boats]
            self.world = World(cfg.world, self.sysids, rng, source)
            hulls = [b.hull_params() for b in cfg.fleet.resolved_boats()]
            self.specs = {b.sysid: BoatSpec(b.sysid, min(h.max_speed_mps, b.speed_default_mps()),
                                            float(self.world.sensors.radius_m[i]))
                          for i, (b, h) in enumerate(zip(boats, hulls))}
            self.snapshot = self.host.fleet.snapshot
        self.plane = factory.open_local()
        self.publisher = WorldPublisher(len(self.sysids), self.snapshot, self.world, self.plane, None)
        self.recorder = TruthRecorder(cfg.world.area, self.sysids, self.world.sensors.radius_m) if record else None
        self.period_us = int(round(cfg.planner.iteration_s * 1e6))
        self._next_us = 0
        self._turned = np.zeros(len(self.world.targets), dtype=bool)  # heading changes since the last iteration
        self.faults = self.monitor = None
        if cfg.faults and not cfg.external:  # real boats' faults are their own
            end_us = int(cfg.duration_s * 1e6)
            schedule = FaultSchedule(cfg.faults, end_us)
            self.faults = BoatFaults(schedule, self.host, self.publisher, self.sysids, cfg.mode == "central")
            self.monitor = FaultMonitor(schedule, end_us, self.host, self.sysids)

    def faults_report(self) -> list[dict]:
        """summary.json `faults`: the events, and the simulated boats' reactions."""
        if self.monitor is not None:
            return self.monitor.report()
        return [dataclasses.asdict(ev) for ev in self.cfg.faults]

    def settled(self) -> bool:
        """Every simulated boat GUIDED, armed and on the air: then nothing it tells a planner
        makes the planner answer at once (heartbeats of the same mode, positions), so the
        planners' lookahead holds (the processes deployment's clock protocol)."""
        return all(b.mode == RoverMode.GUIDED and b.armed and b.transmitting for b in self.host.boats)

    def after_step(self, now_us: int) -> None:
        if self.faults is not None:
            self.faults.apply(now_us)
        self.publisher.step(now_us)
        if self.publisher.truth_changed:
            self._turned |= self.world.targets.turned
        if self.monitor is not None:
            self.monitor.sample(now_us)
        if now_us >= self._next_us:
            self._next_us = now_us + self.period_us
            if self.recorder is not None:
                snap, truth = self.snapshot(), self.world.truth(now_us)
                self.recorder.iteration(now_us / 1e6, snap.true_ne_m, snap.velocity_ne_mps, truth.target_id,
                                        truth.pos_ne_m, truth.vel_ne_mps, self._turned, snap.yaw_rad)
            self._turned = np.zeros_like(self._turned)


