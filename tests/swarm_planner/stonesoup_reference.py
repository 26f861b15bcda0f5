"""The same scenario through usv-swarm's tracker and Stone Soup's GNN tracker.

One boat's sensor at the origin sees 5 constant-velocity targets in a 300 m square (pd 0.9,
sigma 2 m, Poisson clutter over the square, 2 Hz). Both trackers get the same detections and
the same models: constant velocity with q, Mahalanobis gating at the same chi-square gate,
2-D assignment, initiation after 3 points, deletion after 4 scans without an update.
"""

from __future__ import annotations

import datetime

import numpy as np

from bridge.payload import DetectionBatch, MeasurementModel

Q = 0.05
SIGMA_M = 2.0
DT_S = 0.5
HALF_M = 150.0


def scenario(seed: int, n_targets: int = 5, scans: int = 100, clutter: float = 2.0, pd: float = 0.9):
    """[(time_us, truth (T, 2), detections (k, 2))]."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-100, 100, (n_targets, 2))
    vel = rng.normal(0, 1.0, (n_targets, 2))
    out = []
    for k in range(scans):
        acc = rng.normal(0, np.sqrt(Q / DT_S), (n_targets, 2))
        vel = vel + acc * DT_S
        pos = pos + vel * DT_S
        seen = rng.random(n_targets) < pd
        z = pos[seen] + rng.normal(0, SIGMA_M, (int(seen.sum()), 2))
        c = rng.uniform(-HALF_M, HALF_M, (rng.poisson(clutter), 2))
        det = np.vstack([z, c])
        out.append((int(k * DT_S * 1e6), pos.copy(), det[rng.permutation(len(det))]))
    return out


def batch_of(t_us: int, det: np.ndarray) -> DetectionBatch:
    return DetectionBatch(1, t_us, 0.0, 0.0, MeasurementModel.POSITION_NE, det,
                          np.repeat(np.eye(2)[None] * SIGMA_M ** 2, len(det), 0), float("nan"))


def stonesoup_tracks(data, gate: float):
    """Per scan: array (k, 2) of Stone Soup's track positions (tracks with >= 3 states)."""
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
    from stonesoup.tracker.simple import MultiTargetTracker
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import GaussianState
    from stonesoup.updater.kalman import KalmanUpdater

    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(Q), ConstantVelocity(Q)])
    measurement = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.eye(2) * SIGMA_M ** 2)
    predictor = KalmanPredictor(transition)
    updater = KalmanUpdater(measurement)
    hypothesiser = DistanceHypothesiser(predictor, updater, measure=Mahalanobis(), missed_distance=np.sqrt(gate))
    associator = GNNWith2DAssignment(hypothesiser)
    deleter = UpdateTimeStepsDeleter(time_steps_since_update=4)
    prior = GaussianState([[0], [0], [0], [0]], np.diag([0, 4.0, 0, 4.0]))
    initiator = MultiMeasurementInitiator(prior, deleter, associator, updater, measurement, min_points=3)
    t0 = datetime.datetime(2026, 1, 1)

    def detector():
        for t_us, _, det in data:
            ts = t0 + datetime.timedelta(microseconds=t_us)
            yield ts, {Detection(np.array([[d[0]], [d[1]]]), timestamp=ts, measurement_model=measurement)
                       for d in det}

    out = []
    for _, tracks in MultiTargetTracker(initiator, deleter, detector(), associator, updater):
        out.append(np.array([[float(t.state_vector[0, 0]), float(t.state_vector[2, 0])] for t in tracks]).reshape(-1, 2))
    return out
