"""The initiator role: start tentative tracks from detections no track took, and confirm
or abandon them.

`m_of_n` (today's rule): detections of different boats that gate on each other (using
R1 + R2) are one new target - connected groups start one track each, fused in information
form (P^-1 = sum R_k^-1, x = P sum R_k^-1 z_k), so several boats seeing a new target start
one track, not one each. A track is confirmed once M of its last N opportunities were hits,
and abandoned while tentative once it has had N opportunities without that.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from bridge.jit import kernel
from swarm_planner.tracking.clusters import components
from swarm_planner.tracking.filters import Filter
from swarm_planner.tracking.gating import gated_pairs_within_one_set
from swarm_planner.tracking.kalman import information_sums, inverse
from swarm_planner.tracking.measurement import Scan
from swarm_planner.tracking.tracks import TrackTable


class Initiator(ABC):
    #: opportunities the lifecycle history keeps (bits)
    window: int

    @abstractmethod
    def initiate(self, tracks: TrackTable, filt: Filter, scan: Scan, free: np.ndarray,
                 threshold: float, now_us: int) -> int:
        """Start tentative tracks from the detections `free` (D,) marks; returns how many."""

    @abstractmethod
    def confirmed(self, tracks: TrackTable) -> np.ndarray:
        """Tentative tracks to confirm now (T,)."""

    @abstractmethod
    def abandoned(self, tracks: TrackTable) -> np.ndarray:
        """Tentative tracks that can no longer be confirmed (T,)."""


@dataclass(frozen=True)
class MOfNConfig:
    """Confirm after `confirm_m` hits in the last `confirm_n` opportunities; new tracks
    start at rest with velocity standard deviation `initial_speed_sigma_mps` per axis."""

    kind: Literal["m_of_n"] = "m_of_n"
    confirm_m: int = field(default=3, metadata=bounds(ge=1))
    confirm_n: int = field(default=4, metadata=bounds(ge=1, le=62))
    initial_speed_sigma_mps: float = field(default=2.0, metadata=bounds(gt=0))

    def __post_init__(self) -> None:
        if self.confirm_m > self.confirm_n:
            raise ValueError(f"confirm_m ({self.confirm_m}) must not exceed confirm_n ({self.confirm_n})")


class MOfNInitiator(Initiator):
    def __init__(self, cfg: MOfNConfig = MOfNConfig()) -> None:
        self.cfg = cfg
        self.window = cfg.confirm_n

    def initiate(self, tracks, filt, scan, free, threshold, now_us):
        rows = free.nonzero()[0]  # then takes: a third of a boolean index's cost on a few rows
        if not len(rows):
            return 0
        z, R, group = scan.z.take(rows, axis=0), scan.R.take(rows, axis=0), scan.group.take(rows)
        k, label = len(z), None
        if len(scan.radius_m) > 1 and group.min() != group.max():  # one boat's are all different targets
            i, j = gated_pairs_within_one_set(z, R, threshold, group)
            if i.size:
                k, label = components(len(z), i, j)
        if label is None:  # every detection its own track: its fix is the detection
            pos, P_pos = z, R
        else:  # a group's detections fused: information sums
            info, vec = information_sums(k, label, z, R)
            P_pos = inverse(info)
            pos = np.einsum("kij,kj->ki", P_pos, vec)
        x, P, extra = filt.prior(pos, P_pos, self.cfg.initial_speed_sigma_mps)
        tracks.add(x, P, now_us, extra)
        return k

    def confirmed(self, tracks):
        return _tentative_reaching(tracks.confirmed, tracks.hits(), self.cfg.confirm_m)

    def abandoned(self, tracks):
        return _tentative_reaching(tracks.confirmed, tracks.opportunities, self.cfg.confirm_n)


@kernel
def _tentative_reaching(confirmed, count, at_least):
    """~confirmed & (count >= at_least) in one pass: a scan's few tracks pay numpy's fixed
    cost per operation, not per track."""
    out = np.empty(len(confirmed), np.bool_)
    for t in range(len(confirmed)):
        out[t] = not confirmed[t] and count[t] >= at_least
    return out
