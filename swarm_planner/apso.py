"""APSO-kNN: adaptive-inertia particle swarm optimisation with a k-nearest-neighbour term.

Every boat is a particle: position x_i (m, fleet north-east frame) and velocity v_i in metres
per iteration. One iteration (docs/planner.md):

    v_i(t+1) = w(t) v_i(t) + c1 r1 (p_i - x_i) + c2 r2 (g_i - x_i) + c3 r3 (xbar_i - x_i)
    x_i(t+1) = x_i(t) + v_i(t+1)                  (the boat sails it: v / iteration_s m/s)

with p_i the personal best, g_i the best current position among the boats on the same target
(eq. 6), xbar_i the centroid of the k nearest other boats (eq. 4). c3 = 0 gives eq. 1, c2 = 0
eq. 4. r1, r2, r3 are uniform in [0, 1], one per boat and term (a scalar, so each term pulls
straight at its point), drawn from the `planner/apso/r` stream. |v_i| is clamped to the
boat's speed limit times the iteration period.

Fitness (eq. 5) is the distance to the boat's target estimate; targets move, so remembered
personal bests are re-evaluated against the current estimate every iteration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from bridge.config import bounds


@dataclass(frozen=True)
class ApsoConfig:
    """APSO-kNN constants. Inertia `linear` is eq. 3 over `iterations`; `adaptive` sets w from
    the share of boats that improved their personal best (success rate); `constant` is w_max."""

    c1: float = field(default=1.5, metadata=bounds(ge=0))
    c2: float = field(default=1.5, metadata=bounds(ge=0))
    c3: float = field(default=0.5, metadata=bounds(ge=0))
    k: int = field(default=3, metadata=bounds(ge=1))
    inertia: Literal["linear", "adaptive", "constant"] = "adaptive"
    w_max: float = field(default=0.9, metadata=bounds(ge=0, le=1.2))
    w_min: float = field(default=0.4, metadata=bounds(ge=0, le=1.2))
    #: T of eq. 3 and 7: iterations of the linear schedule, and the convergence deadline.
    iterations: int = field(default=300, metadata=bounds(ge=1))
    #: epsilon of eq. 7, m: converged when the best position moves less than this.
    epsilon_m: float = field(default=0.5, metadata=bounds(gt=0))
    #: Eq. 7 must hold this many iterations in a row (one still iteration is not convergence).
    convergence_window: int = field(default=3, metadata=bounds(ge=1))
    #: What the social term c2 pulls to. `swarm`: eq. 6 literally, the fittest boat's
    #: position on the same target. `estimate`: the target estimate itself - the position
    #: the swarm knows with the best fitness (0). With moving targets `swarm` stagnates once
    #: the fittest boat stops gaining (every pull points at boats, none at the target).
    social_best: Literal["swarm", "estimate"] = "estimate"

    def __post_init__(self) -> None:
        if self.w_min > self.w_max:
            raise ValueError(f"w_min ({self.w_min}) must not exceed w_max ({self.w_max})")


def linear_inertia(t: int, w_max: float, w_min: float, iterations: int) -> float:
    """Eq. 3: w(t) = w_max - (w_max - w_min) t / T, held at w_min after T."""
    return w_max - (w_max - w_min) * min(t, iterations) / iterations


def success_rate_inertia(success_rate: float, w_max: float, w_min: float) -> float:
    """Adaptive inertia: w = w_min + (w_max - w_min) * Ps, Ps in [0, 1] the share of particles
    whose personal best improved. Many improving -> explore (high w); few -> exploit."""
    return w_min + (w_max - w_min) * float(np.clip(success_rate, 0.0, 1.0))


def knn_centroid(x: np.ndarray, k: int) -> np.ndarray:
    """Centroid of each point's k nearest *other* points (k capped at N - 1); a lone point's
    centroid is itself (the term vanishes). cKDTree build and query: O(N log N). The query's
    first column is the point itself, or a point at the same place, which is the same."""
    x = np.asarray(x, dtype=float)
    k_eff = min(k, len(x) - 1)
    if k_eff <= 0:
        return x.copy()
    _, idx = cKDTree(x).query(x, k=k_eff + 1)
    return x[idx[:, 1:]].mean(axis=1)


def velocity_update(w: float | np.ndarray, v: np.ndarray, x: np.ndarray, p: np.ndarray,
                    g: np.ndarray, xbar: np.ndarray, c: tuple[float, float, float],
                    r: np.ndarray) -> np.ndarray:
    """The three-term update, arrays (N, 2); `r` is (N, 3) uniforms for (r1, r2, r3)."""
    w = np.asarray(w, dtype=float).reshape(-1, 1) if np.ndim(w) else w
    return (w * v + c[0] * r[:, 0:1] * (p - x) + c[1] * r[:, 1:2] * (g - x)
            + c[2] * r[:, 2:3] * (xbar - x))


def clamp_norm(v: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Scale rows of `v` down to norm `vmax` (per row) where longer; direction kept."""
    norm = norm_rows(v)
    scale = np.where(norm > vmax, vmax / np.maximum(norm, 1e-300), 1.0)
    return v * scale[:, None]


def group_best(x: np.ndarray, fitness: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Eq. 6 per group: for each row, the position of the fittest row in its group (lowest
    fitness); rows with group -1 get their own position."""
    order = np.lexsort((fitness, group))
    first = order[np.r_[True, np.diff(group[order]) != 0]]  # fittest row of each group
    best_of = np.full(int(group.max(initial=-1)) + 2, -1)
    best_of[group[first]] = first
    g = x[best_of[group]]
    return np.where((group >= 0)[:, None], g, x)


def norm_rows(v: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of an (N, 2) array (cheaper than np.linalg.norm here)."""
    return np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)


class ApsoMemory:
    """Per-boat PSO memory in arrays indexed by boat id: velocity (m per iteration), personal
    best, and the target it belongs to (a personal best is only kept for the same target)."""

    def __init__(self, max_id: int) -> None:
        self.v = np.zeros((max_id + 1, 2))
        self.pbest = np.zeros((max_id + 1, 2))
        self.target = np.full(max_id + 1, -1, dtype=int)

    def current(self, ids: np.ndarray) -> np.ndarray:
        """Each boat's target at the last iteration (-1: none)."""
        return self.target[ids]

    def rows(self, ids: np.ndarray, x: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v, pbest) for `ids`; a boat new to its target starts at rest with its personal
        best where it is."""
        keep = (self.target[ids] == target)[:, None]
        return np.where(keep, self.v[ids], 0.0), np.where(keep, self.pbest[ids], x)

    def store(self, ids: np.ndarray, v: np.ndarray, p: np.ndarray, target: np.ndarray) -> None:
        self.v[ids] = v
        self.pbest[ids] = p
        self.target[ids] = target

    def forget(self, ids: np.ndarray) -> None:
        """Boats that planned without a target this iteration."""
        self.target[ids] = -1


@dataclass
class ApsoResult:
    """One iteration's outcome for the rows planned (all arrays row-aligned)."""

    v: np.ndarray  # new velocity, m per iteration, clamped
    pbest: np.ndarray
    pbest_fitness_m: np.ndarray
    gbest: np.ndarray  # eq. 6 (the fittest boat per target), for the convergence test of eq. 7
    inertia: float
    success_rate: float


def apso_iteration(cfg: ApsoConfig, t: int, x: np.ndarray, v: np.ndarray, pbest: np.ndarray,
                   target_ne: np.ndarray, group: np.ndarray, vmax: np.ndarray, r: np.ndarray,
                   others: np.ndarray | None = None, gbest: np.ndarray | None = None) -> ApsoResult:
    """One APSO-kNN iteration for rows that all have a target estimate `target_ne` (N, 2).

    `group` (N,) is the target index of each row (g is the best within a group); `vmax` (N,)
    in m per iteration; `r` (N, 3) uniforms. Per-boat planners pass `others`, the neighbour
    positions they heard (the kNN term then uses those instead of the other rows), and
    `gbest`, the best position they know of on their target.
    """
    fit_x = norm_rows(x - target_ne)
    fit_p = norm_rows(pbest - target_ne)  # re-evaluated: the target moved
    improved = fit_x < fit_p
    pbest = np.where(improved[:, None], x, pbest)
    fit_p = np.minimum(fit_x, fit_p)
    success = float(improved.mean()) if len(x) else 0.0
    if cfg.inertia == "linear":
        w = linear_inertia(t, cfg.w_max, cfg.w_min, cfg.iterations)
    elif cfg.inertia == "adaptive":
        w = success_rate_inertia(success, cfg.w_max, cfg.w_min)
    else:
        w = cfg.w_max
    swarm_g = group_best(x, fit_x, group) if gbest is None else gbest
    g = target_ne if cfg.social_best == "estimate" else swarm_g
    xbar = knn_centroid(x, cfg.k) if others is None else _centroids_from(x, others, cfg.k)
    v_new = clamp_norm(velocity_update(w, v, x, pbest, g, xbar, (cfg.c1, cfg.c2, cfg.c3), r), vmax)
    return ApsoResult(v_new, pbest, fit_p, swarm_g, w, success)


def _centroids_from(x: np.ndarray, others: np.ndarray, k: int) -> np.ndarray:
    """kNN centroid of each row of `x` among `others` (which do not include the rows)."""
    if len(others) == 0:
        return x.copy()
    k_eff = min(k, len(others))
    _, idx = cKDTree(others).query(x, k=k_eff)
    return others[np.asarray(idx).reshape(len(x), k_eff)].mean(axis=1)
