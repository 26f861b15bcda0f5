"""Decentralised tracking: each boat fuses its neighbours' shared tracks into its own picture
with covariance intersection, which stays consistent whatever the (unknown) correlation
between the inputs - neighbours' tracks may already contain this boat's own detections, so
adding them as independent measurements would count information twice.

    P^-1 = w P_a^-1 + (1 - w) P_b^-1,   x = P (w P_a^-1 x_a + (1 - w) P_b^-1 x_b)

with w in [0, 1] minimising trace(P). The generalised eigenproblem P_a^-1 v = l P_b^-1 v
(V^T P_b^-1 V = I) diagonalises every w at once: P(w) = V diag(1 / (1 + w (l -
1))) V^T, so trace(P(w)) = sum_i |v_i|^2 / (1 + w (l_i - 1)) is a closed-form convex function
of w, minimised by Newton's method on its derivative - no matrix inverse per trial weight.
Tracks are matched by a gated 2-D assignment on the Mahalanobis distance of their positions;
unmatched neighbour tracks join the picture, so every boat ends up with the union of what the
swarm tracks.
"""

from __future__ import annotations

import numpy as np

from swarm_planner.tracking.association import gnn
from swarm_planner.tracking.gating import pair_mahalanobis_sq


def covariance_intersection(xa: np.ndarray, Pa: np.ndarray, xb: np.ndarray, Pb: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """CI of two estimates; returns (x, P, w) with the trace-minimising weight w."""
    x, P, w = covariance_intersection_many(xa[None], Pa[None], xb[None], Pb[None])
    return x[0], P[0], float(w[0])


def covariance_intersection_many(xa: np.ndarray, Pa: np.ndarray, xb: np.ndarray, Pb: np.ndarray,
                                 group: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CI of n pairs at once (x (n, d), P (n, d, d)): (x, P, w (n,)). The generalised
    eigenproblem is solved by Cholesky whitening (P_b^-1 = L L^T, then a symmetric eigh of
    L^-1 P_a^-1 L^-T), batched by numpy. `group` (n,) names independent fusions batched
    together (`ci_weights`); every pair of one call is one fusion by default."""
    n = len(Pa)
    inverses = np.linalg.inv(np.concatenate([Pa, Pb]))  # one LAPACK call for both sides
    inverses = 0.5 * (inverses + inverses.transpose(0, 2, 1))
    Ia, Ib = inverses[:n], inverses[n:]
    Linv = np.linalg.inv(np.linalg.cholesky(Ib))
    lam, U = np.linalg.eigh(Linv @ Ia @ np.swapaxes(Linv, 1, 2))
    V = np.swapaxes(Linv, 1, 2) @ U  # V^T Ib V = I, V^T Ia V = diag(lam)
    c, g = np.einsum("nij,nij->nj", V, V), lam - 1.0
    w = ci_weights(c, g, group)
    P = (V / (1.0 + w[:, None, None] * g[:, None, :])) @ np.swapaxes(V, 1, 2)
    info = w[:, None] * np.einsum("nij,nj->ni", Ia, xa) + (1.0 - w[:, None]) * np.einsum("nij,nj->ni", Ib, xb)
    x = np.einsum("nij,nj->ni", P, info)
    return x, 0.5 * (P + np.swapaxes(P, 1, 2)), w


def ci_weights(c: np.ndarray, g: np.ndarray, group: np.ndarray | None = None,
               iterations: int = 40) -> np.ndarray:
    """Per row, argmin over [0, 1] of f(w) = sum_i c_i / (1 + w g_i) (c_i >= 0, 1 + w g_i >
    0 there): an end if f slopes away from the interval there, else the root of f' (f is
    convex) by Newton's method kept inside a shrinking bracket.

    The rows of one `group` iterate together until all of them have converged, as one
    fusion's matched tracks do; groups stop on their own, so fusions batched into one call
    (several boats' pictures) get the weights they would get one call each."""
    cg, cgg2 = c * g, 2.0 * c * g * g

    def slope(den):
        return -np.sum(cg / den ** 2, axis=1)

    n = len(c)
    if group is None:
        group = np.zeros(n, dtype=np.int64)
    flat = np.all(np.abs(g) < 1e-9, axis=1)  # equal covariances: any w is as good; weigh evenly
    at0 = (slope(1.0 + 0.0 * g) >= 0.0) & ~flat  # the slope at w = 0 and w = 1
    at1 = (slope(1.0 + g) <= 0.0) & ~flat
    settled = flat | at0 | at1  # rows whose weight is known without iterating
    active = (np.bincount(group, ~settled) > 0)[group]  # rows of groups that iterate
    lo, hi, w = np.zeros(n), np.ones(n), np.full(n, 0.5)
    for _ in range(iterations):
        if not active.any():
            break
        den = 1.0 + w[:, None] * g  # 1 + w g_i, shared by the slope and the curvature
        d1 = slope(den)
        hi = np.where(d1 > 0, w, hi)
        lo = np.where(d1 > 0, lo, w)
        d2 = np.sum(cgg2 / den ** 3, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = w - d1 / d2
        inside = (d2 > 0) & (step > lo) & (step < hi)
        nxt = np.where(inside, step, 0.5 * (lo + hi))
        moving = ~((np.abs(nxt - w) < 1e-12) | settled)
        w = np.where(active, nxt, w)
        active &= (np.bincount(group, moving) > 0)[group]
    return np.where(flat, 0.5, np.where(at0, 0.0, np.where(at1, 1.0, w)))


def _positive_definite(P: np.ndarray) -> np.ndarray:
    """Which covariances of (n, d, d) are symmetric positive definite."""
    if len(P) == 0:
        return np.zeros(0, dtype=bool)
    Pt = np.swapaxes(P, 1, 2)  # np.isclose's test (rtol 1e-5, atol 1e-8), without its overhead
    sym = np.all((P == Pt) | (np.abs(P - Pt) <= 1e-8 + 1e-5 * np.abs(Pt)), axis=(1, 2))
    return sym & np.all(np.linalg.eigvalsh(0.5 * (P + np.swapaxes(P, 1, 2))) > 0, axis=1)


def fuse_pictures(x: np.ndarray, P: np.ndarray, others: list[tuple[np.ndarray, np.ndarray]],
                  threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Own tracks (x (T, d), P (T, d, d)) fused with each neighbour's (same time, same
    model): matched pairs by CI, unmatched neighbour tracks appended. A neighbour's track
    whose covariance is not positive definite (it decodes, but cannot be fused) is left out."""
    return fuse_many([(x, P, others)], threshold)[0]


def fuse_many(pictures: list[tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]],
              threshold: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """`fuse_pictures` of several boats' pictures (x, P, others) at once, with the same
    results: each picture takes its neighbours in order, and the k-th neighbour of every
    picture is taken in the same step. A step costs the same few array operations however many
    pictures take part (small batches are all fixed cost): the pictures' tracks are one table
    (rows grouped by picture), every picture's distances to its neighbour's tracks are one
    grid of pairs, uncontested gated pairs are taken directly and only contested grids are
    solved one by one (`gnn`), and the covariance intersections and the joining of unmatched
    tracks are one call each. Every neighbour's batch is checked for positive definiteness
    once, all in one call, however many pictures hold it and at whichever step."""
    if not pictures:
        return []
    X = np.concatenate([x for x, _, _ in pictures])
    P = np.concatenate([P for _, P, _ in pictures])
    count = np.array([len(x) for x, _, _ in pictures])  # tracks per picture; X's rows are grouped by picture
    owner = np.repeat(np.arange(len(pictures)), count)
    distinct = list({id(Po): (xo, Po) for _, _, o in pictures for xo, Po in o}.values())  # shared batches: checked once
    fusable = {}  # id of a neighbour's batch -> its fusable tracks x, P
    if distinct:
        checks = _positive_definite(np.concatenate([Po for _, Po in distinct]))
        for (xo, Po), ok in zip(distinct, np.split(checks, np.cumsum([len(Po) for _, Po in distinct])[:-1])):
            fusable[id(Po)] = (xo, Po) if ok.all() else (xo[ok], Po[ok])  # all fusable: read as it is (never written)
    for k in range(max(len(o) for _, _, o in pictures)):
        fed, fresh = [], []  # (picture, its neighbour's fusable tracks x, P): to match / to take whole
        for b, (_, _, o) in enumerate(pictures):
            if k < len(o):
                xo, Po = fusable[id(o[k][1])]
                if len(xo):
                    (fed if count[b] else fresh).append((b, xo, Po))
        joining = [(np.full(len(xo), b), xo, Po) for b, xo, Po in fresh]  # (owner, x, P) of new rows
        if fed:
            b_fed = np.array([b for b, _, _ in fed])
            XB = np.concatenate([xo for _, xo, _ in fed])
            PB = np.concatenate([Po for _, _, Po in fed])
            cols = np.array([len(xo) for _, xo, _ in fed])
            i, j, grid, start = _grids(np.cumsum(count)[b_fed] - count[b_fed], count[b_fed], cols)
            d2 = pair_mahalanobis_sq(X[i, :2], P[i, :2, :2], XB[j, :2], PB[j, :2, :2])
            taken = _assign(d2, i, j, grid, start, count[b_fed], cols, threshold, len(X), len(XB))
            if taken.size:
                ti, tj = i[taken], j[taken]
                X[ti], P[ti], _ = covariance_intersection_many(X[ti], P[ti], XB[tj], PB[tj], grid[taken])
            rest = np.ones(len(XB), dtype=bool)  # the neighbours' tracks no own track matched join
            rest[j[taken]] = False
            if rest.any():
                joining.append((np.repeat(b_fed, cols)[rest], XB[rest], PB[rest]))
        if joining:  # appended after each picture's own rows, in the neighbour's order
            owner = np.concatenate([owner, *(o for o, _, _ in joining)])
            order = np.argsort(owner, kind="stable")
            owner = owner[order]
            X = np.concatenate([X, *(x for _, x, _ in joining)])[order]
            P = np.concatenate([P, *(p for _, _, p in joining)])[order]
            count = np.bincount(owner, minlength=len(pictures))
    cuts = np.cumsum(count)[:-1]
    return list(zip(np.split(X, cuts), np.split(P, cuts)))


def _grids(row_start: np.ndarray, rows: np.ndarray,
           cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every (row, column) of grids g of rows[g] table rows from row_start[g] by cols[g]
    columns numbered on from the previous grids', row-major, grid after grid: (rows i,
    columns j, grid of each pair, first pair of each grid)."""
    sizes = rows * cols
    start = np.cumsum(sizes) - sizes
    grid = np.repeat(np.arange(len(sizes)), sizes)
    q = np.arange(int(sizes.sum())) - start[grid]  # index within its grid
    width = cols[grid]
    return q // width + row_start[grid], q % width + (np.cumsum(cols) - cols)[grid], grid, start


def _assign(d2: np.ndarray, i: np.ndarray, j: np.ndarray, grid: np.ndarray, start: np.ndarray,
            rows: np.ndarray, cols: np.ndarray, threshold: float, n_rows: int, n_cols: int) -> np.ndarray:
    """The pairs (positions in d2, ascending) that `gnn` takes in each grid: a grid whose gated
    pairs share neither row nor column takes them all, as gnn does; contested grids are
    solved by gnn one by one."""
    inside = d2 < threshold
    gi, gj = i[inside], j[inside]
    contest = (np.bincount(gi, minlength=n_rows)[gi] > 1) | (np.bincount(gj, minlength=n_cols)[gj] > 1)
    if not contest.any():
        return np.flatnonzero(inside)
    taken = inside.copy()
    for g in np.unique(grid[inside][contest]).tolist():
        s, r, c = int(start[g]), int(rows[g]), int(cols[g])
        taken[s:s + r * c] = False
        rr, cc = gnn(d2[s:s + r * c].reshape(r, c), threshold)
        taken[s + rr * c + cc] = True
    return np.flatnonzero(taken)
