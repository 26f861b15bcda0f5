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

Patterns hold per-boat memory in arrays indexed by boat id, so an iteration over 2000 boats
is a handful of numpy operations; the random walk draws from its planner's stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.area import AreaConfig
from bridge.config import bounds
from swarm_planner.apso import norm_rows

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
    """Rows of an (N, 2) array scaled to length 1 (zero rows stay zero)."""
    n = norm_rows(v)[:, None]
    return np.where(n > 1e-9, v / np.maximum(n, 1e-300), 0.0)


class RandomWalk:
    """Random headings, held for `hold_s`, turned back inside near the area's edge."""

    EDGE_S = 3.0  # seconds of way from the edge at which a heading out is turned back

    def __init__(self, area: AreaConfig, hold_s: float, rng: np.random.Generator, max_id: int) -> None:
        self.area = area
        self.hold_s = hold_s
        self._rng = rng
        self._heading = np.zeros(max_id + 1)
        self._until = np.full(max_id + 1, -math.inf)

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        due = ids[self._until[ids] <= t_s]
        if due.size:
            self._heading[due] = self._rng.uniform(0.0, 2.0 * math.pi, due.size)
            self._until[due] = t_s + self.hold_s
        h = self._heading[ids]
        d = np.stack([np.cos(h), np.sin(h)], axis=1)
        margin = (speed_mps * self.EDGE_S)[:, None]
        low = x - margin < self.area.lo
        high = x + margin > self.area.hi
        d = np.where(low, np.abs(d), np.where(high, -np.abs(d), d))
        self._heading[ids] = np.arctan2(d[:, 1], d[:, 0])
        return d * speed_mps[:, None]


def spiral_point(centre: np.ndarray, spacing_m, theta) -> np.ndarray:
    """Point(s) of the Archimedean spiral r = b theta (b = spacing / 2 pi) about `centre`."""
    b = np.asarray(spacing_m) / (2.0 * math.pi)
    theta = np.asarray(theta, dtype=float)
    return centre + (b * theta)[..., None] * np.stack([np.cos(theta), np.sin(theta)], axis=-1)


class Spiral:
    """Each boat follows an expanding spiral about where it started; arms one sensing
    diameter apart. Restarts from the centre once the spiral outgrows the area."""

    GAIN_PER_S = 0.5
    START_THETA = 2.0 * math.pi  # r = one spacing: the first lap covers the centre

    def __init__(self, area: AreaConfig, max_id: int) -> None:
        self.area = area
        self._centre = np.zeros((max_id + 1, 2))
        self._theta = np.zeros(max_id + 1)
        self._last_t = np.zeros(max_id + 1)
        self._started = np.zeros(max_id + 1, dtype=bool)

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        new = ~self._started[ids]
        if new.any():
            fresh = ids[new]
            self._centre[fresh] = x[new]
            self._theta[fresh] = self.START_THETA
            self._last_t[fresh] = t_s
            self._started[fresh] = True
        spacing = 2.0 * radius_m
        b = spacing / (2.0 * math.pi)
        dt = np.maximum(0.0, t_s - self._last_t[ids])
        th = self._theta[ids]
        th = th + speed_mps * dt / (b * np.hypot(th, 1.0))  # arc length ds = b sqrt(th^2 + 1) dth
        r_max = float(np.linalg.norm(self.area.hi - self.area.lo))
        th = np.where(b * th > r_max, self.START_THETA, th)
        self._theta[ids], self._last_t[ids] = th, t_s
        tangent = np.stack([np.cos(th) - th * np.sin(th), np.sin(th) + th * np.cos(th)], axis=1)
        goal = spiral_point(self._centre[ids], spacing, th)
        v = speed_mps[:, None] * _unit(tangent) + self.GAIN_PER_S * (goal - x)
        n = norm_rows(v)
        return v * np.minimum(1.0, speed_mps / np.maximum(n, 1e-300))[:, None]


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

    MAX_ADVANCES = 3  # waypoints passed in one call at most (short lanes, fast boats)

    def __init__(self, area: AreaConfig, group_ids: list[int], max_id: int) -> None:
        self.area = area
        self.rank = {i: k for k, i in enumerate(sorted(group_ids))}
        self._wps: list[np.ndarray | None] = [None] * (max_id + 1)
        self._count = np.zeros(max_id + 1, dtype=int)
        self._next = np.zeros(max_id + 1, dtype=int)
        self._dir = np.ones(max_id + 1, dtype=int)
        self._table = np.zeros((max_id + 1, 2, 2))

    def strip(self, i: int) -> tuple[float, float]:
        n = len(self.rank)
        k = self.rank[i]
        e0, e1 = self.area.east_min_m, self.area.east_max_m
        return e0 + (e1 - e0) * k / n, e0 + (e1 - e0) * (k + 1) / n

    def _build(self, ids: np.ndarray, radius_m: np.ndarray) -> None:
        for i, r in zip(ids.tolist(), radius_m.tolist()):
            if i not in self.rank:
                raise KeyError(f"boat {i} is not in the lawnmower group {sorted(self.rank)}")
            e0, e1 = self.strip(i)
            self._wps[i] = lawnmower_waypoints(self.area.north_min_m, self.area.north_max_m, e0, e1, r)
            self._count[i] = len(self._wps[i])
        longest = max(len(w) for w in self._wps if w is not None)
        if longest > self._table.shape[1]:
            table = np.zeros((len(self._wps), longest, 2))
            table[:, : self._table.shape[1]] = self._table
            self._table = table
        for i in ids.tolist():
            self._table[i, : self._count[i]] = self._wps[i]

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        new = self._count[ids] == 0
        if new.any():
            self._build(ids[new], radius_m[new])
        reach = np.maximum(2.0, speed_mps)
        for _ in range(self.MAX_ADVANCES):
            goal = self._table[ids, self._next[ids]]
            at = norm_rows(goal - x) < reach
            if not at.any():
                break
            hit = ids[at]
            nxt = self._next[hit] + self._dir[hit]
            turn = (nxt < 0) | (nxt >= self._count[hit])  # strip done: sweep it again backwards
            self._dir[hit[turn]] *= -1
            nxt[turn] = self._next[hit[turn]] + self._dir[hit[turn]]
            self._next[hit] = np.clip(nxt, 0, self._count[hit] - 1)
        goal = self._table[ids, self._next[ids]]
        return _unit(goal - x) * speed_mps[:, None]


class Cluster:
    """Head for the cluster centre; inside `radius_m` the speed falls off linearly to zero."""

    def __init__(self, centre_ne_m: np.ndarray, radius_m: float) -> None:
        self.centre = np.asarray(centre_ne_m, dtype=float)
        self.radius_m = radius_m

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        d = self.centre - x
        dist = norm_rows(d)
        return _unit(d) * (speed_mps * np.minimum(1.0, dist / self.radius_m))[:, None]


class Mixed:
    """Consecutive groups of the fleet's ids, each on its own pattern."""

    def __init__(self, patterns: list, group_of: np.ndarray) -> None:
        self.patterns = patterns
        self.group_of = group_of

    def velocities(self, ids, x, radius_m, speed_mps, t_s) -> np.ndarray:
        out = np.zeros_like(x)
        groups = self.group_of[ids]
        for g in np.unique(groups):
            rows = np.flatnonzero(groups == g)
            out[rows] = self.patterns[g].velocities(ids[rows], x[rows], radius_m[rows], speed_mps[rows], t_s)
        return out


def split_groups(fleet_ids: list[int], n_groups: int) -> list[list[int]]:
    """Consecutive near-equal groups of the sorted ids (20 boats, 4 groups: 5 each)."""
    ids = sorted(fleet_ids)
    bounds_ = [round(len(ids) * g / n_groups) for g in range(n_groups + 1)]
    return [ids[bounds_[g]:bounds_[g + 1]] for g in range(n_groups)]


def build_pattern(cfg: PatternConfig, area: AreaConfig, fleet_ids: list[int], rng: np.random.Generator):
    """The pattern object for the fleet (a `Mixed` one for kind `mixed`); `rng` drives the
    random walk. Memory is sized by the largest id."""
    max_id = max(fleet_ids, default=0)

    def single(kind: str, ids: list[int]):
        if kind == "random_walk":
            return RandomWalk(area, cfg.random_walk_hold_s, rng, max_id)
        if kind == "spiral":
            return Spiral(area, max_id)
        if kind == "lawnmower":
            return Lawnmower(area, ids, max_id)
        centre = area.centre if cfg.cluster_centre_ne_m is None else np.array(cfg.cluster_centre_ne_m)
        return Cluster(centre, cfg.cluster_radius_m)

    if cfg.kind != "mixed":
        return single(cfg.kind, list(fleet_ids))
    groups = split_groups(fleet_ids, len(cfg.mixed_groups))
    patterns = [single(kind, ids) for kind, ids in zip(cfg.mixed_groups, groups)]
    group_of = np.zeros(max_id + 1, dtype=int)
    for g, ids in enumerate(groups):
        group_of[ids] = g
    return Mixed(patterns, group_of)
