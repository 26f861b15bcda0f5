"""The fleet's GPS estimate: a first-order Gauss-Markov position error and a noisy velocity
per fix, drawn from each boat's own `boat/<i>/gps` stream."""

from __future__ import annotations

import math

import numpy as np

from autopilot_sim.fleet import GPS_BLOCK_FIXES, Fleet
from autopilot_sim.hull import HullParams
from autopilot_sim.scenario import EnvironmentConfig, GpsConfig
from bridge.rng import RngStreams


def _fleet(n: int, gps: GpsConfig, seed: int = 7) -> Fleet:
    fleet = Fleet(["motorboat"] * n, [HullParams()] * n, np.zeros(n), np.zeros(n), np.zeros(n), gps,
                  EnvironmentConfig(), RngStreams(seed))
    fleet.armed[:] = True
    fleet.ctl.kind[:] = 2  # heading and speed
    fleet.ctl.speed_mps[:] = 2.0
    return fleet


def test_each_fix_takes_the_next_four_normals_of_the_boats_own_stream():
    """Drawn in blocks of GPS_BLOCK_FIXES fixes, the estimate equals one drawn 4 normals a
    fix, one boat's stream at a time (a boat's rate change mid-run included)."""
    gps = GpsConfig(noise_sigma_m=1.5, velocity_sigma_mps=0.2, rate_hz=10.0)
    n, ticks = 3, 3 * 5 * GPS_BLOCK_FIXES + 7
    fleet = _fleet(n, gps)
    streams = RngStreams(7)
    ref = [streams.stream(f"boat/{i}/gps") for i in range(n)]
    err_n = [r.normal(0.0, 1.0) * gps.noise_sigma_m for r in ref]
    err_e = [r.normal(0.0, 1.0) * gps.noise_sigma_m for r in ref]
    period_us, due_us = [100_000] * n, [0] * n
    for k in range(ticks):
        now_us = k * 20_000
        if k == 40:
            fleet.set_gps(1, rate_hz=25.0)
            period_us[1] = 40_000
        fleet.step(now_us, 0.02)
        for i in range(n):
            if due_us[i] > now_us:
                continue
            a = math.exp(-(period_us[i] / 1e6) / gps.correlation_s)
            s = gps.noise_sigma_m * math.sqrt(1.0 - a * a)
            z = ref[i].normal(0.0, 1.0, 4)
            err_n[i], err_e[i] = a * err_n[i] + s * z[0], a * err_e[i] + s * z[1]
            due_us[i] = now_us + period_us[i]
            # the fix samples the hull after this tick's physics
            assert fleet.est_vn_mps[i] == fleet.dyn.vn_mps[i] + gps.velocity_sigma_mps * z[2]
            assert fleet.est_ve_mps[i] == fleet.dyn.ve_mps[i] + gps.velocity_sigma_mps * z[3]
            assert fleet.est_n_m[i] == fleet.dyn.north_m[i] + err_n[i]
            assert fleet.est_e_m[i] == fleet.dyn.east_m[i] + err_e[i]


def test_the_position_error_keeps_its_sigma_and_is_correlated_over_the_correlation_time():
    gps = GpsConfig(noise_sigma_m=2.0, velocity_sigma_mps=0.0, rate_hz=5.0, correlation_s=2.0)
    fleet = _fleet(400, gps)
    errors = []
    for k in range(1000):  # 20 s, a sample at each fix
        fleet.step(k * 20_000, 0.02)
        if k % 10 == 0:
            errors.append(fleet.est_n_m - fleet.dyn.north_m)
    e = np.array(errors)
    assert abs(e.std() / gps.noise_sigma_m - 1.0) < 0.05
    lag = int(round(gps.correlation_s * gps.rate_hz))  # one correlation time: rho = 1/e
    rho = np.corrcoef(e[:-lag].ravel(), e[lag:].ravel())[0, 1]
    assert abs(rho - math.exp(-1.0)) < 0.05
