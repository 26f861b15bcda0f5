"""The simulated world the boats sense: operating area, targets and sensors, stepped together.

The world is driven by the fleet's true positions (from the hull model, or from real boats'
reports when the boats are external) and by sim time in integer microseconds: targets move
once per `step_s`, sensors scan at their own rate, and ground truth is available for metrics
only (`truth`), never to planners.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot_sim.sensors import SensingConfig, Sensors
from autopilot_sim.targets import TargetConfig, Targets
from bridge.area import AreaConfig
from bridge.config import ConfigError, bounds
from bridge.payload import DetectionBatch, TruthBatch
from bridge.rng import RngStreams


@dataclass(frozen=True)
class WorldConfig:
    """The `world:` section of a scenario. Targets are the explicit `targets` list followed
    by `target_count` more built from `target_defaults` (positions and headings drawn)."""

    area: AreaConfig = AreaConfig()
    #: One planner iteration: targets move once per step, K in `turn_every_steps` counts these.
    step_s: float = field(default=1.0, metadata=bounds(ge=0.001, le=3600))
    targets: tuple[TargetConfig, ...] = ()
    target_count: int = field(default=0, metadata=bounds(ge=0, le=10000))
    target_defaults: TargetConfig = TargetConfig()
    sensing: SensingConfig = SensingConfig()

    def resolved_targets(self) -> tuple[TargetConfig, ...]:
        return self.targets + (self.target_defaults,) * self.target_count


class World:
    """Targets and sensors of one run."""

    def __init__(self, cfg: WorldConfig, sysids: list[int], rng: RngStreams,
                 source: str = "world") -> None:
        self.cfg = cfg
        self.step_us = int(round(cfg.step_s * 1e6))
        try:
            self.targets = Targets(cfg.resolved_targets(), cfg.area, cfg.step_s, rng)
        except ValueError as exc:
            raise ConfigError(source, "world.targets", str(exc)) from None
        radii = cfg.sensing.radii_for(len(sysids), rng, source)
        self.sensors = Sensors(cfg.sensing.sensor, radii, sysids, rng)
        self._next_step_us = self.step_us
        self.truth_changed = True

    @property
    def next_event_us(self) -> int:
        """The earliest sim time at which `step` moves targets, scans or releases a batch:
        a step before it changes nothing and returns nothing."""
        return min(self._next_step_us, self.sensors.next_event_us)

    def step(self, now_us: int, boats_true_ne_m: np.ndarray,
             boats_reported_ne_m: np.ndarray) -> list[DetectionBatch]:
        """Move targets whose step is due, scan; return the detection batches released now.
        `truth_changed` tells whether targets moved in this call."""
        self.truth_changed = False
        while now_us >= self._next_step_us:
            self.targets.step(boats_true_ne_m)
            self._next_step_us += self.step_us
            self.truth_changed = True
        return self.sensors.step(now_us, boats_true_ne_m, boats_reported_ne_m, self.targets.pos_ne_m)

    def truth(self, now_us: int) -> TruthBatch:
        """Ground truth for metrics (simulation only)."""
        t = self.targets
        return TruthBatch(now_us, np.arange(len(t), dtype=np.uint16), t.pos_ne_m.copy(), t.vel_ne_mps.copy())
