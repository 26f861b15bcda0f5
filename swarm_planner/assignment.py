"""Spreading boats over target estimates: a balanced assignment by distance.

Each target is offered ceil(N / M) times and `scipy.optimize.linear_sum_assignment` picks the
cheapest way for every boat to take one offer (cost: distance, m), so no target gets more
than ceil(N / M) boats and, with more targets than boats, every boat takes a different one.
A boat's current target costs `stickiness_m` less, so assignments do not flap between
near-equal choices as boats and targets move.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment


def balanced_assignment(boats_ne_m: np.ndarray, targets_ne_m: np.ndarray,
                        current: np.ndarray | None = None, stickiness_m: float = 0.0) -> np.ndarray:
    """Target index for each boat (N,), -1 for all when there are no targets."""
    boats = np.asarray(boats_ne_m, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets_ne_m, dtype=float).reshape(-1, 2)
    n, m = len(boats), len(targets)
    if m == 0 or n == 0:
        return np.full(n, -1, dtype=int)
    cost = np.linalg.norm(boats[:, None, :] - targets[None, :, :], axis=2)
    if current is not None and stickiness_m:
        cur = np.asarray(current, dtype=int)
        rows = np.flatnonzero((cur >= 0) & (cur < m))
        cost[rows, cur[rows]] -= stickiness_m
    copies = math.ceil(n / m)
    rows, cols = linear_sum_assignment(np.tile(cost, (1, copies)))
    out = np.full(n, -1, dtype=int)
    out[rows] = cols % m
    return out
