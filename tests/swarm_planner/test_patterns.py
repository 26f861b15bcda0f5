"""Search patterns: coverage, spacing, containment, convergence, grouping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.area import AreaConfig
from bridge.rng import RngStreams
from swarm_planner.patterns import (
    Cluster,
    Lawnmower,
    PatternConfig,
    RandomWalk,
    Spiral,
    build_pattern,
    lawnmower_waypoints,
    spiral_point,
    split_groups,
)

AREA = AreaConfig(-100, 100, -150, 150)


def _fly(pattern, ids, x, radius, speed, seconds, dt=0.5):
    """Kinematic boats following a pattern; returns the track (steps, N, 2)."""
    ids = np.asarray(ids)
    x = np.asarray(x, dtype=float).copy()
    track = [x.copy()]
    for k in range(int(seconds / dt)):
        x = x + pattern.velocities(ids, x, np.full(len(ids), radius), np.full(len(ids), speed), k * dt) * dt
        track.append(x.copy())
    return np.array(track)


def test_lawnmower_lanes_are_a_diameter_apart_and_cover_each_strip():
    wps = lawnmower_waypoints(-100, 100, 0, 100, 10.0)
    lanes = sorted(set(np.round(wps[:, 1], 9)))
    assert np.diff(lanes) == pytest.approx([20.0] * 4)  # 5 lanes from 10 to 90 m
    assert wps[:, 0].min() == -100 and wps[:, 0].max() == 100  # lanes run edge to edge
    assert lanes[0] == pytest.approx(10.0) and lanes[-1] == pytest.approx(90.0)
    assert max(np.diff(lanes)) <= 20.0 + 1e-9  # spacing never wider than the sensing diameter
    east = np.linspace(0, 100, 1001)
    assert np.all(np.min(np.abs(east[:, None] - np.array(lanes)[None, :]), axis=1) <= 10.0 + 1e-9)


def test_lawnmower_splits_the_area_among_its_boats_and_sweeps_it():
    ids = [1, 2, 3]
    mower = Lawnmower(AREA, ids, 3)
    strips = [mower.strip(i) for i in ids]
    assert strips == [(-150, -50), (-50, 50), (50, 150)]
    start = np.array([[0.0, -100.0], [0.0, 0.0], [0.0, 100.0]])
    track = _fly(mower, ids, start, radius=10.0, speed=5.0, seconds=400)
    for b, (e0, e1) in enumerate(strips):
        seen_east = track[:, b, 1]
        assert seen_east.min() >= e0 - 1 and seen_east.max() <= e1 + 1
    grid = np.stack(np.meshgrid(np.linspace(-100, 100, 41), np.linspace(-150, 150, 61)), -1).reshape(-1, 2)
    pts = track.reshape(-1, 2)
    covered = np.array([np.min(np.linalg.norm(pts - g, axis=1)) <= 10.0 + 1.0 for g in grid])
    assert covered.mean() > 0.99


def test_spiral_arms_are_one_sensing_diameter_apart():
    c = np.array([5.0, -5.0])
    for th in (2 * math.pi, 7.0, 20.0):
        a, b = spiral_point(c, 30.0, th), spiral_point(c, 30.0, th + 2 * math.pi)
        assert np.linalg.norm(b - c) - np.linalg.norm(a - c) == pytest.approx(30.0)
    track = _fly(Spiral(AREA, 1), [1], [[0.0, 0.0]], radius=15.0, speed=3.0, seconds=300)[:, 0]
    r = np.linalg.norm(track, axis=1)
    assert r.max() > 60 and np.all(np.diff(r[100:]) > -1.0)  # expanding after the first lap


def test_random_walk_stays_inside_the_area():
    rw = RandomWalk(AREA, 5.0, RngStreams(2).stream("rw"), 6)
    start = np.zeros((6, 2))
    track = _fly(rw, list(range(1, 7)), start, radius=10.0, speed=4.0, seconds=600)
    assert np.all(track[..., 0] >= AREA.north_min_m - 1) and np.all(track[..., 0] <= AREA.north_max_m + 1)
    assert np.all(track[..., 1] >= AREA.east_min_m - 1) and np.all(track[..., 1] <= AREA.east_max_m + 1)
    assert np.ptp(track[..., 1]) > 100  # it does wander


def test_cluster_converges_on_its_centre():
    centre = np.array([40.0, -30.0])
    track = _fly(Cluster(centre, 20.0), [1, 2, 3], [[-90.0, 100.0], [0.0, 0.0], [90.0, -140.0]],
                 radius=10.0, speed=4.0, seconds=200)
    assert np.all(np.linalg.norm(track[-1] - centre, axis=1) < 1.0)


def test_mixed_assigns_four_groups_of_five_to_the_four_patterns():
    ids = list(range(1, 21))
    assert split_groups(ids, 4) == [ids[0:5], ids[5:10], ids[10:15], ids[15:20]]
    mixed = build_pattern(PatternConfig(kind="mixed"), AREA, ids, RngStreams(1).stream("rw"))
    kinds = [type(p).__name__ for p in mixed.patterns]
    assert kinds == ["RandomWalk", "Spiral", "Lawnmower", "Cluster"]
    assert {mixed.group_of[i] for i in ids[10:15]} == {2}
    assert sorted(mixed.patterns[2].rank) == ids[10:15]
    v = mixed.velocities(np.array(ids), np.zeros((20, 2)) + [[50.0, 50.0]], np.full(20, 10.0), np.full(20, 2.0), 0.0)
    assert np.all(np.linalg.norm(v, axis=1) <= 2.0 + 1e-9)
    assert np.allclose(v[15:], v[15])  # the cluster group heads for one centre together


def test_a_coverage_grid_of_a_huge_area_keeps_its_cells_bounded_and_still_counts_coverage():
    """A 400 km square at 1 m cells would be 1.6e11 cells: the grid takes larger cells, at
    most MAX_COVERAGE_CELLS, and a sensed disc still covers its share of the area."""
    from usv_swarm.mission_metrics import MAX_COVERAGE_CELLS, CoverageGrid

    area = AreaConfig(-200_000.0, 200_000.0, -200_000.0, 200_000.0)
    grid = CoverageGrid(area, 1.0)
    assert grid.seen.size <= MAX_COVERAGE_CELLS and grid.cell_m >= 200.0
    grid.mark(np.array([[0.0, 0.0]]), np.array([20_000.0]))
    share = grid.seen.mean()
    assert share == pytest.approx(math.pi * 20_000.0 ** 2 / 400_000.0 ** 2, rel=0.05)
    small = CoverageGrid(AreaConfig(), 2.0)  # the shipped scenarios' areas: cells as asked
    assert small.cell_m == 2.0 and small.seen.shape == (250, 250)
