"""The replay model behind report.html, mission.gif and the live view: 2-sigma ellipses,
frames grouped and thinned, boats' triangles along their heading, the GIF, bad tables."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from PIL import Image

from bridge.area import AreaConfig
from usv_swarm.mission_gif import GIF_FRAMES, draw_mission_gif, gif_frames, hull_vertices
from usv_swarm.recorder import ASSIGNMENTS_CSV, TRACKS_CSV, TRUTH_CSV
from usv_swarm.replay import build_replay, columns, ellipse_axes

finite = st.floats(-50, 50, allow_nan=False)


@settings(deadline=None)  # a shared, loaded machine: timing is not what these test
@given(finite, finite, finite, st.floats(0.1, 20), st.floats(0, 2 * math.pi))
@example(0.0, 46.0, 0.0, 0.1, 1.0)  # a thin ellipse (condition number 4e10), once 1e-5 off
def test_an_ellipse_edge_is_two_sigma_away_and_its_width_is_the_major_axis(a, b, c, floor, theta):
    L = np.array([[abs(a) + floor, 0.0], [b, abs(c) + floor]])
    cov_ne = L @ L.T  # any symmetric positive-definite north-east covariance
    width, height, angle = (float(v[0]) for v in ellipse_axes(np.array([cov_ne[0, 0]]), np.array([cov_ne[0, 1]]),
                                                                np.array([cov_ne[1, 1]])))
    assert width >= height > 0
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    edge_xy = rot @ np.array([width / 2 * math.cos(theta), height / 2 * math.sin(theta)])  # x east, y north
    cov_xy = np.array([[cov_ne[1, 1], cov_ne[0, 1]], [cov_ne[0, 1], cov_ne[0, 0]]])
    assert edge_xy @ np.linalg.solve(cov_xy, edge_xy) == pytest.approx(4.0, rel=1e-6)


def _tables(iterations: int, boats: int, targets: int, tracks_per_frame: list[int]):
    truth, tracks, assign = [], [], []
    for k in range(iterations):
        t = round(0.02 + k, 6)
        for s in range(1, boats + 1):
            truth.append([t, "boat", s, 10.0 * k + s, -s, 0.0, 0.0, (30.0 * k + s) % 360])
            assign.append([t, s, 100.0 + k, 200.0 + s] if (k + s) % 2 else [t, s, math.nan, math.nan])
        for j in range(targets):
            truth.append([t, "target", j, -10.0 * k - j, j, 0.0, 0.0, math.nan])
        for n in range(tracks_per_frame[k % len(tracks_per_frame)]):
            tracks.append([t, "central", n, k + 0.5, n, 0.0, 0.0, 4.0, 0.0, 1.0])
    return columns(TRUTH_CSV, truth), columns(TRACKS_CSV, tracks), columns(ASSIGNMENTS_CSV, assign)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 40), st.integers(1, 6), st.integers(0, 4), st.lists(st.integers(0, 5), min_size=1, max_size=5),
       st.integers(20, 400))
def test_frames_hold_their_iterations_rows_and_long_runs_keep_every_nth(iterations, boats, targets, per_frame,
                                                                        max_rows):
    truth, tracks, assign = _tables(iterations, boats, targets, per_frame)
    replay = build_replay(truth, tracks, assign, {s: 5.0 + s for s in range(1, boats + 1)}, max_rows=max_rows)
    total = len(truth["time_s"]) + len(tracks["time_s"])
    stride = max(1, math.ceil(total / max_rows))
    assert replay.stride == stride and replay.frames == len(range(0, iterations, stride))
    for f in range(replay.frames):
        k = f * stride
        assert replay.time_s[f] == round(0.02 + k, 6)
        b, t, tr = replay.boats.frame(f), replay.targets.frame(f), replay.tracks.frame(f)
        assert b["sysid"].tolist() == list(range(1, boats + 1))
        assert np.allclose(b["north_m"], 10.0 * k + b["sysid"]) and np.allclose(b["radius_m"], 5.0 + b["sysid"])
        assert np.allclose(-np.degrees(b["angle_rad"]), (30.0 * k + b["sysid"]) % 360, atol=1e-4)
        heads = (k + b["sysid"]) % 2 == 1
        assert np.allclose(b["target_east_m"][heads], 200.0 + b["sysid"][heads])
        assert np.isnan(b["target_east_m"][~heads]).all()
        assert t["id"].tolist() == list(range(targets)) and np.allclose(t["north_m"], -10.0 * k - t["id"])
        assert len(tr["track"]) == per_frame[k % len(per_frame)]
        assert np.allclose(tr["width_m"], 8.0) and np.allclose(tr["height_m"], 4.0)  # 2 sigma of var 4 and 1
        assert np.allclose(tr["angle_rad"], math.pi / 2)  # the larger variance is north's


@settings(deadline=None)
@given(st.floats(0, 2 * math.pi), st.floats(-100, 100), st.floats(-100, 100))
def test_a_boats_triangle_points_along_its_heading(heading, east, north):
    tri = hull_vertices(np.array([east]), np.array([north]), np.array([heading]), 2.0)[0]
    bow = tri[0] - np.array([east, north])
    assert np.allclose(bow, 2.4 * np.array([math.sin(heading), math.cos(heading)]))
    stern_mid = (tri[1] + tri[2]) / 2 - np.array([east, north])
    assert np.allclose(stern_mid, -1.4 * np.array([math.sin(heading), math.cos(heading)]))


def test_gif_frames_are_bounded_and_spread_end_to_end():
    assert gif_frames(0).tolist() == [] and gif_frames(5).tolist() == [0, 1, 2, 3, 4]
    picks = gif_frames(600)
    assert len(picks) == GIF_FRAMES and picks[0] == 0 and picks[-1] == 599 and np.all(np.diff(picks) > 0)


def test_the_gif_animates_a_bounded_number_of_frames(tmp_path):
    truth, tracks, assign = _tables(90, 3, 2, [1, 2])
    replay = build_replay(truth, tracks, assign, {1: 20.0, 2: 30.0, 3: 40.0})
    area = AreaConfig(-1000, 1000, -1000, 1000)
    path = draw_mission_gif(replay, area, tmp_path / "figures" / "m.gif")
    with Image.open(path) as gif:
        assert gif.n_frames == GIF_FRAMES
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(GIF_FRAMES - 1)
        last = np.asarray(gif.convert("RGB"))
    assert (first != last).any()  # the boats moved north between them
    assert not list(tmp_path.rglob(".*tmp*"))


def test_tables_from_an_older_run_or_of_unknown_boats_are_refused_by_name():
    truth, tracks, assign = _tables(3, 2, 1, [1])
    old = {k: v for k, v in truth.items() if k != "heading_deg"}
    with pytest.raises(ValueError, match=r"runs/x: truth.csv: no heading_deg column"):
        build_replay(old, tracks, assign, {1: 1.0, 2: 1.0}, source="runs/x")
    with pytest.raises(ValueError, match=r"tracks.csv: no p_nn, p_ne, p_ee column"):
        build_replay(truth, {k: v for k, v in tracks.items() if not k.startswith("p_")}, assign, {1: 1.0, 2: 1.0})
    with pytest.raises(ValueError, match=r"truth.csv has boats \[2\] that summary.json does not list"):
        build_replay(truth, tracks, assign, {1: 1.0})


def test_a_per_boat_sized_run_is_thinned_to_a_page_under_5_mb():
    from usv_swarm.replay import MAX_ROWS, metric_series
    from usv_swarm.report import PageInfo, build_page

    truth, tracks, assign = _tables(600, 20, 20, [400])  # 20 boats' pictures of 20 tracks each
    replay = build_replay(truth, tracks, assign, {s: 40.0 for s in range(1, 21)})
    kept = sum(len(layer.data["north_m"]) for layer in (replay.boats, replay.targets, replay.tracks))
    assert replay.stride == 5 and kept <= MAX_ROWS
    ts = {k: np.linspace(0, 1, 600) for k in ("time_s", "coverage", "gospa_m", "mean_distance_m", "mean_speed_mps",
                                              "inertia", "messages_received", "messages_lost")}
    page = build_page(replay, metric_series(ts), PageInfo("t", AreaConfig(), tuple(range(1, 21)), ("dataplane",)), "")
    assert len(page.encode()) < 5e6
