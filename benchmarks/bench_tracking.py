"""Tracker cost per scan: 20 targets seen by 20 boats and 200 by 200, 2 Hz, with clutter.

Boats on a grid, targets moving (random heading, 1 m/s) in an area scaled with the fleet,
detections from the simulated sensors (pd 0.9, sigma 2 m, 0.5 false alarms per scan per
boat). One scan = every boat's batch at one time. Microseconds per scan for usv-swarm's
tracker and, on the same detections, for Stone Soup's GNN tracker (all of a scan's detections
as one set, which is how its MultiTargetTracker takes them).

    python benchmarks/bench_tracking.py
"""

from __future__ import annotations

import datetime
import json
import time

import numpy as np

from autopilot_sim.sensors import SensorConfig, Sensors
from autopilot_sim.targets import TargetConfig, Targets
from bridge.area import AreaConfig
from bridge.rng import RngStreams
from swarm_planner.tracking.tracker import MultiTargetTracker

TARGET_US = {20: 1000.0, 200: 10000.0}


def scans(n: int, count: int, seed: int = 1):
    side = int(np.ceil(np.sqrt(n)))
    spacing = 60.0
    half = side * spacing / 2
    g = (np.arange(side) - (side - 1) / 2) * spacing
    boats = np.array([(a, b) for a in g for b in g])[:n]
    rng = RngStreams(seed)
    area = AreaConfig(-half, half, -half, half)
    targets = Targets(tuple(TargetConfig("random_heading", speed_mps=1.0) for _ in range(n)), area, 0.5, rng)
    sensors = Sensors(SensorConfig(radius_m=50.0, pd_at_zero_range=0.9, pd_at_radius=0.9, position_sigma_m=2.0,
                                   clutter_per_scan=0.5), np.full(n, 50.0), list(range(1, n + 1)), rng)
    out = []
    for k in range(count):
        targets.step(boats)
        out.append((k * 500_000, sensors.scan(k * 500_000, boats, boats, targets.pos_ne_m)))
    return out


def ours_us(data) -> tuple[float, int]:
    tr = MultiTargetTracker()
    times = []
    for t_us, batches in data:
        t0 = time.perf_counter()
        tr.process(t_us, batches)
        times.append(time.perf_counter() - t0)
    return float(np.median(times[10:]) * 1e6), int(tr.tracks.confirmed.sum())


def stonesoup_us(data, gate: float, limit: int) -> float:
    from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
    from stonesoup.deleter.time import UpdateTimeStepsDeleter
    from stonesoup.hypothesiser.distance import DistanceHypothesiser
    from stonesoup.initiator.simple import MultiMeasurementInitiator
    from stonesoup.measures import Mahalanobis
    from stonesoup.models.measurement.linear import LinearGaussian
    from stonesoup.models.transition.linear import (
        CombinedLinearGaussianTransitionModel,
        ConstantVelocity,
    )
    from stonesoup.predictor.kalman import KalmanPredictor
    from stonesoup.tracker.simple import MultiTargetTracker as SsTracker
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import GaussianState
    from stonesoup.updater.kalman import KalmanUpdater

    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(0.05), ConstantVelocity(0.05)])
    meas = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.eye(2) * 4.0)
    predictor, updater = KalmanPredictor(transition), KalmanUpdater(meas)
    assoc = GNNWith2DAssignment(DistanceHypothesiser(predictor, updater, Mahalanobis(), missed_distance=np.sqrt(gate)))
    deleter = UpdateTimeStepsDeleter(4)
    init = MultiMeasurementInitiator(GaussianState([[0], [0], [0], [0]], np.diag([0, 4.0, 0, 4.0])),
                                     deleter, assoc, updater, meas, min_points=3)
    t0 = datetime.datetime(2026, 1, 1)
    stamps = []

    def detector():
        for t_us, batches in data[:limit]:
            ts = t0 + datetime.timedelta(microseconds=t_us)
            dets = {Detection(np.array([[z[0]], [z[1]]]), timestamp=ts, measurement_model=meas)
                    for b in batches for z in b.z}
            stamps.append(time.perf_counter())
            yield ts, dets

    for _ in SsTracker(init, deleter, detector(), assoc, updater):
        pass
    stamps.append(time.perf_counter())
    return float(np.median(np.diff(stamps)[5:]) * 1e6)


def main() -> None:
    for n, ss_scans in ((20, 60), (200, 12)):
        data = scans(n, 60)
        us, confirmed = ours_us(data)
        ss = stonesoup_us(data, MultiTargetTracker().threshold, ss_scans)
        print(json.dumps({"boats": n, "targets": n, "detections_per_scan": round(np.mean([sum(len(b) for b in bs) for _, bs in data]), 1),
                          "ours_us_per_scan": round(us, 1), "target_us": TARGET_US[n],
                          "stonesoup_us_per_scan": round(ss, 1), "speedup": round(ss / us, 1),
                          "confirmed_tracks": confirmed}), flush=True)


if __name__ == "__main__":
    main()
