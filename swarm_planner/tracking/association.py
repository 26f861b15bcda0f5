"""Global nearest neighbour association: a 2-D assignment of detections to tracks.

Per sensor scan, detections and tracks are paired by `scipy.optimize.linear_sum_assignment`
on the Mahalanobis distances, pairs outside the gate forbidden: each track takes at most one
detection of a scan and each detection at most one track (Stone Soup's GNNWith2DAssignment).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def gnn(d2: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(track rows, detection columns) of the gated 2-D assignment minimising total d^2."""
    inside = d2 < threshold
    rows = np.flatnonzero(inside.any(axis=1))
    cols = np.flatnonzero(inside.any(axis=0))
    if rows.size == 0:
        return rows, cols
    sub = np.where(inside[np.ix_(rows, cols)], d2[np.ix_(rows, cols)], threshold * 1e3)
    r, c = linear_sum_assignment(sub)
    ok = sub[r, c] < threshold
    return rows[r[ok]], cols[c[ok]]


def gnn_sparse(track: np.ndarray, det: np.ndarray, group: np.ndarray, d2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GNN over gated candidate pairs (track, det, d2), one 2-D assignment per `group` (the
    sensor scan each detection came from). Pairs without rivals - their track has no other
    candidate in that group and their detection no other track - are taken directly; only
    contested groups go to `linear_sum_assignment`."""
    if track.size == 0:
        return track, det
    key = track.astype(np.int64) * (int(group.max()) + 1) + group
    _, kinv, kcount = np.unique(key, return_inverse=True, return_counts=True)
    _, dinv, dcount = np.unique(det, return_inverse=True, return_counts=True)
    alone = (kcount[kinv] == 1) & (dcount[dinv] == 1)
    rows, cols = [track[alone]], [det[alone]]
    for g in np.unique(group[~alone]).tolist():
        sel = np.flatnonzero(~alone & (group == g))
        tu, ti = np.unique(track[sel], return_inverse=True)
        du, di = np.unique(det[sel], return_inverse=True)
        cost = np.full((len(tu), len(du)), 1e12)
        cost[ti, di] = d2[sel]
        r, c = linear_sum_assignment(cost)
        ok = cost[r, c] < 1e12
        rows.append(tu[r[ok]])
        cols.append(du[c[ok]])
    return np.concatenate(rows), np.concatenate(cols)
