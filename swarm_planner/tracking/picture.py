"""Target pictures the planner reads: the tracker fed from the data plane, centrally or on
each boat (with its neighbours' shared tracks fused in).

- `CentralPicture`: one tracker fed with every boat's detection batches.
- `BoatPicture`: the boat's own tracker on its own detections; it shares its confirmed tracks
  on `usv/<fleet>/<sysid>/tracks` at `share_rate_hz` and fuses the latest batch from each
  neighbour (predicted to now) by covariance intersection. Neighbours' tracks are never fed
  back into the own tracker, so nothing is counted twice.

Both are `TargetSource`s: `estimates(now_us)` gives the confirmed targets' positions (M, 2)
predicted to now, in track-id order.

Whatever the tracker's motion model, boats share and fuse the block every model's state
starts with, [n, e, vn, ve]: a neighbour's tracks are predicted to now by constant velocity
(the filter's acceleration density) and fused by covariance intersection on that block.
"""

from __future__ import annotations

import numpy as np

from bridge.dataplane import DataPlane
from bridge.payload import TrackBatch
from swarm_planner.heard import Heard
from swarm_planner.tracking.fusion import fuse_many
from swarm_planner.tracking.kalman import predict
from swarm_planner.tracking.measurement import SensorModel
from swarm_planner.tracking.models import LinearMotionModel
from swarm_planner.tracking.tracker import MultiTargetTracker, TrackerConfig


class CentralPicture:
    def __init__(self, plane: DataPlane, cfg: TrackerConfig, sensor: SensorModel | None = None) -> None:
        self.tracker = MultiTargetTracker(cfg, sensor)
        self._sensor = sensor
        self._sub = plane.subscribe("detections")

    def restart(self) -> None:
        """Forget every track, as a restarted process would (the subscription stays)."""
        self.tracker = MultiTargetTracker(self.tracker.cfg, self._sensor)

    def subscriptions(self) -> list:
        return [self._sub]

    def step(self, now_us: int) -> None:
        for batch in self._sub.poll():
            self.tracker.add(batch)
        self.tracker.step(now_us)

    def tracks(self, now_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, x, P) of the confirmed tracks at `now_us`."""
        return self.tracker.confirmed(now_us)

    def estimates(self, now_us: int, viewer_sysid: int | None = None) -> np.ndarray:
        return self.tracks(now_us)[1][:, :2]


class BoatPicture:
    def __init__(self, plane: DataPlane, sysid: int, cfg: TrackerConfig, share_rate_hz: float,
                 neighbour_timeout_s: float, sensor: SensorModel | None = None) -> None:
        self.sysid = sysid
        self.tracker = MultiTargetTracker(cfg, sensor)
        self._sensor = sensor
        self.shared_model = LinearMotionModel(1, self.tracker.filter.q)
        self._own = plane.subscribe("detections", sysid)
        self._theirs = plane.subscribe("tracks")
        self.tracks_pub = plane.publisher("tracks", sysid)
        self.share_period_us = int(round(1e6 / share_rate_hz))
        self.timeout_us = int(neighbour_timeout_s * 1e6)
        self._next_share_us = 0
        self.neighbours: Heard[TrackBatch] = Heard(self.timeout_us)
        self._fused: tuple[int, np.ndarray, np.ndarray] | None = None  # (now_us, x, P) since the last step

    def subscriptions(self) -> list:
        return [self._own, self._theirs]

    def restart(self) -> None:
        """Forget every track and every neighbour's picture, as a restarted process would
        (subscriptions and publisher stay, so sequence numbers go on)."""
        self.tracker = MultiTargetTracker(self.tracker.cfg, self._sensor)
        self.neighbours = Heard(self.timeout_us)
        self._next_share_us = 0
        self._fused = None

    def step(self, now_us: int) -> None:
        self._fused = None
        for batch in self._own.poll():
            self.tracker.add(batch)
        self.tracker.step(now_us)
        for tb in self._theirs.poll(before_us=now_us):  # earlier ticks only, as for neighbour state
            if tb.sysid != self.sysid:
                self.neighbours.hear(tb.sysid, tb, now_us)
        self.neighbours.forget_old(now_us)
        if now_us >= self._next_share_us:
            self._next_share_us = now_us + self.share_period_us
            ids, x, P = self.tracker.confirmed(now_us)
            self.tracks_pub.put(TrackBatch(self.sysid, now_us, ids.astype(np.uint32), x[:, :4], P[:, :4, :4]))

    def quiet_until_us(self, now_us: int) -> int:
        """The earliest sim time after `now_us` at which this picture publishes (its next
        share of confirmed tracks)."""
        return max(now_us + 1, self._next_share_us)

    def tracks(self, now_us: int) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) of the fused picture at `now_us`, [n, e, vn, ve], read-only. Fused once per
        step and time: the planner's targets and the scoring of one tick ask for the same."""
        if not self.fused_at(now_us):
            fuse_together([self], now_us)
        return self._fused[1], self._fused[2]

    def fused_at(self, now_us: int) -> bool:
        return self._fused is not None and self._fused[0] == now_us

    def _fusion_input(self, now_us: int, predicted: dict) -> tuple[np.ndarray, np.ndarray,
                                                                   list[tuple[np.ndarray, np.ndarray]]]:
        """Own confirmed tracks at `now_us` and the neighbours' predicted to it, by sysid.
        `predicted` keeps the predictions of one fusion batch: a neighbour's batch that
        several pictures hold (one decoded sample, `bridge.dataplane.SharedDecoder`) is
        predicted once."""
        _, x, P = self.tracker.confirmed(now_us)
        others = []
        for tb, _ in sorted(self.neighbours.values(), key=lambda e: e[0].sysid):
            key = (id(tb), self.shared_model.q)
            if key not in predicted:
                dt = (now_us - tb.time_us) / 1e6
                predicted[key] = predict(self.shared_model, tb.x, tb.cov, dt) if dt > 0 else (tb.x, tb.cov)
            others.append(predicted[key])
        return x[:, :4], P[:, :4, :4], others

    def _keep(self, now_us: int, x: np.ndarray, P: np.ndarray) -> None:
        x.flags.writeable = P.flags.writeable = False
        self._fused = (now_us, x, P)

    def estimates(self, now_us: int, viewer_sysid: int | None = None) -> np.ndarray:
        return self.tracks(now_us)[0][:, :2]


def fuse_together(pictures: list[BoatPicture], now_us: int) -> None:
    """Fuse the pictures not yet fused at `now_us` in one batch (`fuse_many`: the same
    results as one at a time). The mission scores every boat's picture at the same tick."""
    by_gate: dict[float, list[BoatPicture]] = {}
    for p in pictures:
        if not p.fused_at(now_us):
            by_gate.setdefault(p.tracker.threshold, []).append(p)
    predicted: dict = {}  # the batches are alive throughout, so their ids stay theirs
    for threshold, todo in by_gate.items():
        for p, (x, P) in zip(todo, fuse_many([p._fusion_input(now_us, predicted) for p in todo], threshold)):
            p._keep(now_us, x, P)
