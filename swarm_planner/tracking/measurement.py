"""Detections as north/east position measurements for a linear Kalman update.

Position detections pass through. Range/bearing detections are converted,
z = boat + r [cos b, sin b], with R = J diag(sr^2, sb^2) J^T, J the Jacobian of the
conversion (the converted-measurement filter; accurate while r * sigma_b stays small against
the range, as for boat radars at tens to hundreds of metres).
"""

from __future__ import annotations

import numpy as np

from bridge.payload import DetectionBatch, MeasurementModel


def position_measurements(batch: DetectionBatch) -> tuple[np.ndarray, np.ndarray]:
    """(z (k, 2) m, R (k, 2, 2) m^2) in the fleet's north-east frame."""
    z, cov = np.asarray(batch.z, dtype=float).reshape(-1, 2), np.asarray(batch.cov, dtype=float).reshape(-1, 2, 2)
    if batch.model == MeasurementModel.POSITION_NE:
        return z, cov
    r, b = z[:, 0], z[:, 1]
    c, s = np.cos(b), np.sin(b)
    pos = np.stack([batch.boat_north_m + r * c, batch.boat_east_m + r * s], axis=1)
    J = np.empty((len(z), 2, 2))
    J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1] = c, -r * s, s, r * c
    return pos, J @ cov @ np.swapaxes(J, 1, 2)
