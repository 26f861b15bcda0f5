"""The association role: which detections of a scan update which tracks, and how.

An `Associator` takes the predicted tracks and a scan, folds the detections into the tracks
through the filter, and says which tracks were hit and which detections were used (the
rest may start tracks). Unlike Stone Soup's, which hand hypotheses back to the tracker, an
associator runs the update itself: JPDA takes a scan's batches one sensor after another,
each sensor's probabilities computed on the estimates the previous sensors left.

Global nearest neighbour (`gnn`, this module): per sensor scan, detections and tracks are
paired by `scipy.optimize.linear_sum_assignment` on the gated Mahalanobis distances: each
track takes at most one detection of a batch and each detection at most one track (Stone
Soup's GNNWith2DAssignment); a track hit by several boats takes one detection from each.
JPDA (`jpda`) is in `jpda.py`.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment

from swarm_planner.tracking.filters import Filter
from swarm_planner.tracking.gating import gated_pairs
from swarm_planner.tracking.measurement import Scan
from swarm_planner.tracking.tracks import TrackTable


class Associator(ABC):
    @abstractmethod
    def associate(self, tracks: TrackTable, filt: Filter, scan: Scan,
                  threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """Update the (predicted) tracks with the scan's detections, gated at d^2 <
        `threshold`; returns (hit (T,), used (D,)) as booleans."""


@dataclass(frozen=True)
class GnnConfig:
    """Global nearest neighbour: one 2-D assignment per sensor batch."""

    kind: Literal["gnn"] = "gnn"


class GnnAssociator(Associator):
    def __init__(self, cfg: GnnConfig = GnnConfig()) -> None:
        self.cfg = cfg

    def associate(self, tracks, filt, scan, threshold):
        hit = np.zeros(len(tracks), dtype=bool)
        used = np.zeros(len(scan), dtype=bool)
        pos, pos_cov = tracks.x[:, :2], tracks.P[:, :2, :2]
        ti, di, d2 = gated_pairs(pos, pos_cov, scan.z, scan.R, threshold)
        if ti.size:
            rows, cols = gnn_sparse(ti, di, scan.group[di], d2)
            hit[rows] = True
            used[cols] = True
            filt.update(tracks, rows, scan.z[cols], scan.R[cols])
        return hit, used


def gnn(d2: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(track rows, detection columns) of the gated 2-D assignment minimising total d^2, in
    row order. Gated pairs that share neither row nor column are that assignment as they are
    (any other drops one of them), so the solver runs only on contests."""
    inside = d2 < threshold
    per_row, per_col = inside.sum(axis=1), inside.sum(axis=0)
    if per_row.max(initial=0) <= 1 and per_col.max(initial=0) <= 1:  # no contest: every gated pair
        return inside.nonzero()
    rows, cols = per_row.nonzero()[0], per_col.nonzero()[0]
    sub = np.where(inside[np.ix_(rows, cols)], d2[np.ix_(rows, cols)], threshold * 1e3)
    r, c = linear_sum_assignment(sub)
    ok = sub[r, c] < threshold
    return rows[r[ok]], cols[c[ok]]


def gnn_sparse(track: np.ndarray, det: np.ndarray, group: np.ndarray, d2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GNN over gated candidate pairs (track, det, d2), one 2-D assignment per `group` (the
    sensor scan each detection came from). Pairs without rivals - their track has no other
    candidate in that group and their detection no other track - are taken directly.
    Contested groups are solved as `linear_sum_assignment` on d^2 with forbidden pairs at
    1e12 would: the most pairs, then the least total d^2; contests of up to 3 x 3 by trying
    every assignment in plain Python, larger ones (and near ties) by the solver itself."""
    if track.size == 0:
        return track, det
    key = track * (int(group.max()) + 1) + group if np.count_nonzero(group) else track
    alone = (np.bincount(key)[key] == 1) & (np.bincount(det)[det] == 1)
    if np.count_nonzero(alone) == len(alone):
        return track, det
    rivals = (~alone).nonzero()[0]
    contested: dict[int, dict[tuple[int, int], float]] = {}  # group -> {(track, det): d2}
    for t, d, g, c in zip(track[rivals].tolist(), det[rivals].tolist(), group[rivals].tolist(), d2[rivals].tolist()):
        contested.setdefault(g, {})[(t, d)] = c
    taken: list[tuple[int, int]] = []
    for g in sorted(contested):
        cost = contested[g]
        tu, du = sorted({t for t, _ in cost}), sorted({d for _, d in cost})
        best = _small_assignment(cost, tu, du)
        if best is None:
            t_at, d_at = {t: i for i, t in enumerate(tu)}, {d: i for i, d in enumerate(du)}
            matrix = np.full((len(tu), len(du)), 1e12)
            for (t, d), c in cost.items():
                matrix[t_at[t], d_at[d]] = c
            r, c = linear_sum_assignment(matrix)
            best = [(tu[i], du[j]) for i, j in zip(r.tolist(), c.tolist()) if matrix[i, j] < 1e12]
        taken.extend(best)
    rows = np.array([t for t, _ in taken], dtype=track.dtype)
    cols = np.array([d for _, d in taken], dtype=det.dtype)
    return np.concatenate([track[alone], rows]), np.concatenate([det[alone], cols])


#: contests up to this many tracks and detections are tried exhaustively
SMALL_CONTEST = 3


def _small_assignment(cost: dict[tuple[int, int], float], tu: list[int],
                      du: list[int]) -> list[tuple[int, int]] | None:
    """The assignment of a small contest with the most gated pairs, then the least total d^2,
    as (track, det) in track order; None if it is too large, or if the runner-up is within
    what the solver's 1e12-padded sums could not tell apart."""
    if len(tu) > SMALL_CONTEST or len(du) > SMALL_CONTEST:
        return None
    if len(tu) == 1 or len(du) == 1:  # one track or one detection: the nearest pair
        return [min(cost, key=cost.__getitem__)]
    options: dict[frozenset, tuple[int, float]] = {}
    if len(tu) <= len(du):
        matchings = ([(t, d) for t, d in zip(tu, perm)] for perm in itertools.permutations(du, len(tu)))
    else:
        matchings = ([(t, d) for t, d in zip(perm, du)] for perm in itertools.permutations(tu, len(du)))
    for matching in matchings:
        chosen = frozenset(p for p in matching if p in cost)
        options[chosen] = (-len(chosen), sum(cost[p] for p in chosen))
    ranked = sorted(options.items(), key=lambda kv: kv[1])
    (best, (size, total)), runner_up = ranked[0], ranked[1:2]
    full = -size == min(len(tu), len(du))
    if runner_up and runner_up[0][1][0] == size and runner_up[0][1][1] - total < (1e-9 if full else 1e-2):
        return None
    return sorted(best)
