"""Decentralised tracking: each boat fuses its neighbours' shared tracks into its own picture
with covariance intersection, which stays consistent whatever the (unknown) correlation
between the inputs - neighbours' tracks may already contain this boat's own detections, so
adding them as independent measurements would count information twice.

    P^-1 = w P_a^-1 + (1 - w) P_b^-1,   x = P (w P_a^-1 x_a + (1 - w) P_b^-1 x_b)

with w in [0, 1] minimising trace(P) (bounded scalar search, scipy `minimize_scalar`).
Tracks are matched by a gated 2-D assignment on the Mahalanobis distance of their positions;
unmatched neighbour tracks join the picture, so every boat ends up with the union of what the
swarm tracks.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar

from swarm_planner.tracking.association import gnn
from swarm_planner.tracking.gating import mahalanobis_sq


def covariance_intersection(xa: np.ndarray, Pa: np.ndarray, xb: np.ndarray, Pb: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """CI of two estimates; returns (x, P, w) with the trace-minimising weight w."""
    Ia, Ib = np.linalg.inv(Pa), np.linalg.inv(Pb)

    def trace(w: float) -> float:
        return float(np.trace(np.linalg.inv(w * Ia + (1.0 - w) * Ib)))

    w = float(minimize_scalar(trace, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-4}).x)
    for edge in (0.0, 1.0):  # the bounded search stays inside (0, 1); the ends may be better
        if trace(edge) < trace(w):
            w = edge
    P = np.linalg.inv(w * Ia + (1.0 - w) * Ib)
    x = P @ (w * Ia @ xa + (1.0 - w) * Ib @ xb)
    return x, 0.5 * (P + P.T), w


def fuse_pictures(x: np.ndarray, P: np.ndarray, others: list[tuple[np.ndarray, np.ndarray]],
                  threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Own tracks (x (T, d), P (T, d, d)) fused with each neighbour's (same time, same
    model): matched pairs by CI, unmatched neighbour tracks appended."""
    x, P = x.copy(), P.copy()
    for xo, Po in others:
        if len(xo) == 0:
            continue
        if len(x) == 0:
            x, P = xo.copy(), Po.copy()
            continue
        rows, cols = gnn(mahalanobis_sq(x[:, :2], P[:, :2, :2], xo[:, :2], Po[:, :2, :2]), threshold)
        for r, c in zip(rows.tolist(), cols.tolist()):
            x[r], P[r], _ = covariance_intersection(x[r], P[r], xo[c], Po[c])
        rest = np.setdiff1d(np.arange(len(xo)), cols)
        x, P = np.concatenate([x, xo[rest]]), np.concatenate([P, Po[rest]])
    return x, P
