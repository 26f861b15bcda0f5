"""A run's replay: its recorded planner iterations as frames, each holding the boats (position,
heading, sensing radius and the target estimate each one heads for), the true targets and the
confirmed tracks with their 2-sigma ellipses. One model for report.html, figures/mission.gif
and the live view; built from the run's tables (the CSV files, or the recorders' rows as the
run goes).

Layers are flat columns grouped by frame: frame f's rows are `start[f]:start[f + 1]`, so a
viewer shows a frame by slicing, and a live view appends frames by streaming columns.
Positions are metres in the fleet's north-east frame; angles are for a plot whose x axis is
east and y axis north (radians, counter-clockwise from east for ellipses; for the boats'
markers, whose zero points north, minus the heading).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ELLIPSE_SIGMA = 2.0  # a track's ellipse: points at Mahalanobis distance 2 (86 % of the mass in 2-D)
MAX_ROWS = 60_000  # rows kept over every layer (report size); longer runs keep every n-th frame
PICTURE_CENTRAL = 0  # tracks' `picture` code: 0 the central picture, else the sysid of a boat's own

BOAT_COLUMNS = ("sysid", "north_m", "east_m", "angle_rad", "radius_m", "target_north_m", "target_east_m")
TARGET_COLUMNS = ("id", "north_m", "east_m")
TRACK_COLUMNS = ("picture", "track", "north_m", "east_m", "width_m", "height_m", "angle_rad")


def columns(header: list[str], rows: list[list]) -> dict[str, np.ndarray]:
    """Rows under `header` as columns: numbers as float arrays, anything else as strings."""
    cols = {}
    for i, name in enumerate(header):
        vals = [r[i] for r in rows]
        try:
            cols[name] = np.array(vals, dtype=float)
        except ValueError:
            cols[name] = np.array(vals, dtype=str)
    return cols


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV file of the run directory as `columns`."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty (no header)")
    return columns(rows[0], rows[1:])


def ellipse_axes(p_nn: np.ndarray, p_ne: np.ndarray, p_ee: np.ndarray,
                 sigma: float = ELLIPSE_SIGMA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full axes (m) and angle of the `sigma` ellipse of north-east position covariances, in a
    plot with x east and y north. With C = [[p_ee, p_ne], [p_ne, p_nn]] in (x, y), the
    eigenvalues are l+- = (p_ee + p_nn)/2 +- sqrt(((p_ee - p_nn)/2)^2 + p_ne^2); the width
    2 sigma sqrt(l+) lies along the major axis at angle 0.5 atan2(2 p_ne, p_ee - p_nn) from
    east (counter-clockwise), the height 2 sigma sqrt(l-) across it. l- is taken as
    det(C) / l+: for a thin ellipse mid - half cancels (at a condition number of 4e10 it put
    the edge 1e-5 off its 2 sigma)."""
    mid = (p_ee + p_nn) / 2.0
    half = np.hypot((p_ee - p_nn) / 2.0, p_ne)
    major = np.maximum(mid + half, 0.0)
    minor = np.divide(p_ee * p_nn - p_ne * p_ne, major, out=np.zeros(np.shape(major)), where=major > 0)
    width = 2.0 * sigma * np.sqrt(major)
    height = 2.0 * sigma * np.sqrt(np.clip(minor, 0.0, major))  # a circle's may round above
    return width, height, 0.5 * np.arctan2(2.0 * p_ne, p_ee - p_nn)


@dataclass
class Layer:
    """Rows of one kind grouped by frame: frame f's rows are `start[f]:start[f + 1]`."""

    data: dict[str, np.ndarray]
    start: np.ndarray  # (F + 1,) int

    def frame(self, f: int) -> dict[str, np.ndarray]:
        return {k: v[self.start[f]:self.start[f + 1]] for k, v in self.data.items()}


@dataclass
class Replay:
    time_s: np.ndarray  # (F,) sim time of each frame
    boats: Layer  # BOAT_COLUMNS
    targets: Layer  # TARGET_COLUMNS
    tracks: Layer  # TRACK_COLUMNS
    stride: int  # every stride-th recorded iteration is a frame

    @classmethod
    def empty(cls) -> Replay:
        """No frames (the live page before the run's first iteration)."""
        def layer(names, ints):
            return Layer({k: np.zeros(0, np.int32 if k in ints else np.float32) for k in names}, np.zeros(1, np.int64))
        return cls(np.zeros(0), layer(BOAT_COLUMNS, ("sysid",)), layer(TARGET_COLUMNS, ("id",)),
                   layer(TRACK_COLUMNS, ("picture", "track")), 1)

    @property
    def frames(self) -> int:
        return len(self.time_s)

    @property
    def pictures(self) -> list[int]:
        """The picture codes present (PICTURE_CENTRAL, or boats' sysids), sorted."""
        return sorted({int(p) for p in self.tracks.data["picture"]})


def _need(cols: dict[str, np.ndarray], names, what: str) -> None:
    missing = [n for n in names if n not in cols]
    if missing:
        raise ValueError(f"{what}: no {', '.join(missing)} column (written by an older usv-swarm? run it again)")


def _layer(frame_of_row: np.ndarray, data: dict[str, np.ndarray], frames: int) -> Layer:
    keep = frame_of_row >= 0
    order = np.argsort(frame_of_row[keep], kind="stable")
    start = np.zeros(frames + 1, dtype=np.int64)
    start[1:] = np.cumsum(np.bincount(frame_of_row[keep], minlength=frames))
    return Layer({k: v[keep][order] for k, v in data.items()}, start)


def _frame_index(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each time's frame in `times` (sorted), -1 where it is none of them."""
    if not len(times):
        return np.full(len(t), -1, dtype=np.int64)
    i = np.clip(np.searchsorted(times, t), 0, len(times) - 1)
    return np.where(times[i] == t, i, -1)


def build_replay(truth: dict[str, np.ndarray], tracks: dict[str, np.ndarray], assignments: dict[str, np.ndarray],
                 radius_m: dict[int, float], max_rows: int | None = MAX_ROWS, source: str = "run") -> Replay:
    """The replay of tables as `columns` gives them (truth.csv, tracks.csv, assignments.csv);
    `radius_m` is each boat's sensing radius by sysid. Frames are truth's times; with more
    rows than `max_rows` (None: no limit) only every n-th is kept."""
    _need(truth, ("time_s", "kind", "id", "north_m", "east_m", "heading_deg"), f"{source}: truth.csv")
    _need(tracks, ("time_s", "picture", "track", "north_m", "east_m", "p_nn", "p_ne", "p_ee"), f"{source}: tracks.csv")
    _need(assignments, ("time_s", "boat", "target_north_m", "target_east_m"), f"{source}: assignments.csv")
    recorded = np.unique(truth["time_s"])
    rows = len(truth["time_s"]) + len(tracks["time_s"])
    stride = 1 if max_rows is None or rows <= max_rows else math.ceil(rows / max_rows)
    times = recorded[::stride]
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731  (enough for centimetres at 100 km)
    i32 = lambda a: np.asarray(a, dtype=np.int32)  # noqa: E731

    is_boat, is_target = truth["kind"] == "boat", truth["kind"] == "target"
    frame = _frame_index(times, truth["time_s"])
    sysid = truth["id"].astype(np.int64)
    unknown = sorted(set(sysid[is_boat].tolist()) - set(radius_m))
    if unknown:
        raise ValueError(f"{source}: truth.csv has boats {unknown} that summary.json does not list")
    target_ne = _assigned(times, frame[is_boat], sysid[is_boat], assignments)
    boats = _layer(frame[is_boat], {
        "sysid": i32(sysid[is_boat]), "north_m": f32(truth["north_m"][is_boat]),
        "east_m": f32(truth["east_m"][is_boat]), "angle_rad": f32(-np.radians(truth["heading_deg"][is_boat])),
        "radius_m": f32([radius_m[s] for s in sysid[is_boat].tolist()]),
        "target_north_m": f32(target_ne[:, 0]), "target_east_m": f32(target_ne[:, 1])}, len(times))
    targets = _layer(frame[is_target], {"id": i32(truth["id"][is_target]), "north_m": f32(truth["north_m"][is_target]),
                                        "east_m": f32(truth["east_m"][is_target])}, len(times))
    width, height, angle = ellipse_axes(tracks["p_nn"], tracks["p_ne"], tracks["p_ee"])
    picture = np.array([PICTURE_CENTRAL if str(p) == "central" else int(float(p)) for p in tracks["picture"]],
                       dtype=np.int32)
    track_layer = _layer(_frame_index(times, tracks["time_s"]), {
        "picture": picture, "track": i32(tracks["track"]), "north_m": f32(tracks["north_m"]),
        "east_m": f32(tracks["east_m"]), "width_m": f32(width), "height_m": f32(height), "angle_rad": f32(angle)},
        len(times))
    return Replay(times, boats, targets, track_layer, stride)


def _assigned(times: np.ndarray, frame: np.ndarray, sysid: np.ndarray, assignments: dict[str, np.ndarray]) -> np.ndarray:
    """(rows, 2) target estimate each boat row heads for at its frame (NaN: searching, or not
    planned at that iteration)."""
    out = np.full((len(frame), 2), np.nan)
    af = _frame_index(times, assignments["time_s"])
    index = {(int(f), int(s)): i for i, (f, s) in enumerate(zip(af.tolist(), assignments["boat"].tolist())) if f >= 0}
    for row, (f, s) in enumerate(zip(frame.tolist(), sysid.tolist())):
        i = index.get((f, s))
        if i is not None:
            out[row] = assignments["target_north_m"][i], assignments["target_east_m"][i]
    return out


def read_replay(run: Path, truth: dict[str, np.ndarray], radius_m: dict[int, float],
                max_rows: int | None = MAX_ROWS) -> Replay:
    """The replay of a run directory whose truth.csv is `truth` (tracks.csv and
    assignments.csv read here)."""
    run = Path(run)
    return build_replay(truth, read_csv(run / "tracks.csv"), read_csv(run / "assignments.csv"), radius_m,
                        max_rows, source=str(run))


SERIES = (("coverage", "coverage", "share of the area"), ("gospa_m", "GOSPA", "m"),
          ("mean_distance_m", "mean distance to targets", "m"), ("mean_speed_mps", "mean speed", "m/s"),
          ("inertia", "inertia weight w", ""))


def metric_series(ts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The report's metric plots from timeseries columns: `time_s`, the `SERIES` columns and
    the delivery so far (delivered / sent from the start, NaN before anything was sent): the
    data plane's (`delivery_dataplane`: received / (received + lost) samples) and each
    emulated link class's (`delivery_<class>`)."""
    out = {"time_s": ts["time_s"], **{k: ts[k] for k, _, _ in SERIES}}
    with np.errstate(invalid="ignore", divide="ignore"):
        rx, lost = ts["messages_received"], ts["messages_lost"]
        out["delivery_dataplane"] = np.where(rx + lost > 0, rx / (rx + lost), np.nan)
        for name in ts:
            if name.startswith("link_") and name.endswith("_sent"):
                cls = name[len("link_"):-len("_sent")]
                sent, got = np.cumsum(ts[name]), np.cumsum(ts[f"link_{cls}_delivered"])
                out[f"delivery_{cls}"] = np.where(sent > 0, got / sent, np.nan)
    return out
