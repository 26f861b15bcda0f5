"""Mahalanobis gating: which detection may belong to which track.

d^2 = y^T S^-1 y with y = z - Hx and S = H P H^T + R (track and detection covariances), kept
when below the chi-square quantile of 2 degrees of freedom at the gate probability
(0.999: 13.8). Small problems compute d^2 for every pair at once; large ones first keep the
pairs within a Euclidean bound (cKDTree), which no gated pair can exceed.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import gammaincinv


def gate_threshold(probability: float, dof: int = 2) -> float:
    """The chi-square quantile of `dof` degrees of freedom at `probability`: 2 gammaincinv(dof
    / 2, p), the very expression of scipy.stats.chi2.ppf, without importing scipy.stats (a
    second of start-up for every mission process)."""
    return float(2.0 * gammaincinv(dof / 2, probability))


def mahalanobis_sq(pos: np.ndarray, pos_cov: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
    """d^2 for every (track, detection) pair: pos (T, 2), pos_cov (T, 2, 2), z (D, 2),
    R (D, 2, 2) -> (T, D). 2x2 inverses in closed form, entry by entry."""
    y0 = z[None, :, 0] - pos[:, None, 0]
    y1 = z[None, :, 1] - pos[:, None, 1]
    a = pos_cov[:, None, 0, 0] + R[None, :, 0, 0]
    b = pos_cov[:, None, 0, 1] + R[None, :, 0, 1]
    c = pos_cov[:, None, 1, 0] + R[None, :, 1, 0]
    d = pos_cov[:, None, 1, 1] + R[None, :, 1, 1]
    return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / (a * d - b * c)


def pair_mahalanobis_sq(pa: np.ndarray, ca: np.ndarray, pb: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """d^2 of paired rows: positions (K, 2) and covariances (K, 2, 2), S = ca + cb."""
    y = pb - pa
    S = ca + cb
    a, b, c, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1]
    y0, y1 = y[:, 0], y[:, 1]
    return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / (a * d - b * c)


def max_eigenvalue_2x2(c: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of each symmetric 2x2 matrix (K, 2, 2), closed form."""
    half_trace = (c[:, 0, 0] + c[:, 1, 1]) / 2
    det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] * c[:, 1, 0]
    return half_trace + np.sqrt(np.maximum(half_trace ** 2 - det, 0.0))


def gate_radius(threshold: float, ca: np.ndarray, cb: np.ndarray) -> float:
    """A Euclidean radius no gated pair can exceed: sqrt(threshold * largest eigenvalue of
    any S), bounded by the largest eigenvalues of either side. Used to pre-select pairs
    before computing Mahalanobis distances."""
    lam = lambda c: float(max_eigenvalue_2x2(c).max()) if len(c) else 0.0  # noqa: E731
    return float(np.sqrt(threshold * (lam(ca) + lam(cb))))


DENSE_PAIRS = 4096


def candidate_pairs(pa: np.ndarray, pb: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows of a, rows of b) within `radius` of each other, in row-major order: brute force
    for small sets, a cKDTree sparse distance matrix for large ones."""
    if len(pa) == 0 or len(pb) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    if len(pa) * len(pb) <= DENSE_PAIRS:
        d = pa[:, None, :] - pb[None, :, :]
        return np.nonzero(d[..., 0] ** 2 + d[..., 1] ** 2 <= radius * radius)
    m = cKDTree(pa).sparse_distance_matrix(cKDTree(pb), radius, output_type="ndarray")  # no sparse matrix set-up
    order = np.lexsort((m["j"], m["i"]))  # row-major, as brute force: the same results either way
    return m["i"][order].astype(int), m["j"][order].astype(int)


def gated_pairs(pos: np.ndarray, pos_cov: np.ndarray, z: np.ndarray, R: np.ndarray,
                threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(track rows, detection rows, d^2) of the pairs inside the gate, in track-major order
    (every pair's d^2 at once for small problems, cKDTree candidates for large ones)."""
    if len(pos) == 0 or len(z) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0)
    if len(pos) * len(z) <= DENSE_PAIRS:
        d2 = mahalanobis_sq(pos, pos_cov, z, R)
        ti, di = np.nonzero(d2 < threshold)
        return ti, di, d2[ti, di]
    ti, di = candidate_pairs(pos, z, gate_radius(threshold, pos_cov, R))
    d2 = pair_mahalanobis_sq(pos[ti], pos_cov[ti], z[di], R[di])
    inside = d2 < threshold
    return ti[inside], di[inside], d2[inside]
