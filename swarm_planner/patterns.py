"""Search patterns: each gives every boat a desired velocity (m/s, north-east) while it has
nothing to track, and keeps exploring under the APSO pull (docs/planner.md, the blend).

- `random_walk`: a random heading held for `random_walk_hold_s`, redrawn early when the boat
  nears the area's edge (the new heading points back inside).
- `spiral`: an Archimedean spiral r = b theta about the boat's start, arm spacing 2 pi b equal
  to the boat's sensing diameter, so neighbouring arms' sensed strips touch.
- `lawnmower`: the area is cut into one strip (a slice of east) per boat on the pattern; each
  boat sweeps its strip north-south in lanes at most a sensing diameter apart, back and forth.
- `cluster`: towards the cluster centre, slowing inside `cluster_radius_m`.
- `mixed`: the fleet cut into consecutive groups (by id), one pattern per group
  (paper: four groups of five).

Patterns hold per-boat memory keyed by boat id; random draws come from
`planner/random_walk/<id>` streams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.area import AreaConfig
from bridge.config import bounds
from bridge.rng import RngStreams

PatternKind = Literal["random_walk", "spiral", "lawnmower", "cluster", "mixed"]
SinglePattern = Literal["random_walk", "spiral", "lawnmower", "cluster"]


@dataclass(frozen=True)
class PatternConfig:
    kind: PatternKind = "lawnmower"
    #: Search speed as a share of each boat's speed limit.
    speed_fraction: float = field(default=0.8, metadata=bounds(gt=0, le=1))
    random_walk_hold_s: float = field(default=10.0, metadata=bounds(gt=0))
    cluster_centre_ne_m: tuple[float, float] | None = None  # None: the area's centre
    cluster_radius_m: float = field(default=20.0, metadata=bounds(gt=0))
    mixed_groups: tuple[SinglePattern, ...] = ("random_walk", "spiral", "lawnmower", "cluster")

    def __post_init__(self) -> None:
        if not self.mixed_groups:
            raise ValueError("mixed_groups needs at least one pattern")


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-300), 0.0)


class RandomWalk:
    """Random headings, held for `hold_s`, turned back inside near the area's edge."""

    def __init__(self, area: AreaConfig, hold_s: float, rng: RngStreams) -> None:
        self.area = area
        self.hold_s = hold_s
        self._rng = rng
        self._heading: dict[int, float] = {}
        self._until: dict[int, float] = {}
        self._streams: dict[int, np.random.Generator] = {}

    def _draw(self, i: int) -> float:
        r = self._streams.get(i)
        if r is None:
            r = self._streams[i] = self._rng.stream(f"planner/random_walk/{i}")
        return float(r.uniform(0.0, 2.0 * math.pi))

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        out = np.zeros_like(x)
        lo, hi = self.area.lo, self.area.hi
        for row, i in enumerate(ids.tolist()):
            if t_s >= self._until.get(i, -math.inf):
                self._heading[i] = self._draw(i)
                self._until[i] = t_s + self.hold_s
            d = np.array([math.cos(self._heading[i]), math.sin(self._heading[i])])
            margin = speed_mps[row] * 3.0  # three seconds of way from the edge
            out_low = x[row] - margin < lo
            out_high = x[row] + margin > hi
            if np.any((out_low & (d < 0)) | (out_high & (d > 0))):
                d = np.where(out_low, np.abs(d), np.where(out_high, -np.abs(d), d))
                self._heading[i] = math.atan2(d[1], d[0])
            out[row] = d * speed_mps[row]
        return out


def spiral_point(centre: np.ndarray, spacing_m: float, theta: float) -> np.ndarray:
    """Point of the Archimedean spiral r = b theta (b = spacing / 2 pi) about `centre`."""
    b = spacing_m / (2.0 * math.pi)
    return centre + b * theta * np.array([math.cos(theta), math.sin(theta)])


class Spiral:
    """Each boat follows an expanding spiral about where it started; arms one sensing
    diameter apart. Restarts from the centre once the spiral outgrows the area."""

    GAIN_PER_S = 0.5

    def __init__(self, area: AreaConfig) -> None:
        self.area = area
        self._centre: dict[int, np.ndarray] = {}
        self._theta: dict[int, float] = {}
        self._last_t: dict[int, float] = {}

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        out = np.zeros_like(x)
        r_max = float(np.linalg.norm(self.area.hi - self.area.lo))
        for row, i in enumerate(ids.tolist()):
            spacing = 2.0 * radius_m[row]
            b = spacing / (2.0 * math.pi)
            if i not in self._centre:
                self._centre[i] = x[row].copy()
                self._theta[i] = 2.0 * math.pi  # r = one spacing: the first lap covers the centre
                self._last_t[i] = t_s
            dt = max(0.0, t_s - self._last_t[i])
            self._last_t[i] = t_s
            th = self._theta[i]
            th += speed_mps[row] * dt / (b * math.hypot(th, 1.0))  # arc length ds = b sqrt(th^2+1) dth
            if b * th > r_max:
                th = 2.0 * math.pi
            self._theta[i] = th
            tangent = np.array([math.cos(th) - th * math.sin(th), math.sin(th) + th * math.cos(th)])
            goal = spiral_point(self._centre[i], spacing, th)
            v = speed_mps[row] * _unit(tangent) + self.GAIN_PER_S * (goal - x[row])
            n = np.linalg.norm(v)
            out[row] = v if n <= speed_mps[row] else v * (speed_mps[row] / n)
        return out


def lawnmower_waypoints(north_min: float, north_max: float, east_min: float, east_max: float,
                        radius_m: float) -> np.ndarray:
    """Boustrophedon through a strip: lanes along north from edge to edge, at most one sensing
    diameter apart, the first and last a radius inside the strip's east and west edges (a
    strip no wider than a diameter: one lane down its middle). Every point of the strip is
    then within one radius of a lane."""
    width = east_max - east_min
    lanes = max(1, math.ceil((width - 2 * radius_m) / (2 * radius_m) - 1e-9) + 1)
    if lanes == 1:
        easts = [east_min + width / 2.0]
    else:
        easts = list(np.linspace(east_min + radius_m, east_max - radius_m, lanes))
    pts = []
    for k, e in enumerate(easts):
        ends = (north_min, north_max) if k % 2 == 0 else (north_max, north_min)
        pts.extend([(ends[0], e), (ends[1], e)])
    return np.array(pts)


class Lawnmower:
    """The area split into one strip (along east) per boat in `group_ids`, each swept back and
    forth in lanes one sensing diameter apart."""

    def __init__(self, area: AreaConfig, group_ids: list[int]) -> None:
        self.area = area
        self.rank = {i: k for k, i in enumerate(sorted(group_ids))}
        self._wps: dict[int, np.ndarray] = {}
        self._next: dict[int, int] = {}
        self._dir: dict[int, int] = {}

    def strip(self, i: int) -> tuple[float, float]:
        n = len(self.rank)
        k = self.rank[i]
        e0, e1 = self.area.east_min_m, self.area.east_max_m
        return e0 + (e1 - e0) * k / n, e0 + (e1 - e0) * (k + 1) / n

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        out = np.zeros_like(x)
        for row, i in enumerate(ids.tolist()):
            if i not in self.rank:
                raise KeyError(f"boat {i} is not in the lawnmower group {sorted(self.rank)}")
            if i not in self._wps:
                e0, e1 = self.strip(i)
                self._wps[i] = lawnmower_waypoints(self.area.north_min_m, self.area.north_max_m, e0, e1,
                                                   float(radius_m[row]))
                self._next[i], self._dir[i] = 0, 1
            wps = self._wps[i]
            reach = max(2.0, float(speed_mps[row]) * 1.0)
            while np.linalg.norm(wps[self._next[i]] - x[row]) < reach:
                nxt = self._next[i] + self._dir[i]
                if not 0 <= nxt < len(wps):  # end of the strip: sweep it again backwards
                    self._dir[i] = -self._dir[i]
                    nxt = self._next[i] + self._dir[i]
                    if not 0 <= nxt < len(wps):
                        break
                self._next[i] = nxt
            out[row] = _unit(wps[self._next[i]] - x[row]) * speed_mps[row]
        return out


class Cluster:
    """Head for the cluster centre; inside `radius_m` the speed falls off linearly to zero."""

    def __init__(self, centre_ne_m: np.ndarray, radius_m: float) -> None:
        self.centre = np.asarray(centre_ne_m, dtype=float)
        self.radius_m = radius_m

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        d = self.centre - x
        dist = np.linalg.norm(d, axis=1)
        return _unit(d) * (speed_mps * np.minimum(1.0, dist / self.radius_m))[:, None]


class Mixed:
    """Consecutive groups of the fleet's ids, each on its own pattern."""

    def __init__(self, patterns: list, group_of: dict[int, int]) -> None:
        self.patterns = patterns
        self.group_of = group_of

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        out = np.zeros_like(x)
        groups = np.array([self.group_of[i] for i in ids.tolist()], dtype=int)
        for g in np.unique(groups):
            rows = np.flatnonzero(groups == g)
            out[rows] = self.patterns[g].velocities(ids[rows], x[rows], radius_m[rows], speed_mps[rows], t_s)
        return out


def split_groups(fleet_ids: list[int], n_groups: int) -> list[list[int]]:
    """Consecutive near-equal groups of the sorted ids (20 boats, 4 groups: 5 each)."""
    ids = sorted(fleet_ids)
    bounds_ = [round(len(ids) * g / n_groups) for g in range(n_groups + 1)]
    return [ids[bounds_[g]:bounds_[g + 1]] for g in range(n_groups)]


def build_pattern(cfg: PatternConfig, area: AreaConfig, fleet_ids: list[int], rng: RngStreams):
    """The pattern object for the fleet (a `Mixed` one for kind `mixed`)."""
    def single(kind: str, ids: list[int]):
        if kind == "random_walk":
            return RandomWalk(area, cfg.random_walk_hold_s, rng)
        if kind == "spiral":
            return Spiral(area)
        if kind == "lawnmower":
            return Lawnmower(area, ids)
        centre = area.centre if cfg.cluster_centre_ne_m is None else np.array(cfg.cluster_centre_ne_m)
        return Cluster(centre, cfg.cluster_radius_m)

    if cfg.kind != "mixed":
        return single(cfg.kind, list(fleet_ids))
    groups = split_groups(fleet_ids, len(cfg.mixed_groups))
    patterns = [single(kind, ids) for kind, ids in zip(cfg.mixed_groups, groups)]
    return Mixed(patterns, {i: g for g, ids in enumerate(groups) for i in ids})
