"""Mahalanobis gating: which detection may belong to which track.

d^2 = y^T S^-1 y with y = z - Hx and S = H P H^T + R (track and detection covariances), kept
when below the chi-square quantile of 2 degrees of freedom at the gate probability
(0.999: 13.8). Problems of up to `COMPILED_PAIRS` pairs try every pair in one compiled
pass (numba); larger ones first keep the pairs within a Euclidean bound (`ball_pairs`),
which no gated pair can exceed. That bound is each track's own: one wide track (a target
that left every sensor, sigma tens of metres) must not widen every other track's search to
its radius, which made a cluttered scan's candidates nearly every pair.
"""

from __future__ import annotations

from itertools import chain

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import gammaincinv

from bridge.jit import kernel


def gate_threshold(probability: float, dof: int = 2) -> float:
    """The chi-square quantile of `dof` degrees of freedom at `probability`: 2 gammaincinv(dof
    / 2, p), the very expression of scipy.stats.chi2.ppf, without importing scipy.stats (a
    second of start-up for every mission process)."""
    return float(2.0 * gammaincinv(dof / 2, probability))


def mahalanobis_sq(pos: np.ndarray, pos_cov: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
    """d^2 for every (track, detection) pair: pos (T, 2), pos_cov (T, 2, 2), z (D, 2),
    R (D, 2, 2) -> (T, D). 2x2 inverses in closed form, entry by entry; when every
    detection has the same covariance (one sensor model), S is per track, (T, 1), which
    gives the same numbers with a third fewer (T, D) operations."""
    if len(R) > 1 and repeated(R):
        R = R[:1]
    y0 = np.subtract.outer(pos[:, 0], z[:, 0])  # the sign of y does not change d^2
    y1 = np.subtract.outer(pos[:, 1], z[:, 1])
    a = pos_cov[:, None, 0, 0] + R[None, :, 0, 0]
    b = pos_cov[:, None, 0, 1] + R[None, :, 0, 1]
    c = pos_cov[:, None, 1, 0] + R[None, :, 1, 0]
    d = pos_cov[:, None, 1, 1] + R[None, :, 1, 1]
    return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / (a * d - b * c)


def repeated(A: np.ndarray) -> bool:
    """Whether every row of the stack A (k, ...) is the first, bit for bit (one bytes
    comparison: a sensor's detections share one covariance)."""
    raw = A.tobytes()
    return raw == raw[:len(raw) // len(A)] * len(A) if len(A) else True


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


#: Euclidean bounds are widened by this factor against the rounding of the closed-form
#: eigenvalues and of the tree's distances, so that a pair on a gate's edge is never lost.
RADIUS_MARGIN = 1.0 + 1e-9


def _largest_eigenvalue(c: np.ndarray) -> float:
    """The largest eigenvalue of any of the 2x2 matrices c (K, 2, 2); 0 for none."""
    return float(max_eigenvalue_2x2(c).max()) if len(c) else 0.0


def gate_radii(threshold: float, ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Per row of a, a Euclidean radius no gated pair of it can exceed: sqrt(threshold *
    (largest eigenvalue of its covariance + the largest of any of b's)), since |y|^2 <=
    d^2 lambda_max(S) and lambda_max(S) <= lambda_max(ca_i) + lambda_max(cb_j)."""
    return np.sqrt(threshold * (max_eigenvalue_2x2(ca) + _largest_eigenvalue(cb))) * RADIUS_MARGIN


#: Above this many candidates (points of b in the bands of a's balls) the sweep of
#: `ball_pairs` gives way to a cKDTree, whose work stays bounded however the points cluster.
SWEEP_MAX_CANDIDATES = 1 << 18


def ball_pairs(pa: np.ndarray, pb: np.ndarray, radius_a: np.ndarray,
               row_major: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(rows of a, rows of b) with |a_i - b_j|^2 <= radius_a[i]^2, row-major (or in no
    particular order, for a caller that only collects them).

    A sweep along b's wider axis (north or east): b sorted along it once, each row's band
    [c_i - r_i, c_i + r_i] found by binary search, the band's points checked - a few array
    operations for the whole set, where a cKDTree costs a build and a Python list per row
    (the tree is kept for bands too full to check point by point). The bands are widened by
    a hair against rounding; the exact test decides."""
    if len(pa) == 0 or len(pb) == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    a_cols, b_cols = np.array(pa.T), np.array(pb.T)  # contiguous columns: the fast path of every gather
    axis = int(b_cols[1].max() - b_cols[1].min() > b_cols[0].max() - b_cols[0].min())
    order = np.argsort(b_cols[axis], kind="stable")
    centre = a_cols[axis]
    # a hair wider than the radius (never 0: a zero radius still takes the points on its centre)
    reach = radius_a + (np.abs(centre) + radius_a) * 1e-12 + 1e-300
    n = len(pa)
    ends = np.searchsorted(b_cols[axis][order], np.concatenate([centre - reach, centre + reach]))  # both ends
    lo = ends[:n]
    counts = ends[n:] - lo
    total = int(counts.sum())
    if total > SWEEP_MAX_CANDIDATES:
        return _tree_ball_pairs(pa, pb, radius_a)
    i = np.repeat(np.arange(n), counts)
    j = order[np.arange(total) + np.repeat(lo - (np.cumsum(counts) - counts), counts)]
    i, j = _inside(a_cols, b_cols, radius_a, i, j)
    return np.divmod(np.sort(i * len(pb) + j), len(pb)) if row_major else (i, j)


def _inside(a_cols: np.ndarray, b_cols: np.ndarray, radius_a: np.ndarray, i: np.ndarray,
            j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The candidate pairs (i, j) with |a_i - b_j|^2 <= radius_a[i]^2, the squares summed as
    brute force sums them; a and b as (2, n) columns."""
    d0, d1 = a_cols[0][i] - b_cols[0][j], a_cols[1][i] - b_cols[1][j]
    inside = d0 * d0 + d1 * d1 <= radius_a[i] ** 2
    return i[inside], j[inside]


def _tree_ball_pairs(pa: np.ndarray, pb: np.ndarray, radius_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`ball_pairs` by one ball query of b's cKDTree per row of a (its list sorted), the
    exact test applied to what it finds."""
    found = cKDTree(pb).query_ball_point(pa, radius_a * RADIUS_MARGIN, return_sorted=True)
    counts = np.fromiter(map(len, found), dtype=np.intp, count=len(found))
    i = np.repeat(np.arange(len(pa)), counts)
    j = np.fromiter(chain.from_iterable(found), dtype=np.intp, count=len(i))
    return _inside(np.array(pa.T), np.array(pb.T), radius_a, i, j)


def pairs_within_one_set(pos: np.ndarray, cov: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs i < j (row-major) of one set (tracks) that may gate on each other,
    d^2 < threshold with S = cov_i + cov_j: |y|^2 < threshold lambda_max(S) <= 2 threshold
    max(lambda_i, lambda_j), so each such pair is in the ball of its wider member, radius
    sqrt(2 threshold lambda)."""
    radius = np.sqrt(2.0 * threshold * max_eigenvalue_2x2(cov)) * RADIUS_MARGIN
    a, b = ball_pairs(pos, pos, radius, row_major=False)  # ordered by the unique below
    n = len(pos)
    key = np.unique(np.minimum(a, b) * n + np.maximum(a, b))  # each pair once, in order
    lo, hi = np.divmod(key, n)
    upper = lo < hi
    return lo[upper], hi[upper]


def gated_pairs_within_one_set(pos: np.ndarray, cov: np.ndarray, threshold: float,
                               group: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The pairs i < j (row-major) of one set with d^2 < threshold (`pair_mahalanobis_sq`
    of i then j, bit for bit), of different groups if `group` (k,) is given: duplicate
    tracks, or detections of different boats that start one track. Compiled over every
    pair up to `COMPILED_PAIRS`, else the candidates of `pairs_within_one_set`."""
    if len(pos) ** 2 <= COMPILED_PAIRS:
        return _every_pair_within_one_set(pos, cov, np.arange(len(pos)) if group is None else group, threshold)
    i, j = pairs_within_one_set(pos, cov, threshold)
    if group is not None:
        apart = group[i] != group[j]
        i, j = i[apart], j[apart]
    close = pair_mahalanobis_sq(pos[i], cov[i], pos[j], cov[j]) < threshold
    return i[close], j[close]


@kernel
def _every_pair_within_one_set(pos, cov, group, threshold):
    n = 0
    out_i, out_j = np.empty(len(pos) * len(pos) // 2 + 1, np.int64), np.empty(len(pos) * len(pos) // 2 + 1, np.int64)
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            if group[i] == group[j]:
                continue
            m = _d2(pos[i, 0], pos[i, 1], cov[i], pos[j, 0], pos[j, 1], cov[j])
            if m < threshold:
                out_i[n], out_j[n] = i, j
                n += 1
    return out_i[:n], out_j[:n]


@kernel(inline="always")
def _d2(a0, a1, ca, b0, b1, cb):
    """`pair_mahalanobis_sq` of one pair, the same operations in the same order."""
    y0, y1 = b0 - a0, b1 - a1
    a, b = ca[0, 0] + cb[0, 0], ca[0, 1] + cb[0, 1]
    c, d = ca[1, 0] + cb[1, 0], ca[1, 1] + cb[1, 1]
    return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / (a * d - b * c)


#: Problems of up to this many (track, detection) pairs are gated by one compiled pass over
#: every pair, which costs less than any pre-selection at these sizes.
COMPILED_PAIRS = 1 << 17


def gated_pairs(pos: np.ndarray, pos_cov: np.ndarray, z: np.ndarray, R: np.ndarray,
                threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(track rows, detection rows, d^2) of the pairs inside the gate, in track-major order
    (every pair's d^2 for problems up to `COMPILED_PAIRS`, for larger ones the
    `ball_pairs` candidates within each track's own radius, `gate_radii`); d^2 as
    `pair_mahalanobis_sq` gives it, bit for bit, either way."""
    if len(pos) == 0 or len(z) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0)
    if len(pos) * len(z) <= COMPILED_PAIRS:
        return _every_pair_gated(pos, pos_cov, z, R, threshold)
    ti, di = ball_pairs(pos, z, gate_radii(threshold, pos_cov, R))
    d2 = pair_mahalanobis_sq(pos[ti], pos_cov[ti], z[di], R[di])
    inside = d2 < threshold
    return ti[inside], di[inside], d2[inside]


@kernel
def _every_pair_gated(pos, pos_cov, z, R, threshold):
    """`gated_pairs` by trying every pair."""
    n = 0
    ti, di = np.empty(len(pos) * len(z), np.int64), np.empty(len(pos) * len(z), np.int64)
    d2 = np.empty(len(pos) * len(z))
    for i in range(len(pos)):
        for j in range(len(z)):
            m = _d2(pos[i, 0], pos[i, 1], pos_cov[i], z[j, 0], z[j, 1], R[j])
            if m < threshold:
                ti[n], di[n], d2[n] = i, j, m
                n += 1
    return ti[:n], di[:n], d2[:n]
