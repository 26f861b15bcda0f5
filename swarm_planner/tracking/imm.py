"""Interacting multiple models (Blom and Bar-Shalom 1988): constant velocity and coordinated
turn, each track carrying one estimate per model and the models' probabilities mu.

Both models run on the turn model's state [n, e, vn, ve, w]; the constant-velocity mode goes
straight, so its turn rate is 0 with a new track's turn-rate uncertainty: mixed into the turn
mode, it starts a turn from that prior rather than from a stale rate. Per scan, with the
models switching as a continuous-time Markov chain (mean sojourn tau_i in model i, so
P(dt) = I + (1 - exp(-(r0 + r1) dt)) / (r0 + r1) [[-r0, r0], [r1, -r1]], r_i = 1 / tau_i):

1. mixing: c_j = sum_i P_ij mu_i, mu_i|j = P_ij mu_i / c_j, x0_j = sum_i mu_i|j x_i,
   P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)^T);
2. each model predicts from its mixed estimate (the turn model by EKF, `models.py`);
3. each model updates, with the likelihood L_j of what it was given: for assigned detections
   the product of their innovation densities (taken one after another); for PDA/JPDA
   hypotheses L_j = beta_0 + sum_k beta_k N(z_k; z_j, S_j) / N(z_k; z, S), the association
   probabilities (computed on the mixed estimate) averaging each model's density relative
   to the mixture's;
4. mu_j = L_j c_j / sum_i L_i c_i, and the track's estimate is the moment-matched mixture.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from swarm_planner.tracking.filters import Filter
from swarm_planner.tracking.kalman import (
    hypotheses_mixture,
    loglik_pairs,
    pair_innovations,
    pair_loglik,
    reduce_mixture,
    update_pairs,
)
from swarm_planner.tracking.models import CoordinatedTurnModel, LinearMotionModel


@dataclass(frozen=True)
class ImmConfig:
    """IMM of constant velocity and coordinated turn. `q` (m^2/s^3) is both models'
    acceleration density, `turn_q_rad2ps3` the turn model's turn-rate noise density; mean
    sojourn times per model; new tracks start in the turn model with probability
    `initial_ct_probability`."""

    kind: Literal["imm"] = "imm"
    q: float = field(default=0.05, metadata=bounds(gt=0))
    turn_q_rad2ps3: float = field(default=0.01, metadata=bounds(gt=0))
    initial_turn_rate_sigma_radps: float = field(default=0.1, metadata=bounds(gt=0))
    cv_sojourn_s: float = field(default=20.0, metadata=bounds(gt=0))
    ct_sojourn_s: float = field(default=5.0, metadata=bounds(gt=0))
    initial_ct_probability: float = field(default=0.2, metadata=bounds(gt=0, lt=1))


class ImmFilter(Filter):
    """Models [constant velocity (w reset to 0), coordinated turn]; extra per track: `xm` (2, 5),
    `Pm` (2, 5, 5) and `mu` (2,)."""

    def __init__(self, cfg: ImmConfig) -> None:
        turn = CoordinatedTurnModel(cfg.q, cfg.turn_q_rad2ps3, cfg.initial_turn_rate_sigma_radps)
        self.models = (LinearMotionModel(1, cfg.q, cfg.initial_turn_rate_sigma_radps), turn)
        self.dim, self.H, self.q = turn.dim, turn.H, cfg.q
        self.rates = np.array([1.0 / cfg.cv_sojourn_s, 1.0 / cfg.ct_sojourn_s])
        self.mu0 = np.array([1.0 - cfg.initial_ct_probability, cfg.initial_ct_probability])
        self.extra = {"xm": (2, 5), "Pm": (2, 5, 5), "mu": (2,)}

    def transition(self, dt: float) -> np.ndarray:
        """P_ij(dt): probability of model j at t + dt given model i at t."""
        r0, r1 = self.rates
        k = (1.0 - np.exp(-(r0 + r1) * dt)) / (r0 + r1)
        return np.eye(2) + k * np.array([[-r0, r0], [r1, -r1]])

    def prior(self, pos, pos_cov, speed_sigma_mps):
        x, P = self.models[1].prior(pos, pos_cov, speed_sigma_mps)
        mu = np.repeat(self.mu0[None], len(x), 0)
        return x, P, {"xm": np.repeat(x[:, None], 2, 1), "Pm": np.repeat(P[:, None], 2, 1), "mu": mu}

    def _predict(self, xm: np.ndarray, Pm: np.ndarray, mu: np.ndarray,
                 dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = mu @ self.transition(dt)  # (T, j)
        mix = mu[:, :, None] * self.transition(dt)[None] / c[:, None, :]  # (T, i, j)
        x0 = np.einsum("tij,tid->tjd", mix, xm)
        dx = xm[:, :, None, :] - x0[:, None, :, :]  # (T, i, j, d)
        P0 = np.einsum("tij,tijde->tjde", mix, Pm[:, :, None] + dx[..., :, None] * dx[..., None, :])
        out_x, out_P = np.empty_like(xm), np.empty_like(Pm)
        for j, model in enumerate(self.models):
            out_x[:, j], out_P[:, j] = model.predict(x0[:, j], P0[:, j], dt)
        return out_x, out_P, c

    @staticmethod
    def _combine(xm: np.ndarray, Pm: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T, r = mu.shape
        of = np.repeat(np.arange(T), r)
        return reduce_mixture(T, of, mu.reshape(-1), xm.reshape(T * r, -1), Pm.reshape(T * r, *Pm.shape[2:]))

    def predict(self, tracks, dt):
        if dt == 0 or len(tracks) == 0:
            return
        e = tracks.extra
        e["xm"], e["Pm"], e["mu"] = self._predict(e["xm"], e["Pm"], e["mu"], dt)
        tracks.x, tracks.P = self._combine(e["xm"], e["Pm"], e["mu"])

    def predicted(self, tracks, sel, dt):
        if dt == 0 or not np.any(sel):
            return tracks.x[sel], tracks.P[sel]
        e = tracks.extra
        return self._combine(*self._predict(e["xm"][sel], e["Pm"][sel], e["mu"][sel], dt))

    def _set(self, tracks, rows: np.ndarray, xm: np.ndarray, Pm: np.ndarray, loglik: np.ndarray) -> None:
        """New model estimates and mu_j ~ L_j c_j for `rows`, then the mixture."""
        e = tracks.extra
        w = e["mu"][rows] * np.exp(loglik - loglik.max(axis=1, keepdims=True))
        mu = w / w.sum(axis=1, keepdims=True)
        e["xm"][rows], e["Pm"][rows], e["mu"][rows] = xm, Pm, mu
        tracks.x[rows], tracks.P[rows] = self._combine(xm, Pm, mu)

    def update(self, tracks, rows, z, R):
        if len(z) == 0:
            return
        e = tracks.extra
        touched, of = np.unique(rows, return_inverse=True)
        xm, Pm = e["xm"][touched].copy(), e["Pm"][touched].copy()
        loglik = np.zeros((len(touched), 2))
        order = np.argsort(of, kind="stable")
        first = np.searchsorted(of[order], np.arange(len(touched)))
        rank = np.empty(len(of), dtype=np.int64)
        rank[order] = np.arange(len(of)) - first[of[order]]
        for r in range(int(rank.max()) + 1):  # a track's detections one after another
            k = np.flatnonzero(rank == r)
            t = of[k]
            for j in range(2):
                xm[t, j], Pm[t, j], ll = update_pairs(xm[t, j], Pm[t, j], z[k], R[k])
                loglik[t, j] += ll
        self._set(tracks, touched, xm, Pm, loglik)

    def update_mixture(self, tracks, rows, beta_miss, pair_of, z, R, beta, innovations=None):
        e = tracks.extra
        u = len(rows)
        ll_mix = (loglik_pairs(tracks.x[rows][pair_of], tracks.P[rows][pair_of], z, R) if innovations is None
                  else pair_loglik(*innovations))
        xm, Pm = np.empty((u, 2, 5)), np.empty((u, 2, 5, 5))
        loglik = np.empty((u, 2))
        for j in range(2):
            x0, P0 = e["xm"][rows, j], e["Pm"][rows, j]
            y, Sinv, det = pair_innovations(x0[pair_of], P0[pair_of], z, R)
            like = beta_miss.copy()
            np.add.at(like, pair_of, beta * np.exp(np.minimum(pair_loglik(y, Sinv, det) - ll_mix, 700.0)))
            loglik[:, j] = np.log(like)
            xm[:, j], Pm[:, j] = hypotheses_mixture(x0, P0, pair_of, y, Sinv, beta_miss, beta)
        self._set(tracks, rows, xm, Pm, loglik)
