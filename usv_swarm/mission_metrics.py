"""The mission metrics of docs/metrics.md, computed from arrays each planner iteration.

- coverage: share of the area's cells whose centre some boat's sensing disc has covered so
  far (cells of `cell_m`, default a quarter of the smallest sensing radius);
- mean distance to targets (the paper's "average distance"): over boats, the distance to
  the nearest target (truth), m;
- exploration: swarm dispersion, the mean distance of boats from their centroid, m;
- exploitation: share of boats with a target inside their own sensing radius;
- average velocity: mean boat speed over ground, m/s;
- adaptability: after a target draws a new heading, the time until its nearest boat is again
  as close as it was at the change (capped at `adapt_cap_s`); mean over changes, s.
"""

from __future__ import annotations

import math

import numpy as np

from bridge.area import AreaConfig

#: Cells a coverage grid holds at most: a larger area gets larger cells than asked.
MAX_COVERAGE_CELLS = 4_000_000


class CoverageGrid:
    def __init__(self, area: AreaConfig, cell_m: float) -> None:
        self.area = area
        area_m2 = (area.north_max_m - area.north_min_m) * (area.east_max_m - area.east_min_m)
        cell_m = max(cell_m, math.sqrt(area_m2 / MAX_COVERAGE_CELLS))
        self.cell_m = cell_m
        n_n = max(1, math.ceil((area.north_max_m - area.north_min_m) / cell_m))
        n_e = max(1, math.ceil((area.east_max_m - area.east_min_m) / cell_m))
        cn = area.north_min_m + (np.arange(n_n) + 0.5) * (area.north_max_m - area.north_min_m) / n_n
        ce = area.east_min_m + (np.arange(n_e) + 0.5) * (area.east_max_m - area.east_min_m) / n_e
        self.centres = np.stack(np.meshgrid(cn, ce, indexing="ij"), axis=-1)  # (n_n, n_e, 2)
        self.seen = np.zeros((n_n, n_e), dtype=bool)

    def mark(self, boats_ne_m: np.ndarray, radius_m: np.ndarray) -> None:
        lo, span = self.area.lo, self.area.hi - self.area.lo
        shape = np.array(self.seen.shape)
        for (n, e), r in zip(boats_ne_m, radius_m):
            i0 = np.clip(((np.array([n, e]) - r - lo) / span * shape).astype(int), 0, shape - 1)
            i1 = np.clip(((np.array([n, e]) + r - lo) / span * shape).astype(int) + 1, 0, shape)
            block = self.centres[i0[0]:i1[0], i0[1]:i1[1]]
            inside = (block[..., 0] - n) ** 2 + (block[..., 1] - e) ** 2 <= r * r
            self.seen[i0[0]:i1[0], i0[1]:i1[1]] |= inside

    @property
    def coverage(self) -> float:
        return float(self.seen.mean())


def nearest_target_distance(boats_ne_m: np.ndarray, targets_ne_m: np.ndarray) -> np.ndarray:
    """Each boat's distance to the nearest target (inf without targets)."""
    if len(targets_ne_m) == 0:
        return np.full(len(boats_ne_m), np.inf)
    return np.linalg.norm(boats_ne_m[:, None] - targets_ne_m[None], axis=2).min(axis=1)


def exploration_m(boats_ne_m: np.ndarray) -> float:
    if len(boats_ne_m) == 0:
        return 0.0
    return float(np.linalg.norm(boats_ne_m - boats_ne_m.mean(axis=0), axis=1).mean())


def exploitation(boats_ne_m: np.ndarray, radius_m: np.ndarray, targets_ne_m: np.ndarray) -> float:
    if len(boats_ne_m) == 0:
        return 0.0
    return float(np.mean(nearest_target_distance(boats_ne_m, targets_ne_m) <= radius_m))


class Adaptability:
    """Recovery times after targets' direction changes."""

    def __init__(self, cap_s: float = 60.0) -> None:
        self.cap_s = cap_s
        self.open: dict[int, tuple[float, float]] = {}  # target -> (time of change, distance then)
        self.recoveries: list[float] = []

    def update(self, t_s: float, turned: np.ndarray, boats_ne_m: np.ndarray, targets_ne_m: np.ndarray) -> None:
        if len(boats_ne_m) == 0 or len(targets_ne_m) == 0:
            return
        nearest = np.linalg.norm(boats_ne_m[:, None] - targets_ne_m[None], axis=2).min(axis=0)
        for j, (t0, d0) in list(self.open.items()):
            if nearest[j] <= d0 or t_s - t0 >= self.cap_s:
                self.recoveries.append(min(t_s - t0, self.cap_s))
                del self.open[j]
        for j in np.flatnonzero(turned).tolist():
            self.open.setdefault(j, (t_s, float(nearest[j])))

    @property
    def mean_s(self) -> float:
        return float(np.mean(self.recoveries)) if self.recoveries else math.nan
