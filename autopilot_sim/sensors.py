"""Range-limited, noisy target sensors on every boat, with false alarms.

Per scan (every 1/`scan_rate_hz` s) each boat sees each target within its `radius_m` with
probability pd(r) = pd_at_zero_range + (pd_at_radius - pd_at_zero_range) r / radius_m, and
never beyond. A detection is measured from the boat's *true* position but reported with the
position the boat believes (its GPS estimate), as a real radar's plot would be:

- `position`: z = reported boat position + (target - true boat) + N(0, sigma^2 I), R = sigma^2 I;
- `range_bearing`: z = (range + N(0, sr^2), bearing + N(0, sb^2)), bearing clockwise from north
  in radians, R = diag(sr^2, sb^2).

False alarms: Poisson(`clutter_per_scan`) per scan, uniform over the sensed disc, reported
with the same covariance. Detections carry no target identity and come out in random order
per scan; a batch is released `latency_s` after its scan, stamped with the scan time.

Draws come from streams per (boat, target) pair (`boat/<i>/sensor/target/<j>`) and per boat
for clutter and for the order of a batch (`boat/<i>/sensor/clutter`, `.../order`); a pair's stream advances only on scans in
which the target is within range, so adding a boat or a target leaves every other pair's
draws unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import ConfigError, bounds
from bridge.payload import DetectionBatch, MeasurementModel
from bridge.rng import RngStreams

#: The largest sensing radius a scenario may give (m): batches carry it as a float32.
MAX_RADIUS_M = 10_000.0


@dataclass(frozen=True)
class SensorConfig:
    """One boat's sensor (the fleet default; radii can vary per boat, see `SensingConfig`)."""

    radius_m: float = field(default=50.0, metadata=bounds(gt=0, le=MAX_RADIUS_M))
    pd_at_zero_range: float = field(default=0.95, metadata=bounds(ge=0, le=1))
    pd_at_radius: float = field(default=0.95, metadata=bounds(ge=0, le=1))
    measurement: Literal["position", "range_bearing"] = "position"
    position_sigma_m: float = field(default=2.0, metadata=bounds(ge=0.001, le=10_000))
    range_sigma_m: float = field(default=2.0, metadata=bounds(ge=0.001, le=10_000))
    bearing_sigma_deg: float = field(default=2.0, metadata=bounds(ge=0.001, le=180))
    clutter_per_scan: float = field(default=0.0, metadata=bounds(ge=0, le=1000))
    scan_rate_hz: float = field(default=2.0, metadata=bounds(ge=0.001, le=50))
    latency_s: float = field(default=0.0, metadata=bounds(ge=0, le=3600))


@dataclass(frozen=True)
class SensingConfig:
    """Sensors of the fleet (the `world.sensing` section). Heterogeneous fleets give one
    radius per boat (`radii_m`) or a range each boat's radius is drawn from uniformly
    (`radius_range_m`, stream `boat/<i>/sensor/radius`); otherwise `sensor.radius_m`."""

    sensor: SensorConfig = SensorConfig()
    radii_m: tuple[float, ...] = ()
    radius_range_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if any(not 0 < r <= MAX_RADIUS_M for r in self.radii_m):
            raise ValueError(f"radii_m must all be in (0, {MAX_RADIUS_M:g}] m, got {list(self.radii_m)}")
        if self.radii_m and self.radius_range_m is not None:
            raise ValueError("give radii_m or radius_range_m, not both")
        if self.radius_range_m is not None and not 0 < self.radius_range_m[0] <= self.radius_range_m[1] <= MAX_RADIUS_M:
            raise ValueError(f"radius_range_m must be [low, high] with 0 < low <= high <= {MAX_RADIUS_M:g}, got "
                             f"{list(self.radius_range_m)}")

    def radii_for(self, n_boats: int, rng: RngStreams, source: str = "world",
                  path: str = "world.sensing") -> np.ndarray:
        """Each boat's sensing radius, m."""
        if self.radii_m:
            if len(self.radii_m) != n_boats:
                raise ConfigError(source, f"{path}.radii_m",
                                  f"needs one radius per boat ({n_boats}), got {len(self.radii_m)}")
            return np.array(self.radii_m, dtype=float)
        if self.radius_range_m is not None:
            lo, hi = self.radius_range_m
            return np.array([rng.stream(f"boat/{i}/sensor/radius").uniform(lo, hi) for i in range(n_boats)])
        return np.full(n_boats, self.sensor.radius_m)


class Sensors:
    """The fleet's sensors; `scan` produces the batches of boats whose scan is due."""

    def __init__(self, cfg: SensorConfig, radii_m: np.ndarray, sysids: list[int], rng: RngStreams) -> None:
        self.cfg = cfg
        self.radius_m = np.asarray(radii_m, dtype=float)
        self.sysids = list(sysids)
        self._rng = rng
        n = len(self.radius_m)
        self.period_us = int(round(1e6 / cfg.scan_rate_hz))
        self.latency_us = int(round(cfg.latency_s * 1e6))
        self._next_scan_us = 0
        self._pair_rngs: dict[tuple[int, int], np.random.Generator] = {}
        self._clutter_rngs = [rng.stream(f"boat/{i}/sensor/clutter") for i in range(n)]
        self._order_rngs = [rng.stream(f"boat/{i}/sensor/order") for i in range(n)]
        self._pending: list[tuple[int, DetectionBatch]] = []
        self.model = (MeasurementModel.POSITION_NE if cfg.measurement == "position"
                      else MeasurementModel.RANGE_BEARING)
        if self.model == MeasurementModel.POSITION_NE:
            self.cov = np.diag([cfg.position_sigma_m ** 2] * 2)
        else:
            self.cov = np.diag([cfg.range_sigma_m ** 2, math.radians(cfg.bearing_sigma_deg) ** 2])
        self._sigma = np.sqrt(np.diag(self.cov))

    def pd(self, i: int, range_m: float) -> float:
        """Probability that boat i detects a target at `range_m` (0 beyond its radius, or for
        a range that is no number). Python floats: it is asked once per boat and target in
        range, every scan, where numpy's fixed cost per call would dominate."""
        c = self.cfg
        radius = float(self.radius_m[i])
        if not range_m <= radius:
            return 0.0
        return c.pd_at_zero_range + (c.pd_at_radius - c.pd_at_zero_range) * range_m / radius

    def _pair(self, i: int, j: int) -> np.random.Generator:
        key = (i, j)
        r = self._pair_rngs.get(key)
        if r is None:
            r = self._pair_rngs[key] = self._rng.stream(f"boat/{i}/sensor/target/{j}")
        return r

    @property
    def next_event_us(self) -> int:
        """The earliest sim time at which `step` scans or releases a batch (pending batches
        wait one fixed latency each, so the first one is the earliest)."""
        return min(self._next_scan_us, self._pending[0][0]) if self._pending else self._next_scan_us

    def step(self, now_us: int, boats_true_ne_m: np.ndarray, boats_reported_ne_m: np.ndarray,
             targets_ne_m: np.ndarray) -> list[DetectionBatch]:
        """Scan if due at `now_us`; return the batches whose latency has elapsed."""
        if now_us >= self._next_scan_us:
            for batch in self.scan(now_us, boats_true_ne_m, boats_reported_ne_m, targets_ne_m):
                self._pending.append((now_us + self.latency_us, batch))
            self._next_scan_us += self.period_us * max(1, (now_us - self._next_scan_us) // self.period_us + 1)
        ready = [b for t, b in self._pending if t <= now_us]
        if ready:
            self._pending = [(t, b) for t, b in self._pending if t > now_us]
        return ready

    def scan(self, now_us: int, boats_true_ne_m: np.ndarray, boats_reported_ne_m: np.ndarray,
             targets_ne_m: np.ndarray) -> list[DetectionBatch]:
        """One scan of every boat at `now_us`: one batch per boat (possibly empty)."""
        boats = np.asarray(boats_true_ne_m, dtype=float).reshape(-1, 2)
        reported = np.asarray(boats_reported_ne_m, dtype=float).reshape(-1, 2)
        targets = np.asarray(targets_ne_m, dtype=float).reshape(-1, 2)
        rel = targets[None, :, :] - boats[:, None, :]
        rng_m = np.hypot(rel[..., 0], rel[..., 1])
        in_range = rng_m <= self.radius_m[:, None]
        batches = []
        for i in range(len(boats)):
            z = [self._measure(i, int(j), rel[i, j], rng_m[i, j], reported[i])
                 for j in np.flatnonzero(in_range[i])]
            z = [m for m in z if m is not None] + self._clutter(i, reported[i])
            order = self._order_rngs[i].permutation(len(z)) if len(z) > 1 else range(len(z))
            zs = np.array([z[k] for k in order], dtype=float).reshape(-1, 2)
            batches.append(DetectionBatch(self.sysids[i], now_us, float(reported[i, 0]),
                                          float(reported[i, 1]), self.model, zs,
                                          np.broadcast_to(self.cov, (len(zs), 2, 2)).copy(),
                                          float(self.radius_m[i])))
        return batches

    def _measure(self, i: int, j: int, rel_ne: np.ndarray, range_m: float,
                 reported_ne: np.ndarray) -> np.ndarray | None:
        r = self._pair(i, j)
        u, n1, n2 = r.random(), r.normal(), r.normal()
        if u >= self.pd(i, float(range_m)):
            return None
        if self.model == MeasurementModel.POSITION_NE:
            return reported_ne + rel_ne + self._sigma * np.array([n1, n2])
        return np.array([range_m + self._sigma[0] * n1,
                         math.atan2(rel_ne[1], rel_ne[0]) + self._sigma[1] * n2])

    def _clutter(self, i: int, reported_ne: np.ndarray) -> list[np.ndarray]:
        r = self._clutter_rngs[i]
        k = int(r.poisson(self.cfg.clutter_per_scan)) if self.cfg.clutter_per_scan > 0 else 0
        if k == 0:
            return []
        rad = self.radius_m[i] * np.sqrt(r.random(k))
        bearing = r.uniform(0.0, 2.0 * math.pi, k)
        if self.model == MeasurementModel.POSITION_NE:
            return list(reported_ne + np.stack([rad * np.cos(bearing), rad * np.sin(bearing)], axis=1))
        return list(np.stack([rad, bearing], axis=1))
