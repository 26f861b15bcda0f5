"""Motion models in the fleet's north-east frame: how a target's Gaussian state moves in dt.

Every model's state starts [n, e, vn, ve] (m, m/s), so gating, output and track sharing read
the same block whatever the model; the positions are picked by H = [I2 0].

- Constant velocity (`cv`), state [n, e, vn, ve]: white-noise acceleration of spectral density
  q (m^2/s^3), discretised exactly: per axis Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] -
  filterpy's `Q_continuous_white_noise(2, dt, q)` and Stone Soup's `ConstantVelocity(q)`.
- Nearly constant acceleration (`ca`), state [n, e, vn, ve, an, ae]: white-noise jerk q
  (m^2/s^5), per axis Q = q [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2],
  [dt^3/6, dt^2/2, dt]].
- Coordinated turn (`ct`), state [n, e, vn, ve, w] with w the turn rate (rad/s, positive from
  north towards east): the velocity turns at w, v(t + dt) = Rot(w dt) v(t), and the position
  follows the arc. Noise: the constant-velocity Q on [n, e, vn, ve] and q_w dt on w (Stone
  Soup's `ConstantTurn` in its own state order). The model is nonlinear in w; its Gaussian
  prediction is an extended Kalman filter's, P' = J P J^T + Q with J = df/dx in closed form.
  Why not an unscented one: over one scan (0.5 s at 2 Hz, turn rates of a few tenths of a
  rad/s) w dt stays below about 0.2 rad, where f is close to linear across the spread of w,
  so sigma points (11 propagations per track for 5 states) buy no accuracy the NEES test can
  see, at several times the cost.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from bridge.jit import fma, kernel


@dataclass(frozen=True)
class CvConfig:
    """Constant velocity, white-noise acceleration of density `q` (m^2/s^3)."""

    kind: Literal["cv"] = "cv"
    q: float = field(default=0.05, metadata=bounds(gt=0))


@dataclass(frozen=True)
class CaConfig:
    """Nearly constant acceleration, white-noise jerk of density `q` (m^2/s^5)."""

    kind: Literal["ca"] = "ca"
    q: float = field(default=0.05, metadata=bounds(gt=0))


@dataclass(frozen=True)
class CtConfig:
    """Coordinated turn: acceleration density `q` (m^2/s^3) on position and velocity,
    turn-rate noise density `turn_q_rad2ps3` (rad^2/s^3); new tracks start at w = 0 with
    standard deviation `initial_turn_rate_sigma_radps`."""

    kind: Literal["ct"] = "ct"
    q: float = field(default=0.05, metadata=bounds(gt=0))
    turn_q_rad2ps3: float = field(default=0.002, metadata=bounds(gt=0))
    initial_turn_rate_sigma_radps: float = field(default=0.1, metadata=bounds(gt=0))


class MotionModel(ABC):
    """The contract: a state dimension, the position selector H, the Gaussian prediction of a
    batch of tracks over dt seconds, and the prior of a new track from a position fix."""

    dim: int
    q: float  # white-noise acceleration density of the [n, e, vn, ve] block, m^2/s^3
    H: np.ndarray

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self.H = np.zeros((2, dim))
        self.H[0, 0] = self.H[1, 1] = 1.0
        self._rest: dict[float, np.ndarray] = {}

    @abstractmethod
    def predict(self, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """x (T, dim), P (T, dim, dim) moved dt seconds ahead (dt > 0)."""

    def prior(self, pos: np.ndarray, pos_cov: np.ndarray,
              speed_sigma_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """New tracks at positions pos (k, 2), pos_cov (k, 2, 2), at rest with the velocity's
        standard deviation `speed_sigma_mps` per axis (the other states: `_prior_sigma`)."""
        rest = self._rest.get(speed_sigma_mps)
        if rest is None:
            rest = self._rest[speed_sigma_mps] = np.diag(
                [0.0, 0.0] + [self._prior_sigma(d, speed_sigma_mps) ** 2 for d in range(2, self.dim)])
        return _at_rest(pos, pos_cov, rest)

    def _prior_sigma(self, d: int, speed_sigma_mps: float) -> float:
        return speed_sigma_mps


class LinearMotionModel(MotionModel):
    """x(t+dt) = F(dt) x(t) + w, w ~ N(0, Q(dt)): constant velocity (order 1) or nearly
    constant acceleration (order 2). With `turn_rate_sigma_radps`, a constant-velocity state
    gets a fifth entry, the turn rate, which it resets to 0 each step with that standard
    deviation: the IMM's going-straight mode on the turn model's state."""

    def __init__(self, order: int, q: float, turn_rate_sigma_radps: float | None = None) -> None:
        super().__init__(2 * (order + 1) + (turn_rate_sigma_radps is not None))
        self.order = order  # 1: constant velocity, 2: nearly constant acceleration
        self.q = q
        self.turn_rate_sigma = turn_rate_sigma_radps
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def predict(self, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F, Q = self.FQ(dt)
        return x @ F.T, congruence(F[None], P, Q)

    def FQ(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q for a step of dt, cached (scans come at a few fixed periods)."""
        got = self._cache.get(dt)
        if got is None:
            if len(self._cache) > 64:
                self._cache.clear()
            got = self._cache[dt] = (self.F(dt), self.Q(dt))
        return got

    def F(self, dt: float) -> np.ndarray:
        """Per axis [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]] (cut to the order), blocks of I2
        in the state order [n, e, vn, ve, an, ae]; a turn rate goes to 0."""
        k = self.order + 1
        f1 = np.eye(k)
        for r in range(k):
            for c in range(r + 1, k):
                f1[r, c] = dt ** (c - r) / math.factorial(c - r)
        F = np.zeros((self.dim, self.dim))
        F[:2 * k, :2 * k] = np.kron(f1, np.eye(2))
        return F

    def Q(self, dt: float) -> np.ndarray:
        if self.order == 1:
            q1 = np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        else:
            q1 = np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6],
                           [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                           [dt ** 3 / 6, dt ** 2 / 2, dt]])
        Q = np.zeros((self.dim, self.dim))
        n = 2 * (self.order + 1)
        Q[:n, :n] = np.kron(self.q * q1, np.eye(2))
        if self.turn_rate_sigma is not None:
            Q[n, n] = self.turn_rate_sigma ** 2
        return Q

    def _prior_sigma(self, d: int, speed_sigma_mps: float) -> float:
        if d < 4:
            return speed_sigma_mps
        if self.turn_rate_sigma is not None:
            return self.turn_rate_sigma
        return speed_sigma_mps * 0.5  # accelerations: half the speed's


class CoordinatedTurnModel(MotionModel):
    """State [n, e, vn, ve, w]. With a = sin(w dt)/w and b = (1 - cos(w dt))/w:

        n' = n + a vn - b ve,   e' = e + b vn + a ve,
        vn' = cos(w dt) vn - sin(w dt) ve,   ve' = sin(w dt) vn + cos(w dt) ve,   w' = w,

    predicted by an EKF (module docstring): P' = J P J^T + Q, J = df/dx."""

    def __init__(self, q: float, turn_q_rad2ps3: float, initial_turn_rate_sigma_radps: float) -> None:
        super().__init__(5)
        self.q = q
        self.turn_q = turn_q_rad2ps3
        self.initial_turn_rate_sigma = initial_turn_rate_sigma_radps

    def Q(self, dt: float) -> np.ndarray:
        Q = np.zeros((5, 5))
        Q[:4, :4] = np.kron(self.q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]]), np.eye(2))
        Q[4, 4] = self.turn_q * dt
        return Q

    def transition(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """f(x) (T, 5) and its Jacobian J (T, 5, 5). a = dt sinc(w dt) and b = dt (w dt / 2)
        sinc(w dt / 2)^2 (= (1 - cos w dt) / w without the cancellation near w = 0); their
        derivatives in w by series below |w dt| = 1e-3."""
        vn, ve, w = x[:, 2], x[:, 3], x[:, 4]
        wt = w * dt
        s, c = np.sin(wt), np.cos(wt)
        a = dt * np.sinc(wt / np.pi)
        b = dt * (wt / 2) * np.sinc(wt / (2 * np.pi)) ** 2
        small = np.abs(wt) < 1e-3
        w_safe = np.where(small, 1.0, w)
        da = np.where(small, -w * dt ** 3 / 3, (dt * c * w - s) / w_safe ** 2)
        db = np.where(small, dt ** 2 / 2 - w ** 2 * dt ** 4 / 8, (dt * s * w - (1 - c)) / w_safe ** 2)
        fx = np.stack([x[:, 0] + a * vn - b * ve, x[:, 1] + b * vn + a * ve,
                       c * vn - s * ve, s * vn + c * ve, w], axis=1)
        J = np.zeros((len(x), 5, 5))
        J[:, 0, 0] = J[:, 1, 1] = J[:, 4, 4] = 1.0
        J[:, 0, 2], J[:, 0, 3], J[:, 0, 4] = a, -b, da * vn - db * ve
        J[:, 1, 2], J[:, 1, 3], J[:, 1, 4] = b, a, db * vn + da * ve
        J[:, 2, 2], J[:, 2, 3], J[:, 2, 4] = c, -s, -dt * (s * vn + c * ve)
        J[:, 3, 2], J[:, 3, 3], J[:, 3, 4] = s, c, dt * (c * vn - s * ve)
        return fx, J

    def predict(self, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        fx, J = self.transition(x, dt)
        P = congruence(J, P, self.Q(dt))
        return fx, 0.5 * (P + np.swapaxes(P, 1, 2))

    def _prior_sigma(self, d: int, speed_sigma_mps: float) -> float:
        return speed_sigma_mps if d < 4 else self.initial_turn_rate_sigma


@kernel
def _at_rest(pos, pos_cov, rest):
    """States (k, d) at positions pos (k, 2), the rest zero, and covariances (k, d, d):
    pos_cov (k, 2, 2) on the position block, `rest` (d, d) elsewhere."""
    k, dim = len(pos), len(rest)
    x, P = np.zeros((k, dim)), np.empty((k, dim, dim))
    for i in range(k):
        x[i, 0], x[i, 1] = pos[i, 0], pos[i, 1]
        P[i] = rest
        P[i, :2, :2] = pos_cov[i]
    return x, P


@kernel
def congruence(F, P, Q):
    """F P F^T + Q for each track's P (T, d, d): F (T, d, d) one per track or (1, d, d) one
    for all. numpy's `F @ P @ F.T + Q` in one compiled pass, bit for bit: BLAS forms each
    product entry as a chain of fused multiply-adds over the inner index from zero, and so
    does this; the stack of small products costs numpy a BLAS call per track and product."""
    T, d = P.shape[0], P.shape[1]
    out, FP = np.empty((T, d, d)), np.empty((d, d))
    for t in range(T):
        f = F[0] if len(F) == 1 else F[t]
        for a in range(d):
            for b in range(d):
                acc = 0.0
                for k in range(d):
                    acc = fma(f[a, k], P[t, k, b], acc)
                FP[a, b] = acc
        for a in range(d):
            for b in range(d):
                acc = 0.0
                for k in range(d):
                    acc = fma(FP[a, k], f[b, k], acc)
                out[t, a, b] = acc + Q[a, b]
    return out
