"""The multi-target tracker: a filter, an associator, an initiator and a deleter, composed
into one scan step (Stone Soup's MultiTargetTracker roles), each chosen in the scenario's
`tracking:` section through a registry below.

One scan = every detection batch stamped with the same sim time (several boats scanning
together). Per scan:

1. the filter predicts every track to the scan time;
2. the associator gates all tracks against all detections (Mahalanobis, chi-square) and
   updates the tracks with the detections it gives them (`gnn`: one per track and batch by
   2-D assignment, all of a track's at once in information form; `jpda`: probabilistic,
   batch after batch);
3. hits and misses are counted for tracks inside some batch's sensed disc; the initiator
   confirms (M of N) and abandons tentative tracks, the deleter drops lost tracks (misses in
   a row, or position sigma too large: a target that left every sensor) and one of each
   pair of duplicates (two tracks of one target sharing its detections across boats);
4. the initiator starts tentative tracks from the detections no track used, one per group
   of detections from different boats that gate on each other.

Time order: batches are buffered and processed in time order once `reorder_window_s` has
passed (fixed lag); a batch older than the last processed scan is out of sequence, counted
and dropped (its information is already superseded by newer scans).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bridge.config import bounds
from bridge.jit import kernel
from bridge.payload import DetectionBatch
from swarm_planner.tracking.association import Associator, GnnAssociator, GnnConfig
from swarm_planner.tracking.deleter import Deleter, MissesOrSigmaConfig, MissesOrSigmaDeleter
from swarm_planner.tracking.filters import Filter, KalmanFilter
from swarm_planner.tracking.gating import COMPILED_PAIRS, ball_pairs, gate_threshold
from swarm_planner.tracking.imm import ImmConfig, ImmFilter
from swarm_planner.tracking.initiator import Initiator, MOfNConfig, MOfNInitiator
from swarm_planner.tracking.jpda import JpdaAssociator, JpdaConfig
from swarm_planner.tracking.measurement import Scan, SensorModel
from swarm_planner.tracking.models import (
    CaConfig,
    CoordinatedTurnModel,
    CtConfig,
    CvConfig,
    LinearMotionModel,
)
from swarm_planner.tracking.tracks import TrackTable

ModelConfig = CvConfig | CaConfig | CtConfig | ImmConfig
AssociationConfig = GnnConfig | JpdaConfig


@dataclass(frozen=True)
class TrackerConfig:
    """The `tracking:` section of a scenario: one config per role, its `kind` naming the
    variant (docs/tracking.md)."""

    model: ModelConfig = CvConfig()
    association: AssociationConfig = GnnConfig()
    initiator: MOfNConfig = MOfNConfig()
    deleter: MissesOrSigmaConfig = MissesOrSigmaConfig()
    gate_probability: float = field(default=0.999, metadata=bounds(gt=0, lt=1))
    reorder_window_s: float = field(default=0.0, metadata=bounds(ge=0))


Context = SensorModel | None

#: role registries: config kind -> the role object, built from the tracker's config and the
#: sensor model (what JPDA assumes of the sensors; None: not known)
FILTERS: dict[str, Callable[[TrackerConfig, Context], Filter]] = {
    "cv": lambda cfg, sensor: KalmanFilter(LinearMotionModel(1, cfg.model.q)),
    "ca": lambda cfg, sensor: KalmanFilter(LinearMotionModel(2, cfg.model.q)),
    "ct": lambda cfg, sensor: KalmanFilter(CoordinatedTurnModel(
        cfg.model.q, cfg.model.turn_q_rad2ps3, cfg.model.initial_turn_rate_sigma_radps)),
    "imm": lambda cfg, sensor: ImmFilter(cfg.model),
}
ASSOCIATORS: dict[str, Callable[[TrackerConfig, Context], Associator]] = {
    "gnn": lambda cfg, sensor: GnnAssociator(cfg.association),
    "jpda": lambda cfg, sensor: JpdaAssociator(cfg.association, sensor, cfg.gate_probability),
}
INITIATORS: dict[str, Callable[[TrackerConfig, Context], Initiator]] = {
    "m_of_n": lambda cfg, sensor: MOfNInitiator(cfg.initiator),
}
DELETERS: dict[str, Callable[[TrackerConfig, Context], Deleter]] = {
    "misses_or_sigma": lambda cfg, sensor: MissesOrSigmaDeleter(cfg.deleter, cfg.gate_probability),
}


def build_role(registry: dict[str, Callable], role: str, cfg: TrackerConfig, sensor: Context):
    """The `role` object `cfg` names; an unknown kind is an error naming the choices."""
    kind = getattr(cfg, role).kind
    if kind not in registry:
        raise ValueError(f"tracking.{role}.kind: unknown {kind!r}, choose one of {sorted(registry)}")
    return registry[kind](cfg, sensor)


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
    def __init__(self, cfg: TrackerConfig = TrackerConfig(), sensor: SensorModel | None = None) -> None:
        self.cfg = cfg
        self.filter: Filter = build_role(FILTERS, "model", cfg, sensor)
        self.associator: Associator = build_role(ASSOCIATORS, "association", cfg, sensor)
        self.initiator: Initiator = build_role(INITIATORS, "initiator", cfg, sensor)
        self.deleter: Deleter = build_role(DELETERS, "deleter", cfg, sensor)
        self.tracks = TrackTable(self.filter.dim, self.filter.extra)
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
        tr = self.tracks
        if self.time_us is not None and time_us < self.time_us:
            self.counters.out_of_sequence += len(batches)
            return
        dt = 0.0 if self.time_us is None else (time_us - self.time_us) / 1e6
        self.time_us = time_us
        self.filter.predict(tr, dt)
        self.counters.scans += 1
        scan = Scan.of(batches)
        self.counters.detections += len(scan)
        predicted = tr.x[:, :2].copy()
        hit, used = self.associator.associate(tr, self.filter, scan, self.threshold)
        self.counters.associated += int(np.count_nonzero(used))
        seen = (_covered(predicted, scan) | hit).nonzero()[0]  # the method: a fifth of np.flatnonzero's cost
        tr.record(seen, hit[seen], self.initiator.window)
        self._confirm(time_us)
        self._delete()
        self._merge_duplicates()
        self.counters.tracks_started += self.initiator.initiate(tr, self.filter, scan, ~used, self.threshold, time_us)

    def _confirm(self, now_us: int) -> None:
        tr = self.tracks
        new = self.initiator.confirmed(tr)
        count = np.count_nonzero(new)  # ndarray.any() costs 7x this on a few tracks
        if count:
            tr.confirmed |= new
            tr.confirmed_us[new] = now_us
            self.counters.tracks_confirmed += count

    def _delete(self) -> None:
        tr = self.tracks
        if not len(tr):
            return
        dead = self.deleter.deleted(tr) | self.initiator.abandoned(tr)
        count = np.count_nonzero(dead)
        if count:
            self.counters.tracks_deleted += count
            tr.keep(~dead)

    def _merge_duplicates(self) -> None:
        drop = self.deleter.duplicates(self.tracks)
        count = np.count_nonzero(drop)
        if count:
            self.counters.tracks_deleted += count
            self.tracks.keep(~drop)

    # ------------------------------------------------------------ output

    def confirmed(self, now_us: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, x, P) of confirmed tracks, predicted to `now_us` if given."""
        tr = self.tracks
        sel = tr.confirmed
        dt = 0.0
        if now_us is not None and self.time_us is not None and now_us > self.time_us:
            dt = (now_us - self.time_us) / 1e6
        x, P = self.filter.predicted(tr, sel, dt)
        return tr.ids[sel], x, P


def _covered(pos: np.ndarray, scan: Scan) -> np.ndarray:
    """Tracks within some batch's sensed disc; a batch without a stated radius covers all."""
    if len(pos) * len(scan.radius_m) <= COMPILED_PAIRS:
        return _covered_by_every_boat(pos, scan.boat_ne_m, scan.radius_m)
    if np.count_nonzero(np.isnan(scan.radius_m)):
        return np.ones(len(pos), dtype=bool)
    covered = np.zeros(len(pos), dtype=bool)
    covered[ball_pairs(scan.boat_ne_m, pos, scan.radius_m, row_major=False)[1]] = True  # of (boat, track) pairs
    return covered


@kernel
def _covered_by_every_boat(pos, boat_ne_m, radius_m):
    """`_covered` by trying every (track, boat) pair, the squares summed as `ball_pairs` sums them."""
    covered = np.zeros(len(pos), np.bool_)
    if np.isnan(radius_m).any():
        covered[:] = True
        return covered
    for i in range(len(pos)):
        for b in range(len(boat_ne_m)):
            d0, d1 = boat_ne_m[b, 0] - pos[i, 0], boat_ne_m[b, 1] - pos[i, 1]
            if d0 * d0 + d1 * d1 <= radius_m[b] * radius_m[b]:
                covered[i] = True
                break
    return covered
