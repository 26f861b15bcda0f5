"""Kalman predictor and updater on batches of tracks (numpy), checked against filterpy.

`predict` moves every track to a time with one F and Q (tracks share the model). `update`
folds any number of position measurements into each track at once in information form,
P+^-1 = P^-1 + sum H^T R_k^-1 H, which for simultaneous independent measurements equals
filterpy's sequential `update` calls exactly (linear Gaussian). `update_one` is the standard
gain form for one measurement per track (Joseph form for the covariance, as filterpy).
"""

from __future__ import annotations

import numpy as np

from swarm_planner.tracking.models import LinearMotionModel


def predict(model: LinearMotionModel, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """x (T, d), P (T, d, d) propagated by dt seconds."""
    if dt == 0 or len(x) == 0:
        return x, P
    F, Q = model.FQ(dt)
    return x @ F.T, F @ P @ F.T + Q


def innovation(model: LinearMotionModel, x: np.ndarray, P: np.ndarray, z: np.ndarray,
               R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Innovations y = z - Hx (T, 2) and their covariances S = HPH^T + R (T, 2, 2)."""
    H = model.H
    return z - x @ H.T, H @ P @ H.T + R


def update_one(model: LinearMotionModel, x: np.ndarray, P: np.ndarray, z: np.ndarray,
               R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One measurement z (T, 2), R (T, 2, 2) per track; Joseph-form covariance."""
    H = model.H
    y, S = innovation(model, x, P, z, R)
    K = P @ H.T @ np.linalg.inv(S)
    x_new = x + np.einsum("tij,tj->ti", K, y)
    I_KH = np.eye(model.dim) - K @ H
    P_new = I_KH @ P @ np.swapaxes(I_KH, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def update_many(model: LinearMotionModel, x: np.ndarray, P: np.ndarray, track_of: np.ndarray,
                z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fold measurements z (k, 2), R (k, 2, 2) into the tracks `track_of` (k,) names
    (several per track allowed), information form; tracks without one are unchanged."""
    if len(z) == 0:
        return x, P
    H = model.H
    Rinv = np.linalg.inv(R)
    info = np.linalg.inv(P)
    vec = np.einsum("tij,tj->ti", info, x)
    np.add.at(info, track_of, H.T @ Rinv @ H)
    np.add.at(vec, track_of, np.einsum("ij,kjl,kl->ki", H.T, Rinv, z))
    touched = np.unique(track_of)
    x, P = x.copy(), P.copy()
    P_t = np.linalg.inv(info[touched])
    P[touched] = 0.5 * (P_t + np.swapaxes(P_t, 1, 2))
    x[touched] = np.einsum("tij,tj->ti", P[touched], vec[touched])
    return x, P
