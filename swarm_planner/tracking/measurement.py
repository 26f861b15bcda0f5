"""Detections as north/east position measurements for a linear Kalman update.

Position detections pass through. Range/bearing detections are converted,
z = boat + r [cos b, sin b], with R = J diag(sr^2, sb^2) J^T, J the Jacobian of the
conversion (the converted-measurement filter; accurate while r * sigma_b stays small against
the range, as for boat radars at tens to hundreds of metres).

A `Scan` stacks the batches of one scan; a `SensorModel` is what the tracker assumes of the
sensors (detection probability and clutter density), for JPDA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.payload import DetectionBatch, MeasurementModel

_F64 = np.dtype(np.float64)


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


@dataclass(eq=False, slots=True)  # not frozen: its init costs 0.9 us a scan, a plain one 0.25
class Scan:
    """Every detection batch of one scan, stacked: z (D, 2) m and R (D, 2, 2) m^2 in the
    north-east frame, `group` (D,) the batch each detection came from, and per batch the
    reporting boat's position `boat_ne_m` (B, 2) and sensing radius `radius_m` (B,) (NaN:
    not stated)."""

    z: np.ndarray
    R: np.ndarray
    group: np.ndarray
    boat_ne_m: np.ndarray
    radius_m: np.ndarray

    @classmethod
    def of(cls, batches: list[DetectionBatch]) -> Scan:
        where, zs, covs, sizes = [], [], [], []
        plain = True  # positions as float64 arrays pass through (a builtin dtype is one object: `is` tells)
        for b in batches:  # one pass: a scan of a big fleet is hundreds of small batches
            z, cov = b.z, b.cov
            where += (b.boat_north_m, b.boat_east_m, b.radius_m)  # flat: numpy reads a flat list fastest
            zs.append(z)
            covs.append(cov)
            sizes.append(len(z))
            plain = plain and b.model is MeasurementModel.POSITION_NE and z.ndim == 2 and cov.ndim == 3 \
                and z.dtype is _F64 and cov.dtype is _F64
        where = np.array(where, dtype=float).reshape(-1, 3)
        boats, radius = where[:, :2], where[:, 2]
        if not batches:
            return cls(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0, dtype=int), boats, radius)
        if not plain:
            zs, covs = zip(*(position_measurements(b) for b in batches))
            sizes = [len(z) for z in zs]
        if len(batches) == 1:
            return cls(zs[0], covs[0], np.zeros(sizes[0], dtype=int), boats, radius)
        return cls(np.concatenate(zs), np.concatenate(covs), np.repeat(np.arange(len(batches)), sizes), boats, radius)

    def __len__(self) -> int:
        return len(self.z)


@dataclass(frozen=True)
class SensorModel:
    """What a tracker assumes of the sensors that make the batches (the simulated sensor's
    settings, passed in by the mission): a target at range r inside a batch's sensing radius
    rho is detected with probability pd(r) = pd_at_zero_range + (pd_at_radius -
    pd_at_zero_range) r / rho, and Poisson(`clutter_per_scan`) false alarms fall uniformly on
    the sensed disc, a density of clutter_per_scan / (pi rho^2) per m^2."""

    pd_at_zero_range: float
    pd_at_radius: float
    clutter_per_scan: float

    def pd(self, range_m: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """pd(r), 0 beyond the radius."""
        p = self.pd_at_zero_range + (self.pd_at_radius - self.pd_at_zero_range) * range_m / radius_m
        return np.where(range_m <= radius_m, p, 0.0)

    def clutter_per_m2(self, radius_m: np.ndarray) -> np.ndarray:
        return self.clutter_per_scan / (np.pi * radius_m ** 2)
