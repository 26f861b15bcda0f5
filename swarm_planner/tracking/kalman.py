"""Kalman predictor and updaters on batches of tracks (numpy, the per-scan loops compiled
with numba), checked against filterpy.

`predict` moves every track to a time with its motion model. `update_many` folds any number
of position measurements into each track: a track's several measurements fused into one
first, then one gain-form update per track, which for independent measurements of a linear
Gaussian model equals filterpy's sequential `update` calls (and the information form's
P+^-1 = P^-1 + sum H^T R_k^-1 H). `update_one` is the standard
gain form for one measurement per track (Joseph form for the covariance, as filterpy).
`update_pairs` is the gain form for (track, measurement) pairs, one posterior per pair with
the measurement's log-likelihood (`loglik_pairs`: the log-likelihoods alone);
`reduce_mixture` moment-matches weighted posteriors to one Gaussian per track, and
`hypotheses_mixture` does both for PDA/JPDA's hypotheses: the updaters of PDA/JPDA and of
the IMM's models.
"""

from __future__ import annotations

import numpy as np

from bridge.jit import kernel
from swarm_planner.tracking.gating import repeated
from swarm_planner.tracking.models import MotionModel

LOG_2PI = float(np.log(2 * np.pi))


def predict(model: MotionModel, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """x (T, d), P (T, d, d) propagated by dt seconds."""
    if dt == 0 or len(x) == 0:
        return x, P
    return model.predict(x, P, dt)


def innovation(model: MotionModel, x: np.ndarray, P: np.ndarray, z: np.ndarray,
               R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Innovations y = z - Hx (T, 2) and their covariances S = HPH^T + R (T, 2, 2)."""
    H = model.H
    return z - x @ H.T, H @ P @ H.T + R


def update_one(model: MotionModel, x: np.ndarray, P: np.ndarray, z: np.ndarray,
               R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One measurement z (T, 2), R (T, 2, 2) per track; Joseph-form covariance."""
    H = model.H
    y, S = innovation(model, x, P, z, R)
    K = P @ H.T @ np.linalg.inv(S)
    x_new = x + np.einsum("tij,tj->ti", K, y)
    I_KH = np.eye(model.dim) - K @ H
    P_new = I_KH @ P @ np.swapaxes(I_KH, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def update_many(x: np.ndarray, P: np.ndarray, track_of: np.ndarray,
                z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fold position measurements z (k, 2), R (k, 2, 2) into the tracks `track_of` (k,)
    names (several per track allowed), the states' first two entries being the position;
    tracks without one are unchanged. A track's measurements are first fused into one,
    R^-1 = sum R_k^-1 and z = R sum R_k^-1 z_k (they all see the position, so for a linear
    Gaussian model this is exactly filterpy's sequential `update` calls, or the information
    form's P+^-1 = P^-1 + sum H^T R_k^-1 H); then every touched track takes one batched
    gain-form update, its 2x2 innovation covariance inverted in closed form (no
    LAPACK call: scans of a few tracks are dominated by such fixed costs). When some track
    has several, every touched track's measurements go through the fusion (one measurement
    comes back within rounding of itself): one path, fewer array operations."""
    if len(z) == 0:
        return x, P
    if _repeats(track_of):  # a track with several: fuse them
        touched = np.bincount(track_of).nonzero()[0]
        info, vec = information_sums(len(touched), np.searchsorted(touched, track_of), z, R)
        R = inverse_2x2(info)[0]
        z, track_of = np.einsum("kij,kj->ki", R, vec), touched
    return _gain_updated(x, P, track_of, z, R)


@kernel
def _repeats(rows):
    """Whether some row (>= 0) comes more than once: bincount's answer without its array."""
    seen = np.zeros(rows.max() + 1, np.bool_)
    for r in rows:
        if seen[r]:
            return True
        seen[r] = True
    return False


@kernel
def _gain_updated(x, P, rows, z, R):
    """Copies of x, P where each track `rows[k]` (distinct) took measurement k:
    `pair_innovations` then `pair_posteriors`, their operations in their order (S^-1 as
    `inverse_2x2`)."""
    x_new, P_new = x.copy(), P.copy()
    xr, Pr = np.empty(x.shape[1]), np.empty(P.shape[1:])
    for k in range(len(rows)):
        r = rows[k]
        _, s00, s01, s10, s11 = innovation_inverse(P[r], R[k])
        _gain_form(x[r], P[r], z[k, 0] - x[r, 0], z[k, 1] - x[r, 1], s00, s01, s10, s11, xr, Pr)
        x_new[r], P_new[r] = xr, Pr
    return x_new, P_new


@kernel(inline="always")
def innovation_inverse(P, R):
    """det S and the entries of S^-1 (row-major) for S = P[:2, :2] + R of one pair: the
    operations of `inverse_2x2` on `pair_innovations`' S, in their order."""
    a, b = P[0, 0] + R[0, 0], P[0, 1] + R[0, 1]
    c, d = P[1, 0] + R[1, 0], P[1, 1] + R[1, 1]
    det = a * d - b * c
    return det, d / det, -b / det, -c / det, a / det


@kernel(inline="always")
def _gain_form(x, P, y0, y1, s00, s01, s10, s11, x_out, P_out):
    """x_out, P_out (not x, P): the posterior of prior x (d,), P (d, d) on the position
    innovation y with S^-1 = [[s00, s01], [s10, s11]], K = P H^T S^-1, symmetrised:
    `pair_posteriors`' operations in its order."""
    for a in range(len(x)):
        g0 = P[a, 0] * s00 + P[a, 1] * s10
        g1 = P[a, 0] * s01 + P[a, 1] * s11
        x_out[a] = x[a] + (g0 * y0 + g1 * y1)
        for b in range(len(x)):
            P_out[a, b] = P[a, b] - (g0 * P[0, b] + g1 * P[1, b])
    for a in range(len(x)):
        for b in range(a):
            P_out[a, b] = P_out[b, a] = 0.5 * (P_out[a, b] + P_out[b, a])


_INVERSES: dict[tuple[bytes, int], np.ndarray] = {}


def inverse(A: np.ndarray) -> np.ndarray:
    """np.linalg.inv of a stack (k, d, d), read-only. A stack of one repeated matrix (every
    detection of a sensor has the same covariance) is inverted once and its stack of k
    remembered, which gives the same numbers without a LAPACK call, a comparison and a
    repeat per matrix and scan: repetition is told by the bytes (one bytes comparison)."""
    k = len(A)
    if not k or not repeated(A):
        inv = np.linalg.inv(A)
        inv.flags.writeable = False
        return inv
    one = A[0].tobytes()
    inv = _INVERSES.get((one, k))
    if inv is None:
        if len(_INVERSES) > 256:
            _INVERSES.clear()
        inv = _INVERSES[(one, k)] = np.repeat(np.linalg.inv(A[:1]), k, axis=0)
        inv.flags.writeable = False
    return inv


def inverse_2x2(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses and determinants of 2x2 matrices (k, 2, 2), closed form."""
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    # the adjugate [[d, -b], [-c, a]]: S with both axes reversed, transposed, signed
    return S[:, ::-1, ::-1].swapaxes(1, 2) * _ADJUGATE_SIGN / det[:, None, None], det


_ADJUGATE_SIGN = np.array([[1.0, -1.0], [-1.0, 1.0]])


def pair_innovations(x: np.ndarray, P: np.ndarray, z: np.ndarray,
                     R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per (prior, measurement) pair: y = z - Hx, S^-1 and det S (S = HPH^T + R)."""
    Sinv, det = inverse_2x2(P[:, :2, :2] + R)
    return z - x[:, :2], Sinv, det


def pair_posteriors(x: np.ndarray, P: np.ndarray, y: np.ndarray,
                    Sinv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = P[:, :, :2] @ Sinv
    x_new = x + (K @ y[:, :, None])[:, :, 0]  # a batched matmul: less fixed cost than einsum
    P_new = P - K @ P[:, :2, :]
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def pair_loglik(y: np.ndarray, Sinv: np.ndarray, det: np.ndarray) -> np.ndarray:
    m = np.einsum("ki,kij,kj->k", y, Sinv, y)
    return -0.5 * m - LOG_2PI - 0.5 * np.log(det)


def update_pairs(x: np.ndarray, P: np.ndarray, z: np.ndarray,
                 R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Posterior of each (prior, measurement) pair - priors x (k, d), P (k, d, d) with their
    positions first, measurements z (k, 2), R (k, 2, 2) - and the measurement's
    log-likelihood log N(z; Hx, S), S = HPH^T + R: (x+, P+ = P - K S K^T, loglik (k,))."""
    y, Sinv, det = pair_innovations(x, P, z, R)
    return *pair_posteriors(x, P, y, Sinv), pair_loglik(y, Sinv, det)


def loglik_pairs(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
    """`update_pairs`' log-likelihoods alone (k,)."""
    return pair_loglik(*pair_innovations(x, P, z, R))


def reduce_mixture(n: int, of: np.ndarray, w: np.ndarray, x: np.ndarray,
                   P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moment-matched Gaussian per group: components x (k, d), P (k, d, d) with weights w
    (k,) summing to one within each group `of` (k,) in [0, n):
    mean = sum w x, cov = sum w (P + (x - mean)(x - mean)^T)."""
    mean = group_sum(n, of, w[:, None] * x)
    dx = x - mean[of]
    cov = group_sum(n, of, w[:, None, None] * (P + dx[:, :, None] * dx[:, None, :]))
    return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))


@kernel
def hypotheses_mixture(x0: np.ndarray, P0: np.ndarray, pair_of: np.ndarray, y: np.ndarray, Sinv: np.ndarray,
                       beta_miss: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PDA/JPDA's posterior per track, moment-matched: priors x0 (u, d), P0 (u, d, d) (the
    hypothesis 'missed', weight beta_miss (u,)) and pairs k taking track pair_of[k]'s
    gain-form update on innovation y[k] with S^-1 = Sinv[k] (weight beta[k]); weights sum to
    one per track. `pair_posteriors` then `reduce_mixture`, summed in the same order, in one
    compiled pass: a scan's JPDA layers are many and small."""
    u, k, dim = x0.shape[0], len(pair_of), x0.shape[1]
    xp, Pp = np.empty((k, dim)), np.empty((k, dim, dim))
    for p in range(k):
        _gain_form(x0[pair_of[p]], P0[pair_of[p]], y[p, 0], y[p, 1], Sinv[p, 0, 0], Sinv[p, 0, 1], Sinv[p, 1, 0],
                   Sinv[p, 1, 1], xp[p], Pp[p])
    mean, cov = np.zeros((u, dim)), np.zeros((u, dim, dim))
    for i in range(u):
        mean[i] += beta_miss[i] * x0[i]
    for p in range(k):
        mean[pair_of[p]] += beta[p] * xp[p]
    dx = np.empty(dim)
    for i in range(u):
        _add_moment(cov[i], beta_miss[i], x0[i], P0[i], mean[i], dx)
    for p in range(k):
        _add_moment(cov[pair_of[p]], beta[p], xp[p], Pp[p], mean[pair_of[p]], dx)
    for i in range(u):
        for a in range(dim):
            for b in range(a):
                cov[i, a, b] = cov[i, b, a] = 0.5 * (cov[i, a, b] + cov[i, b, a])
    return mean, cov


@kernel(inline="always")
def _add_moment(cov, w, x, P, mean, dx):
    """cov += w (P + (x - mean)(x - mean)^T), dx the scratch for x - mean."""
    for a in range(len(x)):
        dx[a] = x[a] - mean[a]
    for a in range(len(x)):
        for b in range(len(x)):
            cov[a, b] += w * (P[a, b] + dx[a] * dx[b])


def group_sum(n: int, group: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per group in [0, n), the sum of the rows of `values` (k, ...) whose `group` (k,) it
    is, from zero (np.add.at: at a scan's sizes cheaper than a bincount, measured)."""
    out = np.zeros((n, *values.shape[1:]))
    np.add.at(out, group, values)
    return out


def information_sums(n: int, group: np.ndarray, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per group in [0, n), its position measurements z (k, 2), R (k, 2, 2) in information
    form: sum R_k^-1 (n, 2, 2) and sum R_k^-1 z_k (n, 2)."""
    Rinv = inverse(R)
    return group_sum(n, group, Rinv), group_sum(n, group, np.einsum("kij,kj->ki", Rinv, z))
