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
