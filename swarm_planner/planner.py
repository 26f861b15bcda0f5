"""The swarm planner: search pattern, target assignment and APSO-kNN blended into one desired
velocity per boat, per iteration. Pure computation on arrays (no sockets, no MAVLink).

Blend (docs/planner.md): u_i = (1 - beta_i) u_pattern,i + beta_i u_apso,i, where
u_apso = v_apso / iteration_s and beta_i = apso_weight * min(1, n_i / ramp_iterations), n_i the
iterations boat i has had a target estimate in a row. A boat with no target is pure pattern;
once targets are known APSO pulls in over `ramp_iterations`. The result is clamped to the
boat's speed limit.

`plan` serves the central planner (every boat's row at once). `plan_one` serves a per-boat
planner: one row, from the boat's own picture and the neighbours it heard (their positions for
kNN and the global best, their announced target choices for the assignment).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from bridge.area import AreaConfig
from bridge.config import bounds
from bridge.rng import RngStreams
from swarm_planner.apso import (
    ApsoConfig,
    ApsoMemory,
    apso_iteration,
    clamp_norm,
    group_best,
    norm_rows,
)
from swarm_planner.assignment import balanced_assignment
from swarm_planner.patterns import PatternConfig, build_pattern


@dataclass(frozen=True)
class BlendConfig:
    apso_weight: float = field(default=1.0, metadata=bounds(ge=0, le=1))
    ramp_iterations: int = field(default=5, metadata=bounds(ge=1))


@dataclass(frozen=True)
class PlannerConfig:
    """The `planner:` section of a scenario."""

    iteration_s: float = field(default=1.0, metadata=bounds(ge=0.001, le=3600))
    apso: ApsoConfig = ApsoConfig()
    pattern: PatternConfig = PatternConfig()
    blend: BlendConfig = BlendConfig()
    #: A boat's current target is preferred by this many metres (no flapping).
    assignment_stickiness_m: float = field(default=10.0, metadata=bounds(ge=0))
    #: At most this many boats per target (0: ceil(N / M)); the rest keep searching.
    max_boats_per_target: int = field(default=0, metadata=bounds(ge=0))
    #: Estimates of consecutive iterations (and neighbours' announced choices) within this
    #: distance are taken to be the same target when the estimate list changes.
    target_match_m: float = field(default=15.0, metadata=bounds(gt=0))


@dataclass(frozen=True)
class Boats:
    """The rows to plan: ids (N,), positions (N, 2) m, speed limits (N,) m/s, sensing radii (N,) m."""

    ids: np.ndarray
    pos_ne_m: np.ndarray
    max_speed_mps: np.ndarray
    radius_m: np.ndarray


@dataclass(frozen=True)
class Neighbour:
    """What a per-boat planner knows of a neighbour (from its announced state)."""

    sysid: int
    pos_ne_m: np.ndarray
    target_ne_m: np.ndarray  # where its chosen target is (NaN: none)


@dataclass
class Plan:
    velocity_ne_mps: np.ndarray  # (N, 2) to command
    target_index: np.ndarray  # (N,) -1 = searching
    pbest_ne_m: np.ndarray  # (N, 2), NaN rows for boats without a target
    pbest_fitness_m: np.ndarray  # (N,), NaN without a target
    inertia: float
    success_rate: float


class SwarmPlanner:
    """Pattern, memory and schedules of one planner (central: the fleet; per-boat: one boat)."""

    def __init__(self, cfg: PlannerConfig, area: AreaConfig, fleet_ids: list[int], rng: RngStreams,
                 name: str = "planner") -> None:
        """`name` prefixes the planner's random streams (`<name>/apso/r`,
        `<name>/random_walk`): per-boat planners use `planner/<sysid>`."""
        self.cfg = cfg
        max_id = max(fleet_ids, default=0)
        self.pattern = build_pattern(cfg.pattern, area, fleet_ids, rng.stream(f"{name}/random_walk"))
        self.memory = ApsoMemory(max_id)
        self._r = rng.stream(f"{name}/apso/r")
        self._tracked = np.zeros(max_id + 1, dtype=int)
        self.iteration = 0
        self.inertia = cfg.apso.w_max
        self._last_g = np.zeros((0, 2))
        self._last_targets: np.ndarray | None = None
        self._still = 0  # iterations in a row satisfying eq. 7
        #: First iteration at which every target's best position moved less than epsilon
        #: (eq. 7), or T; None until then.
        self.converged_at: int | None = None

    def _follow_targets(self, targets: np.ndarray) -> None:
        """Target estimates come as a list whose order changes when tracks start or end:
        re-index the remembered choices by matching the new estimates to the last ones."""
        last = self._last_targets
        self._last_targets = targets.copy()
        if last is None or (len(last) == len(targets) and np.all(norm_rows(last - targets) < self.cfg.target_match_m)):
            return
        mapping = np.full(len(last) + 1, -1)  # index -1 maps to -1 (last slot)
        if len(last) and len(targets):
            d = np.linalg.norm(last[:, None] - targets[None], axis=2)
            r, c = linear_sum_assignment(d)
            ok = d[r, c] < self.cfg.target_match_m
            mapping[r[ok]] = c[ok]
        self.memory.target = mapping[self.memory.target]

    def plan(self, boats: Boats, targets_ne_m: np.ndarray, t_s: float) -> Plan:
        """Central: assign every boat, then one iteration for all rows."""
        self._follow_targets(np.asarray(targets_ne_m, dtype=float).reshape(-1, 2))
        current = self.memory.current(boats.ids)
        assign = balanced_assignment(boats.pos_ne_m, targets_ne_m, current, self.cfg.assignment_stickiness_m,
                                     self.cfg.max_boats_per_target)
        return self._iterate(boats, targets_ne_m, assign, t_s, others=None, gbest=None)

    def plan_one(self, boat: Boats, neighbours: list[Neighbour], targets_ne_m: np.ndarray, t_s: float) -> Plan:
        """Per-boat: this boat's row only, from what it heard."""
        targets = np.asarray(targets_ne_m, dtype=float).reshape(-1, 2)
        self._follow_targets(targets)
        pos = np.vstack([boat.pos_ne_m[:1]] + [n.pos_ne_m.reshape(1, 2) for n in neighbours])
        announced = np.array([n.target_ne_m for n in neighbours], dtype=float).reshape(-1, 2)
        theirs = match_announced(announced, targets, self.cfg.target_match_m)
        current = np.concatenate([[self.memory.current(boat.ids[:1])[0]], theirs]).astype(int)
        assign = balanced_assignment(pos, targets, current, self.cfg.assignment_stickiness_m,
                                     self.cfg.max_boats_per_target)[:1]
        others = pos[1:]
        gbest = None
        if assign[0] >= 0:
            same = np.flatnonzero(current[1:] == assign[0]) + 1
            cand = np.vstack([pos[:1], pos[same]])
            fit = norm_rows(cand - targets[assign[0]])
            gbest = group_best(cand, fit, np.zeros(len(cand), dtype=int))[:1]
        return self._iterate(boat, targets, assign, t_s, others=others, gbest=gbest)

    def _iterate(self, boats: Boats, targets_ne_m: np.ndarray, assign: np.ndarray, t_s: float,
                 others: np.ndarray | None, gbest: np.ndarray | None) -> Plan:
        cfg = self.cfg
        ids, x = boats.ids, np.asarray(boats.pos_ne_m, dtype=float)
        targets = np.asarray(targets_ne_m, dtype=float).reshape(-1, 2)
        n = len(ids)
        speed = boats.max_speed_mps * cfg.pattern.speed_fraction
        u = self.pattern.velocities(ids, x, boats.radius_m, speed, t_s)
        pbest = np.full((n, 2), np.nan)
        fit = np.full(n, np.nan)
        rows = np.flatnonzero(assign >= 0)
        success = 0.0
        has = assign >= 0
        self._tracked[ids] = np.where(has, self._tracked[ids] + 1, 0)
        self.memory.forget(ids[~has])
        if rows.size:
            rid = ids[rows]
            v, p = self.memory.rows(rid, x[rows], assign[rows])
            res = apso_iteration(cfg.apso, self.iteration, x[rows], v, p, targets[assign[rows]], assign[rows],
                                 boats.max_speed_mps[rows] * cfg.iteration_s, self._r.random((rows.size, 3)),
                                 others=others,
                                 gbest=gbest)
            self.memory.store(rid, res.v, res.pbest, assign[rows])
            self.inertia, success = res.inertia, res.success_rate
            beta = cfg.blend.apso_weight * np.minimum(1.0, self._tracked[rid] / cfg.blend.ramp_iterations)
            u[rows] = (1.0 - beta[:, None]) * u[rows] + beta[:, None] * (res.v / cfg.iteration_s)
            pbest[rows], fit[rows] = res.pbest, res.pbest_fitness_m
            self._check_convergence(assign[rows], res.gbest)
        self.iteration += 1
        if self.converged_at is None and self.iteration >= cfg.apso.iterations:
            self.converged_at = cfg.apso.iterations
        return Plan(clamp_norm(u, boats.max_speed_mps), assign, pbest, fit, self.inertia, success)

    def _check_convergence(self, groups: np.ndarray, gbest: np.ndarray) -> None:
        """Eq. 7 per target: ||g(t+1) - g(t)|| < epsilon for every target being worked."""
        targets, first = np.unique(groups, return_index=True)
        g = gbest[first]
        last = self._last_g
        if len(last) <= targets.max():
            grown = np.full((targets.max() + 1, 2), np.nan)
            grown[: len(last)] = last
            last = self._last_g = grown
        moved = norm_rows(g - last[targets])  # NaN (never seen) compares as not converged
        last[targets] = g
        self._still = self._still + 1 if np.all(moved < self.cfg.apso.epsilon_m) else 0
        if self.converged_at is None and self._still >= self.cfg.apso.convergence_window:
            self.converged_at = self.iteration


def match_announced(announced_ne_m: np.ndarray, targets_ne_m: np.ndarray, match_m: float) -> np.ndarray:
    """Per neighbour, which of this planner's target estimates (T, 2) the target it announced
    (K, 2) is: the nearest, if nearer than `match_m` (-1: none, or nothing finite announced).
    All neighbours in one distance grid."""
    out = np.full(len(announced_ne_m), -1)
    if len(targets_ne_m) == 0 or len(announced_ne_m) == 0:
        return out
    d = norm_rows((targets_ne_m[None] - announced_ne_m[:, None]).reshape(-1, 2)).reshape(len(announced_ne_m), -1)
    j = np.argmin(d, axis=1)
    ok = np.isfinite(announced_ne_m).all(axis=1) & (d[np.arange(len(j)), j] < match_m)
    out[ok] = j[ok]
    return out
