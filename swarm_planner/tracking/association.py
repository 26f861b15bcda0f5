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

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment

from bridge.jit import kernel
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
    every assignment (compiled), larger ones (and near ties) by the solver itself. Returns
    the lone pairs in pair order, then each contested group's in group order (the order the
    fused update sums them in)."""
    if track.size == 0:
        return track, det
    rows, cols, groups, unsolved, alone = _contests(track, det, group, d2)
    if not unsolved.size:
        return rows, cols
    rows, cols, groups = [rows], [cols], [groups]  # the lone pairs (group -1) first
    for g in unsolved.tolist():
        sel = (group == g) & ~alone
        tu, ti = np.unique(track[sel], return_inverse=True)
        du, di = np.unique(det[sel], return_inverse=True)
        matrix = np.full((len(tu), len(du)), 1e12)
        matrix[ti, di] = d2[sel]
        r, c = linear_sum_assignment(matrix)
        ok = matrix[r, c] < 1e12
        rows.append(tu[r[ok]])
        cols.append(du[c[ok]])
        groups.append(np.full(np.count_nonzero(ok), g))
    order = np.argsort(np.concatenate(groups), kind="stable")
    return np.concatenate(rows)[order], np.concatenate(cols)[order]


#: contests up to this many tracks and detections are tried exhaustively
SMALL_CONTEST = 3


@kernel
def _contests(track, det, group, d2):
    """The pairs taken - the lone ones in pair order, then the contested groups' - with
    their groups (-1: lone), the groups left to the solver (too large, or a near tie), and
    which pairs are lone. Rivals are found by sorting the pairs, so memory goes with the
    pairs, not with tracks x groups (10,000 boats' tracks and batches)."""
    k = len(track)
    key = track * (group.max() + 1) + group  # a track in a group
    by_key = np.argsort(key)
    shares_key = np.zeros(k, np.bool_)  # the track has another candidate in the group
    for q in range(1, k):
        if key[by_key[q]] == key[by_key[q - 1]]:
            shares_key[by_key[q]] = shares_key[by_key[q - 1]] = True
    per_det = np.zeros(det.max() + 1, np.int64)
    for p in range(k):
        per_det[det[p]] += 1
    alone = np.empty(k, np.bool_)
    rows, cols, groups = np.empty(k, np.int64), np.empty(k, np.int64), np.full(k, -1)
    n = 0
    for p in range(k):
        alone[p] = not shares_key[p] and per_det[det[p]] == 1
        if alone[p]:
            rows[n], cols[n] = track[p], det[p]
            n += 1
    rivals = np.flatnonzero(~alone)
    rivals = rivals[np.argsort(group[rivals], kind="mergesort")]  # by group, in pair order within
    unsolved = np.empty(len(rivals), np.int64)
    n_unsolved = lo = 0
    while lo < len(rivals):
        g, hi = group[rivals[lo]], lo
        while hi < len(rivals) and group[rivals[hi]] == g:
            hi += 1
        mine = rivals[lo:hi]
        tu, du = np.unique(track[mine]), np.unique(det[mine])
        if len(tu) > SMALL_CONTEST or len(du) > SMALL_CONTEST:
            unsolved[n_unsolved] = g
            n_unsolved += 1
        elif len(tu) == 1 or len(du) == 1:  # one track or one detection: the nearest pair
            best = mine[0]
            for p in mine:
                if d2[p] < d2[best]:
                    best = p
            rows[n], cols[n], groups[n] = track[best], det[best], g
            n += 1
        else:
            got = _best_matching(tu, du, track[mine], det[mine], d2[mine])
            if got is None:
                unsolved[n_unsolved] = g
                n_unsolved += 1
            else:
                for i in range(len(tu)):
                    if got[i] >= 0:
                        rows[n], cols[n], groups[n] = tu[i], du[got[i]], g
                        n += 1
        lo = hi
    return rows[:n], cols[:n], groups[:n], unsolved[:n_unsolved], alone


@kernel
def _best_matching(tu, du, t, d, c):
    """Of a 2-3 x 2-3 contest, the matching with the most gated pairs, then the least total
    d^2: per track (of tu) its detection's index in du (-1: none); None if the runner-up (a
    different set of pairs) is as large and within what the solver's 1e12-padded sums could
    not tell apart. Matchings are tried as itertools.permutations orders them."""
    nt, nd = len(tu), len(du)
    cost = np.full((nt, nd), np.inf)
    for p in range(len(t)):
        cost[np.searchsorted(tu, t[p]), np.searchsorted(du, d[p])] = c[p]
    short, long_ = min(nt, nd), max(nt, nd)
    masks, sizes, totals = np.empty(27, np.int64), np.empty(27, np.int64), np.empty(27)
    n_options = 0
    pick = np.zeros(short, np.int64)  # the long side's index for each of the short side's
    for code in range(long_ ** short):
        rest, distinct = code, True
        for i in range(short - 1, -1, -1):
            pick[i] = rest % long_
            rest //= long_
        for i in range(short):
            for j in range(i):
                distinct &= pick[i] != pick[j]
        if not distinct:
            continue
        mask, size, total = 0, 0, 0.0
        for i in range(short):
            a, b = (i, pick[i]) if nt <= nd else (pick[i], i)
            if cost[a, b] < np.inf:
                mask |= 1 << (a * nd + b)
                size += 1
                total += cost[a, b]
        seen = False
        for o in range(n_options):
            seen |= masks[o] == mask
        if not seen:
            masks[n_options], sizes[n_options], totals[n_options] = mask, size, total
            n_options += 1
    best = 0
    for o in range(1, n_options):
        if sizes[o] > sizes[best] or (sizes[o] == sizes[best] and totals[o] < totals[best]):
            best = o
    tolerance = 1e-9 if sizes[best] == short else 1e-2
    for o in range(n_options):
        if o != best and sizes[o] == sizes[best] and totals[o] - totals[best] < tolerance:
            return None
    out = np.full(nt, -1)
    for a in range(nt):
        for b in range(nd):
            if masks[best] >> (a * nd + b) & 1:
                out[a] = b
    return out
