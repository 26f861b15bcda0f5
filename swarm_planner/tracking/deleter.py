"""The deleter role: which tracks to drop after a scan, and which are duplicates.

`misses_or_sigma` (today's rule): a confirmed track goes after `delete_after_misses` misses
in a row inside coverage, and any track whose position sigma (square root of the largest
eigenvalue of its position covariance) exceeds `max_position_sigma_m` - how a target that
left every sensor goes, since it gets no misses outside coverage but its covariance grows.

Duplicates: two tracks of one target can share its detections across boats and both live
on. A pair that gates on each other is taken for one target, and the younger track (or the
tentative one) goes. `merge_gate: position` (the default) gates the positions (2 degrees of
freedom): it also merges two targets crossing within a few sigma of each other.
`position_velocity` gates [n, e, vn, ve] (4 degrees of freedom): duplicates share a
velocity, so targets crossing at a wide angle stay apart, but not those crossing at a narrow
one (30 degrees at 1.5 m/s is within the gate). `none` never merges: a single sensor makes no
duplicates (it sees a target once a scan), and this is Stone Soup's behaviour.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from bridge.jit import kernel, maximum
from swarm_planner.tracking.gating import (
    gate_threshold,
    gated_pairs_within_one_set,
)
from swarm_planner.tracking.tracks import TrackTable


class Deleter(ABC):
    @abstractmethod
    def deleted(self, tracks: TrackTable) -> np.ndarray:
        """Tracks to delete now (T,)."""

    @abstractmethod
    def duplicates(self, tracks: TrackTable) -> np.ndarray:
        """Tracks to drop as duplicates of another (T,)."""


@dataclass(frozen=True)
class MissesOrSigmaConfig:
    kind: Literal["misses_or_sigma"] = "misses_or_sigma"
    delete_after_misses: int = field(default=4, metadata=bounds(ge=1))
    max_position_sigma_m: float = field(default=30.0, metadata=bounds(gt=0))
    merge_gate: Literal["position", "position_velocity", "none"] = "position"


class MissesOrSigmaDeleter(Deleter):
    def __init__(self, cfg: MissesOrSigmaConfig = MissesOrSigmaConfig(), gate_probability: float = 0.999) -> None:
        self.cfg = cfg
        self.dims = {"position": 2, "position_velocity": 4, "none": 0}[cfg.merge_gate]
        self.threshold = gate_threshold(gate_probability, max(self.dims, 1))

    def deleted(self, tracks):
        return _lost(tracks.confirmed, tracks.misses, tracks.P, self.cfg.delete_after_misses,
                     self.cfg.max_position_sigma_m)

    def duplicates(self, tracks):
        if len(tracks) < 2 or self.dims == 0:
            return np.zeros(len(tracks), dtype=bool)
        i, j = gated_pairs_within_one_set(tracks.x[:, :2], tracks.P[:, :2, :2], self.threshold)
        if self.dims == 4 and len(i):
            y = tracks.x[j, :4] - tracks.x[i, :4]
            S = tracks.P[i, :4, :4] + tracks.P[j, :4, :4]
            close = np.einsum("ki,ki->k", y, np.linalg.solve(S, y[:, :, None])[:, :, 0]) < self.threshold
            i, j = i[close], j[close]
        return _younger_of_each(i, j, tracks.confirmed, tracks.ids)


@kernel
def _lost(confirmed, misses, P, misses_limit, sigma_limit_m):
    """`deleted` track by track: confirmed with `misses_limit` misses, or a position sigma
    over `sigma_limit_m` (the largest eigenvalue by `gating.max_eigenvalue_2x2`'s closed
    form, its operations in order, tried only where the trace, its upper bound, is over)."""
    lost = np.empty(len(confirmed), np.bool_)
    for t in range(len(confirmed)):
        c00, c01, c10, c11 = P[t, 0, 0], P[t, 0, 1], P[t, 1, 0], P[t, 1, 1]
        wide = False
        if c00 + c11 > sigma_limit_m ** 2:
            half_trace = (c00 + c11) / 2
            largest = half_trace + np.sqrt(maximum(half_trace ** 2 - (c00 * c11 - c01 * c10), 0.0))
            wide = np.sqrt(largest) > sigma_limit_m
        lost[t] = (confirmed[t] and misses[t] >= misses_limit) or wide
    return lost


@kernel
def _younger_of_each(i, j, confirmed, ids):
    """Tracks to drop (T,) for the duplicate pairs (i, j), taken in order: of a pair neither
    of which is dropped yet, the tentative one goes, else the younger (the larger id)."""
    drop = np.zeros(len(confirmed), np.bool_)
    for p in range(len(i)):
        a, b = i[p], j[p]
        if drop[a] or drop[b]:
            continue
        keep_a = confirmed[a] > confirmed[b] or (confirmed[a] == confirmed[b] and ids[a] <= ids[b])
        drop[b if keep_a else a] = True
    return drop
