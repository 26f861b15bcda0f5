"""The filter role: Stone Soup's predictor and updater of a track's state, on the whole table.

A `Filter` keeps each track's Gaussian estimate (x, P) in the `TrackTable` - what gating,
association, output and sharing read - and whatever else it needs per track in the table's
`extra` arrays. Its contract:

- `prior`: the state of new tracks started from position fixes;
- `predict` / `predicted`: move the tracks (or a copy of some) dt seconds ahead;
- `update`: fold detections assigned to tracks (several per track allowed, one per sensor);
- `update_mixture`: fold weighted association hypotheses (missed, or detection j with
  probability beta_j) by moment matching, for PDA/JPDA.

`KalmanFilter` runs one motion model (`models.py`): linear Kalman for constant velocity and
acceleration, extended Kalman for the coordinated turn. `imm.ImmFilter` mixes several.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from swarm_planner.tracking.kalman import hypotheses_mixture, pair_innovations, predict, update_many
from swarm_planner.tracking.models import MotionModel
from swarm_planner.tracking.tracks import TrackTable


class Filter(ABC):
    dim: int
    H: np.ndarray
    #: acceleration density (m^2/s^3) of a constant-velocity model for this filter's
    #: [n, e, vn, ve] block, used to predict neighbours' shared tracks
    q: float
    #: per-track arrays kept besides x and P: name -> shape after the track axis
    extra: dict[str, tuple[int, ...]] = {}

    @abstractmethod
    def prior(self, pos: np.ndarray, pos_cov: np.ndarray,
              speed_sigma_mps: float) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(x, P, extra) of new tracks at positions pos (k, 2), pos_cov (k, 2, 2)."""

    @abstractmethod
    def predict(self, tracks: TrackTable, dt: float) -> None:
        """Move every track dt >= 0 seconds ahead, in place."""

    @abstractmethod
    def predicted(self, tracks: TrackTable, sel: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) of the tracks `sel` dt >= 0 seconds ahead, the table unchanged."""

    @abstractmethod
    def update(self, tracks: TrackTable, rows: np.ndarray, z: np.ndarray, R: np.ndarray) -> None:
        """Fold measurements z (k, 2), R (k, 2, 2) into tracks `rows` (k,), in place."""

    @abstractmethod
    def update_mixture(self, tracks: TrackTable, rows: np.ndarray, beta_miss: np.ndarray,
                       pair_of: np.ndarray, z: np.ndarray, R: np.ndarray, beta: np.ndarray,
                       innovations: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        """Tracks `rows` (u,) missed with probability beta_miss (u,), or took measurement k
        (z[k], R[k]) with probability beta[k], k's track being rows[pair_of[k]]; each track's
        probabilities sum to one. The posterior mixture, moment-matched, in place.
        `innovations`, when the caller has them: each pair's (y, S^-1, det S) against its
        track's estimate now (`kalman.pair_innovations`), so they are not computed twice."""


class KalmanFilter(Filter):
    """One motion model; updates are linear (detections are positions)."""

    def __init__(self, model: MotionModel) -> None:
        self.model = model
        self.dim, self.H, self.q = model.dim, model.H, model.q

    def prior(self, pos, pos_cov, speed_sigma_mps):
        x, P = self.model.prior(pos, pos_cov, speed_sigma_mps)
        return x, P, {}

    def predict(self, tracks, dt):
        tracks.x, tracks.P = predict(self.model, tracks.x, tracks.P, dt)

    def predicted(self, tracks, sel, dt):
        return predict(self.model, tracks.x[sel], tracks.P[sel], dt)

    def update(self, tracks, rows, z, R):
        tracks.x, tracks.P = update_many(tracks.x, tracks.P, rows, z, R)

    def update_mixture(self, tracks, rows, beta_miss, pair_of, z, R, beta, innovations=None):
        x0, P0 = tracks.x[rows], tracks.P[rows]
        y, Sinv, _ = pair_innovations(x0[pair_of], P0[pair_of], z, R) if innovations is None else innovations
        tracks.x[rows], tracks.P[rows] = hypotheses_mixture(x0, P0, pair_of, y, Sinv, beta_miss, beta)
