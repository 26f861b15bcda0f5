"""What a mission run writes: one row per planner iteration, tracks, truth and the summary.

Rows accumulate in memory (a 600 s mission at 1 Hz is 600 rows) and every file is written
atomically at the end (`bridge.recording`), also when the run is interrupted.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bridge.area import AreaConfig
from bridge.recording import write_csv, write_json
from swarm_planner.mission_metrics import (
    Adaptability,
    CoverageGrid,
    exploitation,
    exploration_m,
    nearest_target_distance,
)
from swarm_planner.tracking.metrics import Gospa

TIMESERIES = ["time_s", "iteration", "inertia", "mean_speed_mps", "mean_distance_m", "coverage",
              "gospa_m", "gospa_localisation", "gospa_missed", "gospa_false", "exploration_m",
              "exploitation", "messages_sent", "messages_received", "messages_lost"]


class RunRecorder:
    def __init__(self, area: AreaConfig, sysids: list[int], radius_m: np.ndarray) -> None:
        self.sysids = list(sysids)
        self.radius_m = np.asarray(radius_m, dtype=float)
        self.coverage = CoverageGrid(area, max(1.0, float(self.radius_m.min()) / 4))
        self.adapt = Adaptability()
        self.rows: list[list] = []
        self.track_rows: list[list] = []
        self.truth_rows: list[list] = []

    def iteration(self, t_s: float, iteration: int, inertia: float, boats_ne: np.ndarray, boats_vel: np.ndarray,
                  target_ids: np.ndarray, targets_ne: np.ndarray, targets_vel: np.ndarray, turned: np.ndarray,
                  tracks: list[tuple[str, np.ndarray, np.ndarray]], score: Gospa | None,
                  messages: tuple[int, int, int]) -> None:
        self.coverage.mark(boats_ne, self.radius_m)
        self.adapt.update(t_s, turned, boats_ne, targets_ne)
        dist = nearest_target_distance(boats_ne, targets_ne)
        g = score
        self.rows.append([
            round(t_s, 6), iteration, inertia, float(np.linalg.norm(boats_vel, axis=1).mean()),
            float(dist.mean()) if len(targets_ne) else math.nan, self.coverage.coverage,
            g.distance if g else math.nan, g.localisation if g else math.nan, g.missed if g else 0,
            g.false if g else 0, exploration_m(boats_ne), exploitation(boats_ne, self.radius_m, targets_ne),
            *messages])
        for label, ids, x in tracks:
            for k, row in zip(ids.tolist(), x):
                self.track_rows.append([round(t_s, 6), label, k, *map(float, row[:4])])
        for s, p, v in zip(self.sysids, boats_ne, boats_vel):
            self.truth_rows.append([round(t_s, 6), "boat", s, float(p[0]), float(p[1]), float(v[0]), float(v[1])])
        for j, p, v in zip(target_ids.tolist(), targets_ne, targets_vel):
            self.truth_rows.append([round(t_s, 6), "target", j, float(p[0]), float(p[1]), float(v[0]), float(v[1])])

    def column(self, name: str) -> np.ndarray:
        i = TIMESERIES.index(name)
        return np.array([r[i] for r in self.rows], dtype=float)

    def metrics(self) -> dict:
        if not self.rows:
            return {}
        dist = self.column("mean_distance_m")
        return {
            "coverage_final": float(self.coverage.coverage),
            "mean_distance_m": _nanmean(dist),
            "mean_distance_first_quarter_m": _nanmean(dist[: max(1, len(dist) // 4)]),
            "mean_distance_last_quarter_m": _nanmean(dist[-max(1, len(dist) // 4):]),
            "gospa_mean_m": _nanmean(self.column("gospa_m")),
            "average_velocity_mps": _nanmean(self.column("mean_speed_mps")),
            "exploration_mean_m": _nanmean(self.column("exploration_m")),
            "exploitation_mean": _nanmean(self.column("exploitation")),
            "adaptability_s": self.adapt.mean_s,
            "direction_changes": len(self.adapt.recoveries),
        }

    def write(self, out: Path, summary: dict) -> None:
        write_csv(out / "timeseries.csv", TIMESERIES, self.rows)
        write_csv(out / "tracks.csv", ["time_s", "picture", "track", "north_m", "east_m", "vn_mps", "ve_mps"],
                  self.track_rows)
        write_csv(out / "truth.csv", ["time_s", "kind", "id", "north_m", "east_m", "vn_mps", "ve_mps"], self.truth_rows)
        write_json(out / "summary.json", summary)


def _nanmean(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan
