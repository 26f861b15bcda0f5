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
import math
from dataclasses import dataclass, field

import numpy as np

from bridge.config import bounds
from bridge.payload import DetectionBatch
from swarm_planner.tracking.association import gnn
from swarm_planner.tracking.gating import gate_threshold, mahalanobis_sq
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
        meas = [position_measurements(b) for b in batches]
        self.counters.detections += sum(len(z) for z, _ in meas)
        n_old = len(tr)
        pos, pos_cov = tr.x[:, :2], tr.P[:, :2, :2]
        hit = np.zeros(n_old, dtype=bool)
        covered = np.zeros(n_old, dtype=bool)
        upd_track, upd_z, upd_R, spare = [], [], [], []
        for b, (z, R) in zip(batches, meas):
            if n_old:
                covered |= _inside(pos, b)
            if not len(z):
                continue
            free = np.ones(len(z), dtype=bool)
            if n_old:
                rows, cols = gnn(mahalanobis_sq(pos, pos_cov, z, R), self.threshold)
                hit[rows] = True
                free[cols] = False
                upd_track.append(rows)
                upd_z.append(z[cols])
                upd_R.append(R[cols])
            spare.append((z[free], R[free]))
        if upd_track:
            rows = np.concatenate(upd_track)
            self.counters.associated += len(rows)
            tr.x, tr.P = update_many(self.model, tr.x, tr.P, rows, np.concatenate(upd_z), np.concatenate(upd_R))
        seen = np.flatnonzero(covered | hit)
        tr.record(seen, hit[seen], cfg.confirm_n)
        self._confirm(time_us)
        self._delete(n_old)
        self._merge_duplicates()
        for z, R in spare:
            self._initiate(z, R, time_us)

    def _confirm(self, now_us: int) -> None:
        tr = self.tracks
        new = ~tr.confirmed & (tr.hits() >= self.cfg.confirm_m)
        if new.any():
            tr.confirmed |= new
            tr.confirmed_us[new] = now_us
            self.counters.tracks_confirmed += int(new.sum())

    def _delete(self, n_old: int) -> None:
        cfg, tr = self.cfg, self.tracks
        sigma = np.sqrt(np.linalg.eigvalsh(tr.P[:, :2, :2])[:, -1]) if len(tr) else np.zeros(0)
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
        d2 = mahalanobis_sq(pos, cov, pos, cov)
        i, j = np.nonzero(np.triu(d2 < self.threshold, k=1))
        if i.size == 0:
            return
        drop = np.zeros(len(tr), dtype=bool)
        for a, b in zip(i.tolist(), j.tolist()):  # few pairs; ids increase with age order
            if drop[a] or drop[b]:
                continue
            keep_a = (tr.confirmed[a], -tr.ids[a]) >= (tr.confirmed[b], -tr.ids[b])
            drop[b if keep_a else a] = True
        self.counters.tracks_deleted += int(drop.sum())
        tr.keep(~drop)

    def _initiate(self, z: np.ndarray, R: np.ndarray, now_us: int) -> None:
        """Detections no existing track took: join a track started in this scan (another
        boat saw the same new target) or start a tentative one."""
        tr = self.tracks
        if not len(z):
            return
        young = np.flatnonzero(tr.born_us == now_us)
        free = np.ones(len(z), dtype=bool)
        if young.size:
            rows, cols = gnn(mahalanobis_sq(tr.x[young, :2], tr.P[young, :2, :2], z, R), self.threshold)
            if rows.size:
                tr.x, tr.P = update_many(self.model, tr.x, tr.P, young[rows], z[cols], R[cols])
                free[cols] = False
        k = int(free.sum())
        if k == 0:
            return
        x = np.zeros((k, self.model.dim))
        x[:, :2] = z[free]
        P = np.zeros((k, self.model.dim, self.model.dim))
        P[:, :2, :2] = R[free]
        for d in range(2, self.model.dim):
            P[:, d, d] = self.cfg.initial_speed_sigma_mps ** 2 * (1.0 if d < 4 else 0.25)
        tr.add(x, P, now_us)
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


def _inside(pos: np.ndarray, batch: DetectionBatch) -> np.ndarray:
    """Tracks within the batch's sensed disc (all of them when the radius is not stated)."""
    if math.isnan(batch.radius_m):
        return np.ones(len(pos), dtype=bool)
    d = np.hypot(pos[:, 0] - batch.boat_north_m, pos[:, 1] - batch.boat_east_m)
    return d <= batch.radius_m
