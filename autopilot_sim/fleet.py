"""The physical fleet: hull dynamics, controllers and position estimates on arrays.

Truth (`dyn.north_m`, ...) stays inside the simulator for metrics; autopilots navigate on and
report the estimate (`est_*`), a GPS-like fix refreshed at the GPS rate with a first-order
Gauss-Markov error per boat (sigma `noise_sigma_m`, correlation time `correlation_s`), each boat
drawing from its own named RNG stream so adding a boat leaves the others' noise unchanged.
Each boat's battery (`FleetBattery`) is drained by its throttle, deterministically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot_sim.battery import FleetBattery
from autopilot_sim.control import FleetController
from autopilot_sim.dynamics import FleetDynamics
from autopilot_sim.hull import HullParams
from autopilot_sim.scenario import EnvironmentConfig, GpsConfig
from autopilot_sim.update_schedule import UpdateSchedule
from bridge.rng import RngStreams

#: GPS noise is drawn for this many fixes of a boat at once (32 normals, 256 bytes a boat).
GPS_BLOCK_FIXES = 8
_FOUR = np.arange(4)


@dataclass(frozen=True)
class FleetSnapshot:
    """Where the boats are: truth (simulation only) and what they report (their GPS estimate),
    (N, 2) m north-east; reported velocity (N, 2) m/s; heading (N,) rad."""

    true_ne_m: np.ndarray
    reported_ne_m: np.ndarray
    velocity_ne_mps: np.ndarray
    yaw_rad: np.ndarray


class Fleet:
    """N boats stepped together; index i is boat i."""

    def __init__(self, models: list[str], hulls: list[HullParams], north_m, east_m, yaw_rad, gps: GpsConfig,
                 environment: EnvironmentConfig, rng: RngStreams) -> None:
        n = len(hulls)
        self.n = n
        self.dyn = FleetDynamics(models, hulls, north_m, east_m, yaw_rad)
        self.ctl = FleetController(n)
        self.armed = np.zeros(n, dtype=bool)
        #: Whether each boat's GPS has a fix; without one its estimate holds (fault injection).
        self.gps_ok = np.ones(n, dtype=bool)
        self.battery = FleetBattery(n)
        #: When each boat's 10 Hz loop has something to do (`SitlHost` runs only those).
        self.updates = UpdateSchedule(n)
        self.gps_sigma_m = np.full(n, gps.noise_sigma_m)
        self.gps_vel_sigma_mps = np.full(n, gps.velocity_sigma_mps)
        self.gps_period_us = np.full(n, int(1e6 / gps.rate_hz), dtype=np.int64)
        self.gps_tau_s = gps.correlation_s
        self.current = (environment.current_north_mps, environment.current_east_mps)
        self.wind = (environment.wind_north_mps, environment.wind_east_mps)
        self._rngs = [rng.stream(f"boat/{i}/gps") for i in range(n)]
        self._err_n = np.array([r.normal(0.0, 1.0) for r in self._rngs]) * self.gps_sigma_m
        self._err_e = np.array([r.normal(0.0, 1.0) for r in self._rngs]) * self.gps_sigma_m
        self._gps_due_us = np.zeros(n, dtype=np.int64)
        self._gps_z = np.empty((n, 4 * GPS_BLOCK_FIXES))
        self._gps_z_used = np.full(n, 4 * GPS_BLOCK_FIXES, dtype=np.int64)  # all used: draw at the first fix
        self._gps_a = np.empty(n)
        self._gps_s = np.empty(n)
        for i in range(n):
            self._gps_factors(i)
        self.est_n_m = self.dyn.north_m + self._err_n
        self.est_e_m = self.dyn.east_m + self._err_e
        self.est_vn_mps = np.zeros(n)
        self.est_ve_mps = np.zeros(n)

    def step(self, now_us: int, dt_s: float) -> None:
        """Controllers on the estimate, then physics, then any GPS fixes that are due."""
        ctl = self.ctl
        ctl.step(self.dyn, self.est_n_m, self.est_e_m, dt_s, self.armed)
        self.dyn.step(dt_s, self.current, self.wind)
        self.battery.step(self.dyn.throttle, dt_s)
        due = np.flatnonzero((self._gps_due_us <= now_us) & self.gps_ok)
        if due.size:
            self._fix(due, now_us)

    def _fix(self, idx: np.ndarray, now_us: int) -> None:
        """A GPS fix for boats `idx`: each one's error a first-order Gauss-Markov step (its
        own `_gps_a`, `_gps_s`), its velocity a noisy sample, its next fix one period on."""
        dyn = self.dyn
        z = self._gps_normals(idx)
        self._err_n[idx] = self._gps_a[idx] * self._err_n[idx] + self._gps_s[idx] * z[:, 0]
        self._err_e[idx] = self._gps_a[idx] * self._err_e[idx] + self._gps_s[idx] * z[:, 1]
        vs = self.gps_vel_sigma_mps[idx]
        self.est_vn_mps[idx] = dyn.vn_mps[idx] + vs * z[:, 2]
        self.est_ve_mps[idx] = dyn.ve_mps[idx] + vs * z[:, 3]
        self._gps_due_us[idx] = now_us + self.gps_period_us[idx]
        self.est_n_m[idx] = dyn.north_m[idx] + self._err_n[idx]
        self.est_e_m[idx] = dyn.east_m[idx] + self._err_e[idx]

    def _gps_normals(self, idx: np.ndarray) -> np.ndarray:
        """The next 4 standard normals of each boat's GPS stream, (len(idx), 4). Each stream
        is drawn `GPS_BLOCK_FIXES` fixes at a time and handed out 4 by 4: a Generator gives
        the same sequence whatever the size of its draws, so this equals drawing 4 a fix."""
        width = 4 * GPS_BLOCK_FIXES
        used = self._gps_z_used[idx]
        for i in idx[used >= width].tolist():
            self._gps_z[i] = self._rngs[i].standard_normal(width)
            self._gps_z_used[i] = 0
        start = self._gps_z_used[idx]
        self._gps_z_used[idx] = start + 4
        return self._gps_z[idx[:, None], start[:, None] + _FOUR]

    def _gps_factors(self, i: int) -> None:
        """Boat `i`'s Gauss-Markov factors for its period and sigma: a = exp(-T / tau) and
        s = sigma sqrt(1 - a^2), so the error keeps its sigma from fix to fix."""
        a = math.exp(-(self.gps_period_us[i] / 1e6) / self.gps_tau_s)
        self._gps_a[i] = a
        self._gps_s[i] = self.gps_sigma_m[i] * math.sqrt(1.0 - a * a)

    def actuator_outputs(self, i: int) -> dict[int, float]:
        """Boat `i`'s actuators by servo function, each in [-1, 1], as its boat model drives
        them: a rudder boat's throttle and steering (+ = turn right), a skid boat's throttle
        left and right."""
        return self.dyn.outputs(i)

    def snapshot(self) -> FleetSnapshot:
        d = self.dyn
        return FleetSnapshot(_columns(d.north_m, d.east_m), _columns(self.est_n_m, self.est_e_m),
                             _columns(self.est_vn_mps, self.est_ve_mps), d.yaw_rad.copy())

    def set_gps(self, i: int, sigma_m: float | None = None, rate_hz: float | None = None) -> None:
        if sigma_m is not None:
            self.gps_sigma_m[i] = max(0.0, sigma_m)
        if rate_hz is not None and rate_hz > 0:
            self.gps_period_us[i] = int(1e6 / min(rate_hz, 50.0))
        self._gps_factors(i)


def _columns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.stack([a, b], axis=1) without np.stack's Python-level checks: taken twice a tick."""
    out = np.empty((len(a), 2))
    out[:, 0], out[:, 1] = a, b
    return out
