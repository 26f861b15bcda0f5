"""Targets the swarm searches for, and the operating area that holds them.

Targets move once per world step (one planner iteration, `step_s`), as in the paper:

- `static`: never moves.
- `random_heading`: constant speed; a new heading, uniform in [0, 2 pi), every
  `turn_every_steps` steps (paper: 20) - smooth but unpredictable.
- `evasive` (paper eq. 8, with the sign its text means): each step the target moves
  `speed_mps * step_s` metres straight away from its nearest boat,
  x_T(t+1) = x_T(t) + alpha (x_T - x_nearest) / ||x_T - x_nearest||.
- `waypoints`: towards each scripted (north, east) point in turn at its speed; `loop` restarts
  the list, otherwise it stops at the last point.

Boundary: the area is a north-east rectangle and reflects. A step that would leave it is
mirrored back across the crossed edge (folded, for steps longer than the area), and a moving
target's velocity component normal to that edge is reversed, as a billiard ball would.

Each target draws from its own stream (`target/<j>/motion`), so adding a target leaves the
others' trajectories unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.area import AreaConfig
from bridge.config import bounds
from bridge.rng import RngStreams

TargetMotion = Literal["static", "random_heading", "evasive", "waypoints"]
MOTIONS = ("static", "random_heading", "evasive", "waypoints")
#: A turn interval beyond this many steps (30 years of 1 s steps) is no turn: refused.
MAX_TURN_EVERY_STEPS = 10**9


@dataclass(frozen=True)
class TargetConfig:
    """One target. A start position or heading left unset is drawn from the target's stream
    (uniform over the area / over the circle)."""

    motion: TargetMotion = "random_heading"
    north_m: float | None = None
    east_m: float | None = None
    speed_mps: float = field(default=1.0, metadata=bounds(ge=0, le=100))
    heading_deg: float | None = None
    turn_every_steps: int = field(default=20, metadata=bounds(ge=1, le=MAX_TURN_EVERY_STEPS))
    waypoints: tuple[tuple[float, float], ...] = ()
    loop: bool = True

    def __post_init__(self) -> None:
        if self.motion == "waypoints" and not self.waypoints:
            raise ValueError("a 'waypoints' target needs at least one waypoint")


def fold_into(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflect coordinates into [lo, hi] (any overshoot, folded); also return True where the
    number of reflections is odd, i.e. where the motion along that axis reverses."""
    span = hi - lo
    u = np.mod(x - lo, 2.0 * span)
    flipped = u > span
    inside = (x >= lo) & (x <= hi)
    folded = lo + np.where(flipped, 2.0 * span - u, u)
    return np.where(inside, x, folded), flipped & ~inside


class Targets:
    """All targets as arrays: `pos_ne_m` (T, 2), `vel_ne_mps` (T, 2) over the last step."""

    def __init__(self, configs: tuple[TargetConfig, ...], area: AreaConfig, step_s: float,
                 rng: RngStreams) -> None:
        self.area = area
        self.step_s = step_s
        self.configs = configs
        n = len(configs)
        self.motion = np.array([MOTIONS.index(c.motion) for c in configs], dtype=np.int8)
        self.speed_mps = np.array([c.speed_mps for c in configs], dtype=float)
        self.turn_every = np.array([c.turn_every_steps for c in configs], dtype=np.int64)
        self._rngs = [rng.stream(f"target/{j}/motion") for j in range(n)]
        self.pos_ne_m = np.zeros((n, 2))
        self.heading_rad = np.zeros(n)
        for j, c in enumerate(configs):
            r = self._rngs[j]
            start = r.uniform(area.lo, area.hi)
            heading = r.uniform(0.0, 2.0 * math.pi)
            self.pos_ne_m[j] = (start[0] if c.north_m is None else c.north_m,
                                start[1] if c.east_m is None else c.east_m)
            self.heading_rad[j] = heading if c.heading_deg is None else math.radians(c.heading_deg)
        if n and not np.all(area.contains(self.pos_ne_m)):
            bad = int(np.flatnonzero(~area.contains(self.pos_ne_m))[0])
            raise ValueError(f"targets[{bad}] starts at {self.pos_ne_m[bad].tolist()}, outside the area")
        self.vel_ne_mps = np.zeros((n, 2))
        self._wp_index = np.zeros(n, dtype=np.int64)
        self.steps = 0
        #: Targets that drew a new heading at the last step (adaptability is measured from these).
        self.turned = np.zeros(n, dtype=bool)

    def __len__(self) -> int:
        return len(self.configs)

    def step(self, boats_ne_m: np.ndarray) -> None:
        """Advance every target by one step; `boats_ne_m` (N, 2) are the boats' true positions."""
        n = len(self)
        if n == 0:
            return
        self.steps += 1
        alpha = self.speed_mps * self.step_s
        turn = (self.motion == 1) & (self.steps % self.turn_every == 0)
        self.turned = turn
        for j in np.flatnonzero(turn):
            self.heading_rad[j] = self._rngs[j].uniform(0.0, 2.0 * math.pi)
        direction = np.stack([np.cos(self.heading_rad), np.sin(self.heading_rad)], axis=1)
        evasive = np.flatnonzero(self.motion == 2)
        if evasive.size and len(boats_ne_m):
            away = self.pos_ne_m[evasive, None, :] - np.asarray(boats_ne_m)[None, :, :]
            dist = np.linalg.norm(away, axis=2)
            nearest = np.argmin(dist, axis=1)
            vec = away[np.arange(evasive.size), nearest]
            norm = dist[np.arange(evasive.size), nearest]
            ok = norm > 1e-9  # on top of a boat: keep the previous heading
            direction[evasive[ok]] = vec[ok] / norm[ok, None]
        step = direction * alpha[:, None]
        step[self.motion == 0] = 0.0
        for j in np.flatnonzero(self.motion == 3):
            step[j] = self._waypoint_step(j, alpha[j])
        old = self.pos_ne_m
        new, flipped = fold_into(old + step, self.area.lo, self.area.hi)
        moving = (self.motion == 1)[:, None] & flipped
        if moving.any():  # billiard: reverse the normal component of the heading
            dn = np.where(moving[:, 0], -direction[:, 0], direction[:, 0])
            de = np.where(moving[:, 1], -direction[:, 1], direction[:, 1])
            self.heading_rad = np.where(self.motion == 1, np.arctan2(de, dn), self.heading_rad)
        self.vel_ne_mps = (new - old) / self.step_s
        self.pos_ne_m = new

    def _waypoint_step(self, j: int, alpha: float) -> np.ndarray:
        wps = self.configs[j].waypoints
        i = int(self._wp_index[j])
        if i >= len(wps):
            return np.zeros(2)
        goal = np.asarray(wps[i], dtype=float)
        delta = goal - self.pos_ne_m[j]
        dist = float(np.hypot(*delta))
        if dist <= alpha:
            self._wp_index[j] = (i + 1) % len(wps) if self.configs[j].loop else i + 1
            return delta
        return delta * (alpha / dist)
