"""Mahalanobis gating: which detection may belong to which track.

d^2 = y^T S^-1 y with y = z - Hx and S = H P H^T + R (track and detection covariances), kept
when below the chi-square quantile of 2 degrees of freedom at the gate probability
(0.999: 13.8).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2


def gate_threshold(probability: float) -> float:
    return float(chi2.ppf(probability, 2))


def mahalanobis_sq(pos: np.ndarray, pos_cov: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
    """d^2 for every (track, detection) pair: pos (T, 2), pos_cov (T, 2, 2), z (D, 2),
    R (D, 2, 2) -> (T, D). 2x2 inverses in closed form."""
    y = z[None, :, :] - pos[:, None, :]
    S = pos_cov[:, None, :, :] + R[None, :, :, :]
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    y0, y1 = y[..., 0], y[..., 1]
    return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / det
