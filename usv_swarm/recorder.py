"""What a mission run writes: one row per planner iteration, tracks, truth and the summary.

Rows accumulate in memory (a 600 s mission at 1 Hz is 600 rows) and every file is written
atomically at the end (`bridge.recording`), also when the run is interrupted.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bridge.area import AreaConfig
from bridge.link_accounting import merge_link_columns
from bridge.recording import write_csv, write_json
from swarm_planner.tracking.metrics import Gospa
from usv_swarm.mission_metrics import (
    Adaptability,
    CoverageGrid,
    exploitation,
    exploration_m,
    nearest_target_distance,
)

TIMESERIES = ["time_s", "iteration", "inertia", "mean_speed_mps", "mean_distance_m", "coverage",
              "gospa_m", "gospa_localisation", "gospa_missed", "gospa_false", "exploration_m",
              "exploitation", "messages_sent", "messages_received", "messages_lost"]


TRUTH_CSV = ["time_s", "kind", "id", "north_m", "east_m", "vn_mps", "ve_mps", "heading_deg"]
# p_nn, p_ne, p_ee: the track's position covariance (m^2), north-east
TRACKS_CSV = ["time_s", "picture", "track", "north_m", "east_m", "vn_mps", "ve_mps", "p_nn", "p_ne", "p_ee"]
ASSIGNMENTS_CSV = ["time_s", "boat", "target_north_m", "target_east_m"]

TRUTH_COLUMNS = ("mean_speed_mps", "mean_distance_m", "coverage", "exploration_m", "exploitation")


class TruthRecorder:
    """The boats' side of each iteration: what the truth says (coverage, distances, spread,
    speed, adaptability) and truth.csv."""

    def __init__(self, area: AreaConfig, sysids: list[int], radius_m: np.ndarray) -> None:
        self.sysids = list(sysids)
        self.radius_m = np.asarray(radius_m, dtype=float)
        self.coverage = CoverageGrid(area, max(1.0, float(self.radius_m.min()) / 4))
        self.adapt = Adaptability()
        self.rows: list[dict] = []
        self.truth_rows: list[list] = []

    def iteration(self, t_s: float, boats_ne: np.ndarray, boats_vel: np.ndarray, target_ids: np.ndarray,
                  targets_ne: np.ndarray, targets_vel: np.ndarray, turned: np.ndarray,
                  boats_yaw_rad: np.ndarray) -> None:
        """`boats_yaw_rad`: the boats' headings (rad from north, clockwise), truth.csv's
        `heading_deg` (NaN for targets)."""
        self.coverage.mark(boats_ne, self.radius_m)
        self.adapt.update(t_s, turned, boats_ne, targets_ne)
        dist = nearest_target_distance(boats_ne, targets_ne)
        self.rows.append({
            "time_s": round(t_s, 6), "iteration": len(self.rows),
            "mean_speed_mps": float(np.linalg.norm(boats_vel, axis=1).mean()),
            "mean_distance_m": float(dist.mean()) if len(targets_ne) else math.nan,
            "coverage": self.coverage.coverage, "exploration_m": exploration_m(boats_ne),
            "exploitation": exploitation(boats_ne, self.radius_m, targets_ne)})
        heading_deg = (np.degrees(boats_yaw_rad) % 360.0).tolist()
        for s, p, v, h in zip(self.sysids, boats_ne, boats_vel, heading_deg):
            self.truth_rows.append([round(t_s, 6), "boat", s, float(p[0]), float(p[1]), float(v[0]), float(v[1]), h])
        for j, p, v in zip(target_ids.tolist(), targets_ne, targets_vel):
            self.truth_rows.append([round(t_s, 6), "target", j, float(p[0]), float(p[1]), float(v[0]), float(v[1]),
                                    math.nan])

    def metrics(self) -> dict:
        if not self.rows:
            return {}
        col = lambda k: np.array([r[k] for r in self.rows], dtype=float)  # noqa: E731
        dist = col("mean_distance_m")
        q = max(1, len(dist) // 4)
        return {
            "coverage_final": float(self.coverage.coverage),
            "mean_distance_m": _nanmean(dist),
            "mean_distance_first_quarter_m": _nanmean(dist[:q]),
            "mean_distance_last_quarter_m": _nanmean(dist[-q:]),
            "average_velocity_mps": _nanmean(col("mean_speed_mps")),
            "exploration_mean_m": _nanmean(col("exploration_m")),
            "exploitation_mean": _nanmean(col("exploitation")),
            "adaptability_s": self.adapt.mean_s,
            "direction_changes": len(self.adapt.recoveries),
        }


class PlannerRecorder:
    """The planner's side of each iteration: inertia, tracking score, messages, tracks.csv
    (with each track's position covariance) and assignments.csv."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.track_rows: list[list] = []
        self.assignment_rows: list[list] = []

    def iteration(self, t_s: float, inertias: list[float], tracks: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]],
                  scores: list[Gospa], messages: tuple[int, int, int], links: dict | None = None,
                  assignments: list[tuple[int, np.ndarray]] = ()) -> None:
        """`inertias`: each planner's; `tracks`: (picture, ids, x (K, >=4), P (K, >=2, >=2))
        per picture; `scores`: the GOSPA of each picture scored; `links`: the emulated links'
        figures of this iteration (`link_*` columns); `assignments`: (sysid, north-east m of
        the target estimate it heads for, NaN while searching) per planned boat. The row
        keeps the planners' own values too (`_inertias`, `_gospas`), so rows of planner
        processes merge into exactly the row one process of them all records."""
        self.rows.append({**(links or {}), **_planner_means(inertias, scores),
                          "_inertias": list(inertias), "_gospas": [(g.distance, g.localisation, g.missed, g.false)
                                                                   for g in scores],
                          "messages_sent": messages[0], "messages_received": messages[1], "messages_lost": messages[2]})
        for label, ids, x, P in tracks:
            for k, row, cov in zip(ids.tolist(), x, P):
                self.track_rows.append([round(t_s, 6), label, k, *map(float, row[:4]),
                                        float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])])
        for sysid, target in assignments:
            self.assignment_rows.append([round(t_s, 6), int(sysid), float(target[0]), float(target[1])])


def mean_gospa(scores: list[Gospa]) -> Gospa | None:
    """The mean of several pictures' GOSPA scores (per-boat mode), field by field."""
    if not scores:
        return None
    if len(scores) == 1:
        return scores[0]
    mean = lambda f: float(np.mean([getattr(g, f) for g in scores]))  # noqa: E731
    return Gospa(mean("distance"), mean("localisation"), mean("missed"), mean("false"), ())


def _planner_means(inertias: list[float], scores: list[Gospa]) -> dict:
    """An iteration's planner columns from every planner's inertia and every picture's GOSPA."""
    g = mean_gospa(scores)
    return {"inertia": float(np.mean(inertias)) if inertias else math.nan,
            "gospa_m": g.distance if g else math.nan, "gospa_localisation": g.localisation if g else math.nan,
            "gospa_missed": g.missed if g else math.nan, "gospa_false": g.false if g else math.nan}


def merge_planner_rows(parts: list[list[dict]]) -> list[dict]:
    """Rows of several planner processes (per-boat deployment, processes in sysid order)
    as one: inertia and GOSPA recomputed from every planner's own values, messages and link
    counts summed, iteration by iteration."""
    if len(parts) == 1:
        return parts[0]
    out = []
    for rows in zip(*parts):
        merged = merge_link_columns(list(rows))
        inertias = [v for r in rows for v in r["_inertias"]]
        gospas = [g for r in rows for g in r["_gospas"]]
        merged.update(_planner_means(inertias, [Gospa(*g, ()) for g in gospas]), _inertias=inertias, _gospas=gospas)
        for k in ("messages_sent", "messages_received", "messages_lost"):
            merged[k] = int(sum(r[k] for r in rows))
        out.append(merged)
    return out


def write_run(out: Path, truth: TruthRecorder, planner_rows: list[dict], track_rows: list[list], summary: dict,
              assignment_rows: list[list]) -> None:
    """timeseries.csv (`TIMESERIES`, then any emulated links' `link_*` columns), tracks.csv,
    truth.csv, assignments.csv and summary.json. An iteration the planner side did not record
    (a run that ended early, a planner process lost) keeps its truth columns, the planner's are
    NaN."""
    head = TIMESERIES + [k for k in (planner_rows[0] if planner_rows else {}) if k.startswith("link_")]
    absent = dict.fromkeys(head, math.nan)
    rows = [[{**absent, **t, **(planner_rows[i] if i < len(planner_rows) else {})}[c] for c in head]
            for i, t in enumerate(truth.rows)]
    write_csv(out / "timeseries.csv", head, rows)
    write_csv(out / "tracks.csv", TRACKS_CSV, track_rows)
    write_csv(out / "truth.csv", TRUTH_CSV, truth.truth_rows)
    write_csv(out / "assignments.csv", ASSIGNMENTS_CSV, assignment_rows)
    write_json(out / "summary.json", summary)


def _nanmean(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan
