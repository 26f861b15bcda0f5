"""Tracking metrics as the tracking community computes them.

- OSPA (Schuhmacher et al. 2008), cutoff c and order p:
  ( (min over assignments sum d_c(x, y)^p + c^p |m - n|) / max(m, n) )^(1/p).
- GOSPA (Rahmathullah et al. 2017) with alpha = 2:
  ( min over assignments sum d(x, y)^p [d < c] + c^p / 2 (missed + false) )^(1/p),
  split into its localisation, missed-target and false-track parts (each reported as the
  p-th power contribution and as counts).
- Track id switches: at each time the confirmed tracks are matched to the truths (GOSPA's
  assignment); a truth whose matched track id differs from its last matched id is a switch.
- Time to the first confirmed track of each target: the first time it is matched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


def _distances(truth: np.ndarray, est: np.ndarray) -> np.ndarray:
    t = np.asarray(truth, dtype=float).reshape(-1, 2)
    e = np.asarray(est, dtype=float).reshape(-1, 2)
    return np.linalg.norm(t[:, None, :] - e[None, :, :], axis=2)


def ospa(truth: np.ndarray, est: np.ndarray, c: float, p: float = 2.0) -> float:
    d = np.minimum(_distances(truth, est), c)
    m, n = d.shape
    if m == 0 and n == 0:
        return 0.0
    if m == 0 or n == 0:
        return float(c)
    r, k = linear_sum_assignment(d ** p)
    total = float(np.sum(d[r, k] ** p)) + c ** p * abs(m - n)
    return (total / max(m, n)) ** (1.0 / p)


@dataclass(frozen=True)
class Gospa:
    distance: float
    localisation: float  # sum of d^p over matched pairs
    missed: int
    false: int
    pairs: tuple[tuple[int, int], ...]  # (truth index, estimate index) matched within c


def gospa(truth: np.ndarray, est: np.ndarray, c: float, p: float = 2.0) -> Gospa:
    """GOSPA with alpha = 2: unmatched truths and estimates each cost c^p / 2."""
    d = _distances(truth, est)
    m, n = d.shape
    pairs: list[tuple[int, int]] = []
    loc = 0.0
    if m and n:
        cost = np.minimum(d, c) ** p
        r, k = linear_sum_assignment(cost)
        for i, j in zip(r.tolist(), k.tolist()):
            if d[i, j] < c:
                pairs.append((i, j))
                loc += float(d[i, j] ** p)
    missed, false = m - len(pairs), n - len(pairs)
    total = loc + c ** p / 2.0 * (missed + false)
    return Gospa(total ** (1.0 / p), loc, missed, false, tuple(pairs))


class TrackScorer:
    """Accumulates GOSPA, id switches and first-confirmed times over a run."""

    def __init__(self, c: float, p: float = 2.0) -> None:
        self.c, self.p = c, p
        self.gospa: list[float] = []
        self.switches = 0
        self._last_id: dict[int, int] = {}
        self.first_track_us: dict[int, int] = {}

    def score(self, time_us: int, truth_ids: np.ndarray, truth_pos: np.ndarray,
              track_ids: np.ndarray, track_pos: np.ndarray) -> Gospa:
        g = gospa(truth_pos, track_pos, self.c, self.p)
        self.gospa.append(g.distance)
        for i, j in g.pairs:
            t, k = int(truth_ids[i]), int(track_ids[j])
            if t in self._last_id and self._last_id[t] != k:
                self.switches += 1
            self._last_id[t] = k
            self.first_track_us.setdefault(t, time_us)
        return g
