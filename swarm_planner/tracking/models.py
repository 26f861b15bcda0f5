"""Linear motion models in the fleet's north-east frame, state order [n, e, vn, ve(, an, ae)].

Process noise is white-noise acceleration (constant velocity) or white-noise jerk (nearly
constant acceleration) of spectral density `q` (m^2/s^3, resp. m^2/s^5), discretised exactly:
per axis the constant-velocity Q is q [[dt^3/3, dt^2/2], [dt^2/2, dt]] - filterpy's
`Q_continuous_white_noise(2, dt, q)` and Stone Soup's `ConstantVelocity(q)`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds


@dataclass(frozen=True)
class MotionModelConfig:
    kind: Literal["constant_velocity", "constant_acceleration"] = "constant_velocity"
    q: float = field(default=0.05, metadata=bounds(gt=0))


class LinearMotionModel:
    """x(t+dt) = F(dt) x(t) + w, w ~ N(0, Q(dt)); `H` picks the position."""

    def __init__(self, order: int, q: float) -> None:
        self.order = order  # 1: constant velocity, 2: nearly constant acceleration
        self.q = q
        self.dim = 2 * (order + 1)
        self.H = np.zeros((2, self.dim))
        self.H[0, 0] = self.H[1, 1] = 1.0
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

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
        in the state order [n, e, vn, ve, an, ae]."""
        k = self.order + 1
        f1 = np.eye(k)
        for r in range(k):
            for c in range(r + 1, k):
                f1[r, c] = dt ** (c - r) / math.factorial(c - r)
        return np.kron(f1, np.eye(2))

    def Q(self, dt: float) -> np.ndarray:
        if self.order == 1:
            q1 = np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        else:
            q1 = np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6],
                           [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                           [dt ** 3 / 6, dt ** 2 / 2, dt]])
        return np.kron(self.q * q1, np.eye(2))


def build_model(cfg: MotionModelConfig) -> LinearMotionModel:
    return LinearMotionModel(1 if cfg.kind == "constant_velocity" else 2, cfg.q)
