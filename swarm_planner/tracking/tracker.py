"""The multi-target tracker: predictor, gating, GNN association, updater, initiator and
deleter composed into one scan step (Stone Soup's MultiTargetTracker roles).

One scan = every detection batch stamped with the same sim time (several boats scanning
together). Per scan:

1. predict every track to the scan time (one F, Q for all);
2. gate all tracks against all detections at once (Mahalanobis, chi-square);
3. associate per batch by GNN (a boat's sensor gives a target at most one detection), so a
   track can take one detection from each of several boats;
4. update each track with all its detections at once (information form: the same result as
   sequential updates, sensor by sensor);
5. count hits and misses for tracks inside some batch's sensed disc, confirm M of N, delete
   confirmed tracks after `delete_after_misses` misses in a row, tentative ones that can no
   longer make M of N, and any track whose position sigma exceeds `max_position_sigma_m`
   (a target that left every sensor); merge tracks that gate on each other (two tracks of
   one target sharing its detections across boats), keeping the older confirmed one;
6. start tentative tracks from unassociated detections, batch by batch, so that several boats
   seeing a new target at once start one track, not one each.

Time order: batches are buffered and processed in time order once `reorder_window_s` has
passed (fixed lag); a batch older than the last processed scan is out of sequence, counted
and dropped (its information is already superseded by newer scans).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from bridge.config import bounds
from bridge.payload import DetectionBatch
from swarm_planner.tracking.association import gnn_sparse
from swarm_planner.tracking.gating import (
    candidate_pairs,
    gate_radius,
    gate_threshold,
    max_eigenvalue_2x2,
    pair_mahalanobis_sq,
)
from swarm_planner.tracking.kalman import predict, update_many
from swarm_planner.tracking.measurement import position_measurements
from swarm_planner.tracking.models import LinearMotionModel, MotionModelConfig, build_model
from swarm_planner.tracking.tracks import TrackTable


@dataclass(frozen=True)
class TrackerConfig:
    """The `tracking:` section of a scenario."""

    model: MotionModelConfig = MotionModelConfig()
    gate_probability: float = field(default=0.999, metadata=bounds(gt=0, lt=1))
    confirm_m: int = field(default=3, metadata=bounds(ge=1))
    confirm_n: int = field(default=4, metadata=bounds(ge=1, le=62))
    delete_after_misses: int = field(default=4, metadata=bounds(ge=1))
    max_position_sigma_m: float = field(default=30.0, metadata=bounds(gt=0))
    initial_speed_sigma_mps: float = field(default=2.0, metadata=bounds(gt=0))
    reorder_window_s: float = field(default=0.0, metadata=bounds(ge=0))

    def __post_init__(self) -> None:
        if self.confirm_m > self.confirm_n:
            raise ValueError(f"confirm_m ({self.confirm_m}) must not exceed confirm_n ({self.confirm_n})")


@dataclass
class TrackerCounters:
    scans: int = 0
    detections: int = 0
    associated: int = 0
    tracks_started: int = 0
    tracks_confirmed: int = 0
    tracks_deleted: int = 0
    out_of_sequence: int = 0


class MultiTargetTracker:
    def __init__(self, cfg: TrackerConfig = TrackerConfig()) -> None:
        self.cfg = cfg
        self.model: LinearMotionModel = build_model(cfg.model)
        self.tracks = TrackTable(self.model.dim)
        self.threshold = gate_threshold(cfg.gate_probability)
        self.time_us: int | None = None
        self.counters = TrackerCounters()
        self._buffer: list[tuple[int, int, DetectionBatch]] = []
        self._order = 0

    # ------------------------------------------------------------ feeding

    def add(self, batch: DetectionBatch) -> None:
        """Queue a batch; it is processed by `step` once its time is due."""
        if self.time_us is not None and batch.time_us < self.time_us:
            self.counters.out_of_sequence += 1
            return
        heapq.heappush(self._buffer, (batch.time_us, self._order, batch))
        self._order += 1

    def step(self, now_us: int) -> None:
        """Process every queued scan older than `now_us` - reorder window, in time order."""
        due = now_us - int(self.cfg.reorder_window_s * 1e6)
        while self._buffer and self._buffer[0][0] <= due:
            t = self._buffer[0][0]
            scan = []
            while self._buffer and self._buffer[0][0] == t:
                scan.append(heapq.heappop(self._buffer)[2])
            scan.sort(key=lambda b: b.sysid)  # arrival order across boats must not matter
            self.process(t, scan)

    # ------------------------------------------------------------ one scan

    def process(self, time_us: int, batches: list[DetectionBatch]) -> None:
        cfg, tr = self.cfg, self.tracks
        if self.time_us is not None and time_us < self.time_us:
            self.counters.out_of_sequence += len(batches)
            return
        dt = 0.0 if self.time_us is None else (time_us - self.time_us) / 1e6
        self.time_us = time_us
        tr.x, tr.P = predict(self.model, tr.x, tr.P, dt)
        self.counters.scans += 1
        z, R, group = _stack([position_measurements(b) for b in batches])
        self.counters.detections += len(z)
        n_old = len(tr)
        pos, pos_cov = tr.x[:, :2], tr.P[:, :2, :2]
        hit = np.zeros(n_old, dtype=bool)
        free = np.ones(len(z), dtype=bool)
        if n_old and len(z):
            ti, di = candidate_pairs(pos, z, gate_radius(self.threshold, pos_cov, R))
            d2 = pair_mahalanobis_sq(pos[ti], pos_cov[ti], z[di], R[di])
            gated = d2 < self.threshold
            rows, cols = gnn_sparse(ti[gated], di[gated], group[di[gated]], d2[gated])
            hit[rows] = True
            free[cols] = False
            self.counters.associated += len(rows)
            tr.x, tr.P = update_many(self.model, tr.x, tr.P, rows, z[cols], R[cols])
        seen = np.flatnonzero(_covered(pos, batches) | hit)
        tr.record(seen, hit[seen], cfg.confirm_n)
        self._confirm(time_us)
        self._delete()
        self._merge_duplicates()
        self._initiate(z[free], R[free], group[free], time_us)

    def _confirm(self, now_us: int) -> None:
        tr = self.tracks
        new = ~tr.confirmed & (tr.hits() >= self.cfg.confirm_m)
        if new.any():
            tr.confirmed |= new
            tr.confirmed_us[new] = now_us
            self.counters.tracks_confirmed += int(new.sum())

    def _delete(self) -> None:
        cfg, tr = self.cfg, self.tracks
        if not len(tr):
            return
        sigma = np.sqrt(max_eigenvalue_2x2(tr.P[:, :2, :2]))
        lost = tr.confirmed & (tr.misses >= cfg.delete_after_misses)
        hopeless = ~tr.confirmed & (tr.opportunities >= cfg.confirm_n)
        dead = lost | hopeless | (sigma > cfg.max_position_sigma_m)
        if dead.any():
            self.counters.tracks_deleted += int(dead.sum())
            tr.keep(~dead)

    def _merge_duplicates(self) -> None:
        """Two tracks of one target can share its detections across boats and both live on;
        a pair whose positions are within the gate of each other is one target: the younger
        track (or the tentative one) goes."""
        tr = self.tracks
        if len(tr) < 2:
            return
        pos, cov = tr.x[:, :2], tr.P[:, :2, :2]
        i, j = candidate_pairs(pos, pos, gate_radius(self.threshold, cov, cov))
        upper = i < j
        i, j = i[upper], j[upper]
        close = pair_mahalanobis_sq(pos[i], cov[i], pos[j], cov[j]) < self.threshold
        if not close.any():
            return
        drop = np.zeros(len(tr), dtype=bool)
        for a, b in zip(i[close].tolist(), j[close].tolist()):  # few pairs
            if drop[a] or drop[b]:
                continue
            keep_a = (tr.confirmed[a], -tr.ids[a]) >= (tr.confirmed[b], -tr.ids[b])
            drop[b if keep_a else a] = True
        self.counters.tracks_deleted += int(drop.sum())
        tr.keep(~drop)

    def _initiate(self, z: np.ndarray, R: np.ndarray, group: np.ndarray, now_us: int) -> None:
        """Tentative tracks from detections no track took. Detections of different boats
        that gate on each other (R1 + R2) are one new target: connected groups start one
        track each, fused in information form."""
        if not len(z):
            return
        i, j = candidate_pairs(z, z, gate_radius(self.threshold, R, R))
        pair = (i < j) & (group[i] != group[j])
        i, j = i[pair], j[pair]
        joined = pair_mahalanobis_sq(z[i], R[i], z[j], R[j]) < self.threshold
        k, label = _components(len(z), i[joined], j[joined])
        Rinv = np.linalg.inv(R)
        info = np.zeros((k, 2, 2))
        vec = np.zeros((k, 2))
        np.add.at(info, label, Rinv)
        np.add.at(vec, label, np.einsum("kij,kj->ki", Rinv, z))
        P_pos = np.linalg.inv(info)
        x = np.zeros((k, self.model.dim))
        x[:, :2] = np.einsum("kij,kj->ki", P_pos, vec)
        P = np.zeros((k, self.model.dim, self.model.dim))
        P[:, :2, :2] = P_pos
        for d in range(2, self.model.dim):
            P[:, d, d] = self.cfg.initial_speed_sigma_mps ** 2 * (1.0 if d < 4 else 0.25)
        self.tracks.add(x, P, now_us)
        self.counters.tracks_started += k

    # ------------------------------------------------------------ output

    def confirmed(self, now_us: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, x, P) of confirmed tracks, predicted to `now_us` if given."""
        tr = self.tracks
        sel = tr.confirmed
        x, P = tr.x[sel], tr.P[sel]
        if now_us is not None and self.time_us is not None and now_us > self.time_us:
            x, P = predict(self.model, x, P, (now_us - self.time_us) / 1e6)
        return tr.ids[sel], x, P


def _components(n: int, i: np.ndarray, j: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of n nodes joined by edges (i, j): (count, label per node)."""
    if i.size == 0:
        return n, np.arange(n)
    graph = coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    return connected_components(graph, directed=False)


def _stack(meas: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All detections of a scan: z (D, 2), R (D, 2, 2) and the batch each came from (D,)."""
    if not meas:
        return np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0, dtype=int)
    group = np.concatenate([np.full(len(z), b) for b, (z, _) in enumerate(meas)])
    return np.concatenate([z for z, _ in meas]), np.concatenate([r for _, r in meas]), group


def _covered(pos: np.ndarray, batches: list[DetectionBatch]) -> np.ndarray:
    """Tracks within some batch's sensed disc; a batch without a stated radius covers all."""
    covered = np.zeros(len(pos), dtype=bool)
    if not len(pos) or not batches:
        return covered
    radius = np.array([b.radius_m for b in batches])
    if np.isnan(radius).any():
        covered[:] = True
        return covered
    boats = np.array([[b.boat_north_m, b.boat_east_m] for b in batches])
    near = cKDTree(pos).query_ball_point(boats, radius)
    for rows in near:
        covered[rows] = True
    return covered
