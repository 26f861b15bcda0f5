"""What compiles the tracker's kernels ahead of a first mission (`python -m usv_swarm.warm` runs it).

numba compiles a kernel at its first call and caches the machine code on disk (in
`__pycache__` beside the source, or the user's cache when that is read-only), where every
later process finds it at once. Without this, a fresh install's first mission spends some 15 s
compiling (6 s of it numba's own start), and each process that meets a kernel not yet
compiled pays that again.

It runs every model with both associators over a few scans of two boats watching three
targets, two of them crossing, so that every compiled path is reached: gating, contests,
fused updates, new tracks from both boats, duplicates, JPDA's joint events, and coverage.
The detections are fed twice, as writable arrays (a mission in one process) and as
read-only ones (decoded from the network), which numba compiles apart; so are a neighbour's
shared tracks, which a boat's picture predicts to now (`picture.py`).
"""

from __future__ import annotations

import numpy as np

from bridge.payload import DetectionBatch, MeasurementModel
from swarm_planner.tracking.imm import ImmConfig
from swarm_planner.tracking.jpda import JpdaConfig
from swarm_planner.tracking.kalman import predict
from swarm_planner.tracking.measurement import SensorModel
from swarm_planner.tracking.models import CaConfig, CtConfig, CvConfig, LinearMotionModel
from swarm_planner.tracking.tracker import MultiTargetTracker, TrackerConfig

SCANS = 16
SCAN_PERIOD_US = 500_000


def _scans(read_only: bool) -> list[tuple[int, list[DetectionBatch]]]:
    """Two boats 40 m apart, three targets (two crossing between them) seen from the first,
    second and fifth scan on (a table of one track slices into contiguous arrays, of
    several into strided ones: numba compiles those apart too), 1 m noise."""
    rng = np.random.default_rng(0)
    boats = ((0.0, 0.0), (0.0, 40.0))
    out = []
    for k in range(SCANS):
        t = k * SCAN_PERIOD_US / 1e6
        targets = np.array([[10.0, 5.0 + t], [10.0, 15.0 - t], [-20.0 + t, 20.0]])[:1 + (k > 0) + (k > 3)]
        batches = []
        for sysid, boat in enumerate(boats, start=1):
            z = targets + rng.normal(0.0, 1.0, targets.shape)
            cov = np.repeat(np.eye(2)[None], len(z), axis=0)
            if read_only:
                z.flags.writeable = cov.flags.writeable = False
            batches.append(DetectionBatch(sysid, k * SCAN_PERIOD_US, boat[0], boat[1], MeasurementModel.POSITION_NE,
                                          z, cov, 60.0))
        out.append((k * SCAN_PERIOD_US, batches))
    return out


def warm() -> int:
    """Run every model with both associators; returns how many tracker runs it made."""
    sensor = SensorModel(pd_at_zero_range=0.9, pd_at_radius=0.9, clutter_per_scan=1.0)
    runs = 0
    for model in (CvConfig(), CaConfig(), CtConfig(), ImmConfig()):
        for association in (None, JpdaConfig()):
            cfg = TrackerConfig(model=model) if association is None else TrackerConfig(model=model,
                                                                                      association=association)
            for read_only in (False, True):
                tracker = MultiTargetTracker(cfg, sensor)
                for t_us, batches in _scans(read_only):
                    tracker.process(t_us, batches)
                    tracker.process(t_us + 1, batches[:1])  # one boat's scan alone
                runs += 1
    x, P = np.zeros((2, 4)), np.repeat(np.eye(4)[None], 2, axis=0)  # a neighbour's tracks, as decoded
    x.flags.writeable = P.flags.writeable = False
    predict(LinearMotionModel(1, 0.5), x, P, 0.5)
    return runs
