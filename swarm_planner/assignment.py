"""Spreading boats over target estimates: a balanced, minimum-distance assignment.

The problem: every boat takes one target, no target more than ceil(N / M) boats, total cost
(distance, m) minimal. It is a transportation problem; `scipy.optimize.linear_sum_assignment`
solves it exactly on an N x (M ceil(N/M)) matrix but takes about 1 s at 2000 boats, so
usv-swarm solves it as a min-cost flow warm-started from the last iteration:

1. Start from the previous assignment (boats keep their target while it exists and has room);
   boats without one are placed by boat-proposing deferred acceptance (both sides prefer
   shorter distances) into the remaining capacity.
2. Cancel negative cycles. On the M targets plus one "spare capacity" node, the edge j -> k
   costs the cheapest move of a boat from j to k, min over boats b on j of c_bk - c_bj; k ->
   spare is free when k has room, spare -> j is free. A negative cycle is a set of moves that
   keeps every target within capacity and lowers the total cost; an assignment with none is
   optimal (min-cost flow optimality). Bellman-Ford finds the cycles, O(M^3) each.

Boats move slowly between iterations, so a warm start usually needs no or few cycles: the
cost is O(N M) per iteration. A boat's current target costs `stickiness_m` less, so choices
do not flap between near-equal options (and a move has to gain that much). Small problems
(up to DENSE_LIMIT_CELLS cells replicated) go straight to `linear_sum_assignment`; both paths
are exact and tested against each other.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

MAX_CYCLES_PER_BOAT = 4
#: Below this many cells of the replicated cost matrix, linear_sum_assignment is cheaper.
DENSE_LIMIT_CELLS = 4096


def balanced_assignment(boats_ne_m: np.ndarray, targets_ne_m: np.ndarray,
                        current: np.ndarray | None = None, stickiness_m: float = 0.0,
                        max_per_target: int = 0) -> np.ndarray:
    """Target index for each boat (N,), all -1 when there are no targets. `current` (N,)
    is the previous choice (-1: none) - both the warm start and what stickiness favours.
    `max_per_target` > 0 caps the boats per target below ceil(N / M); the boats left over
    get -1 (they keep searching)."""
    boats = np.asarray(boats_ne_m, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets_ne_m, dtype=float).reshape(-1, 2)
    n, m = len(boats), len(targets)
    if m == 0 or n == 0:
        return np.full(n, -1, dtype=int)
    cost = np.linalg.norm(boats[:, None, :] - targets[None, :, :], axis=2)
    start = np.full(n, -1, dtype=int) if current is None else np.asarray(current, dtype=int).copy()
    start[(start < 0) | (start >= m)] = -1
    if stickiness_m:
        held = np.flatnonzero(start >= 0)
        cost[held, start[held]] -= stickiness_m
    copies = math.ceil(n / m)
    if max_per_target:
        copies = min(copies, max_per_target)
    if n * m * copies <= DENSE_LIMIT_CELLS or m * copies < n:
        rows, cols = linear_sum_assignment(np.tile(cost, (1, copies)))
        out = np.full(n, -1, dtype=int)
        out[rows] = cols % m
        return out
    return min_cost_assignment(cost, copies, start)


def min_cost_assignment(cost: np.ndarray, cap: int, start: np.ndarray) -> np.ndarray:
    """Optimal assignment of rows to columns, at most `cap` rows per column, from `start`."""
    n, m = cost.shape
    a = _feasible(cost, cap, start)
    for _ in range(MAX_CYCLES_PER_BOAT * n + m):
        w, mover = _move_costs(cost, a)
        cycle = _negative_cycle(w, np.bincount(a, minlength=m) < cap)
        if cycle is None:
            return a
        moves = [(mover[j, k], k) for j, k in zip(cycle, cycle[1:] + cycle[:1]) if j < m and k < m]
        for b, k in moves:
            a[b] = k
    raise RuntimeError("assignment: cycle cancelling did not converge")


def _feasible(cost: np.ndarray, cap: int, start: np.ndarray) -> np.ndarray:
    """`start` cut to capacity (the farthest extras dropped), the rest placed by deferred
    acceptance into the room left."""
    n, m = cost.shape
    a = start.copy()
    held = np.flatnonzero(a >= 0)
    if held.size:
        o = held[np.lexsort((cost[held, a[held]], a[held]))]
        a[o[_rank_in_group(a[o]) >= cap]] = -1
    room = cap - np.bincount(a[a >= 0], minlength=m)
    free = np.flatnonzero(a < 0)
    if free.size:
        a[free] = _deferred_acceptance(cost[free], room)
    return a


def _rank_in_group(sorted_keys: np.ndarray) -> np.ndarray:
    """0, 1, 2... within each run of equal keys of an already grouped array."""
    if sorted_keys.size == 0:
        return sorted_keys
    starts = np.r_[0, np.flatnonzero(np.diff(sorted_keys)) + 1]
    return np.arange(sorted_keys.size) - np.repeat(starts, np.diff(np.r_[starts, sorted_keys.size]))


def _deferred_acceptance(cost: np.ndarray, room: np.ndarray) -> np.ndarray:
    """Rows propose down their preference lists; each column keeps its `room` cheapest."""
    n, m = cost.shape
    prefs = np.argsort(cost, axis=1, kind="stable")
    nxt = np.zeros(n, dtype=int)
    a = np.full(n, -1)
    proposing = np.arange(n)
    while proposing.size:
        a[proposing] = prefs[proposing, nxt[proposing]]
        nxt[proposing] += 1
        held = np.flatnonzero(a >= 0)
        o = held[np.lexsort((cost[held, a[held]], a[held]))]
        rejected = o[_rank_in_group(a[o]) >= room[a[o]]]
        a[rejected] = -1
        proposing = rejected
    return a


def _move_costs(cost: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """w[j, k] = cheapest change of cost from moving one boat of j to k, and that boat."""
    n, m = cost.shape
    delta = cost - cost[np.arange(n), a][:, None]
    w = np.full((m, m), np.inf)
    mover = np.full((m, m), -1)
    order = np.argsort(a, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(a[order])) + 1)
    for rows in groups:
        j = a[rows[0]]
        best = np.argmin(delta[rows], axis=0)
        w[j] = delta[rows[best], np.arange(m)]
        mover[j] = rows[best]
    np.fill_diagonal(w, np.inf)
    return w, mover


def _negative_cycle(w: np.ndarray, has_room: np.ndarray) -> list[int] | None:
    """A negative cycle (list of nodes) of targets 0..M-1 plus the spare node M, or None."""
    m = len(w)
    g = np.full((m + 1, m + 1), np.inf)
    g[:m, :m] = w
    g[:m, m][has_room] = 0.0  # k -> spare: k takes one more boat
    g[m, :m] = 0.0  # spare -> j: j gives up a boat
    tol = 1e-9 * max(1.0, float(np.max(np.abs(w[np.isfinite(w)]), initial=1.0)))
    dist = np.zeros(m + 1)
    pred = np.full(m + 1, -1)
    changed = -1
    for _ in range(m + 1):
        cand = dist[:, None] + g
        best_from = np.argmin(cand, axis=0)
        best = cand[best_from, np.arange(m + 1)]
        better = best < dist - tol
        if not better.any():
            return None
        dist[better] = best[better]
        pred[better] = best_from[better]
        changed = int(np.flatnonzero(better)[0])
    v = changed
    for _ in range(m + 1):
        v = pred[v]
    cycle = [v]
    u = pred[v]
    while u != v:
        cycle.append(u)
        u = pred[u]
    cycle.reverse()
    return cycle
