"""Targets and sensors: motion models, the reflecting area, detection statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import stats

from autopilot_sim.sensors import SensingConfig, SensorConfig, Sensors
from autopilot_sim.targets import TargetConfig, Targets, fold_into
from autopilot_sim.world import World, WorldConfig
from bridge.area import AreaConfig
from bridge.config import ConfigError, from_dict
from bridge.payload import MeasurementModel
from bridge.rng import RngStreams

BIG = AreaConfig(-1e4, 1e4, -1e4, 1e4)
coord = st.floats(-500, 500)


@settings(max_examples=100)
@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=8), st.tuples(coord, coord),
       st.floats(0.1, 20))
def test_evasive_target_moves_exactly_alpha_away_from_its_nearest_boat(boats, start, speed):
    boats = np.array(boats)
    t = Targets((TargetConfig("evasive", *start, speed_mps=speed),), BIG, 0.5, RngStreams(1))
    d = np.linalg.norm(boats - np.array(start), axis=1)
    assume(d.min() > 1e-3)  # not on top of a boat
    assume(len(d) == 1 or np.diff(np.sort(d)[:2])[0] > 1e-6)  # no tie for nearest
    nearest = boats[np.argmin(d)]
    t.step(boats)
    step = t.pos_ne_m[0] - np.array(start)
    assert np.linalg.norm(step) == pytest.approx(speed * 0.5, rel=1e-9)
    away = np.array(start) - nearest
    assert np.dot(step, away) / (np.linalg.norm(step) * np.linalg.norm(away)) == pytest.approx(1.0, abs=1e-9)


def test_random_heading_changes_exactly_every_k_steps_at_constant_speed():
    k = 7
    t = Targets((TargetConfig("random_heading", 0.0, 0.0, speed_mps=2.0, turn_every_steps=k),), BIG, 1.0,
                RngStreams(3))
    headings = []
    for _ in range(5 * k):
        before = t.pos_ne_m[0].copy()
        t.step(np.zeros((1, 2)) + 5000)
        step = t.pos_ne_m[0] - before
        assert np.linalg.norm(step) == pytest.approx(2.0)
        headings.append(math.atan2(step[1], step[0]))
    changes = [i + 1 for i in range(1, len(headings)) if abs(headings[i] - headings[i - 1]) > 1e-12]
    assert changes == [k * m for m in range(1, 6)]


@settings(max_examples=50)
@given(st.lists(st.floats(0.1, 300), min_size=1, max_size=10), st.integers(0, 1000))
def test_targets_never_leave_the_area(speeds, seed):
    area = AreaConfig(-50, 50, 0, 30)
    cfgs = tuple(TargetConfig("random_heading" if i % 2 else "evasive", speed_mps=s, turn_every_steps=3)
                 for i, s in enumerate(speeds))
    t = Targets(cfgs, area, 1.0, RngStreams(seed))
    boats = np.array([[0.0, 15.0], [40.0, 5.0]])
    for _ in range(40):
        t.step(boats)
        assert np.all(area.contains(t.pos_ne_m))


@given(st.floats(-1e5, 1e5), st.floats(-100, 100), st.floats(0.5, 100))
def test_fold_into_lands_inside_and_keeps_inside_points(x, lo, span):
    hi = lo + span
    got, flipped = fold_into(np.array([x]), np.array([lo]), np.array([hi]))
    assert lo - 1e-9 <= got[0] <= hi + 1e-9
    if lo <= x <= hi:
        assert got[0] == x and not flipped[0]


def test_reflection_at_an_edge_reverses_the_normal_component():
    area = AreaConfig(-100, 100, -100, 100)
    t = Targets((TargetConfig("random_heading", 0.0, 99.0, speed_mps=3.0, heading_deg=45.0,
                              turn_every_steps=1000),), area, 1.0, RngStreams(1))
    t.step(np.zeros((0, 2)))
    s = 3.0 / math.sqrt(2)
    assert t.pos_ne_m[0] == pytest.approx([s, 200 - (99 + s)])
    assert t.vel_ne_mps[0][0] == pytest.approx(s)
    t.step(np.zeros((0, 2)))
    assert t.vel_ne_mps[0] == pytest.approx([s, -s])  # now heading west, north kept


def test_waypoint_target_visits_its_points_in_order_and_loops():
    wps = ((0.0, 10.0), (10.0, 10.0))
    t = Targets((TargetConfig("waypoints", 0.0, 0.0, speed_mps=2.5, waypoints=wps),), BIG, 1.0, RngStreams(1))
    visited = []
    for _ in range(40):
        t.step(np.zeros((0, 2)))
        for wp in wps:
            if np.allclose(t.pos_ne_m[0], wp):
                visited.append(wp)
    assert visited[:4] == [wps[0], wps[1], wps[0], wps[1]]


def test_static_targets_stay_and_adding_a_target_leaves_the_others_unchanged():
    def run(n):
        cfgs = tuple(TargetConfig("static" if j == 0 else "random_heading", speed_mps=1.5, turn_every_steps=4)
                     for j in range(n))
        t = Targets(cfgs, AreaConfig(), 1.0, RngStreams(42))
        start = t.pos_ne_m.copy()
        for _ in range(30):
            t.step(np.array([[1e3, 1e3]]))
        return start, t.pos_ne_m
    s3, p3 = run(3)
    s5, p5 = run(5)
    assert np.array_equal(p3, p5[:3]) and np.array_equal(s3, s5[:3])
    assert np.array_equal(p3[0], s3[0])


def _sensors(radius=50.0, n_boats=1, **kw):
    cfg = SensorConfig(radius_m=radius, **kw)
    return Sensors(cfg, np.full(n_boats, radius), list(range(1, n_boats + 1)), RngStreams(7))


@pytest.mark.parametrize("r_m", [0.0, 25.0, 49.0])
def test_empirical_detection_probability_follows_the_range_law(r_m):
    s = _sensors(pd_at_zero_range=0.9, pd_at_radius=0.3)
    targets = np.array([[r_m * math.cos(a), r_m * math.sin(a)] for a in np.linspace(0, 6, 50)])
    scans = 400
    hits = sum(len(s.scan(k, np.zeros((1, 2)), np.zeros((1, 2)), targets)[0]) for k in range(scans))
    p = 0.9 + (0.3 - 0.9) * r_m / 50.0
    n = scans * len(targets)
    assert abs(hits / n - p) < 4 * math.sqrt(p * (1 - p) / n)


def test_nothing_is_detected_beyond_the_radius_without_clutter():
    s = _sensors(pd_at_zero_range=1.0, pd_at_radius=1.0)
    targets = np.array([[50.001, 0.0], [0.0, -80.0], [49.999, 0.0]])
    for k in range(200):
        batch = s.scan(k, np.zeros((1, 2)), np.zeros((1, 2)), targets)[0]
        assert len(batch) == 1 and batch.z[0][0] > 40


def test_position_noise_has_the_configured_sigma_and_consistent_covariance():
    s = _sensors(pd_at_zero_range=1.0, pd_at_radius=1.0, position_sigma_m=1.5)
    truth = np.array([[10.0, -20.0], [3.0, 4.0]])
    errs = []
    for k in range(2000):
        b = s.scan(k, np.array([[1.0, 1.0]]), np.array([[1.0, 1.0]]), truth)[0]
        for z in b.z:
            errs.append(z - truth[np.argmin(np.linalg.norm(truth - z, axis=1))])
        cov = b.cov[0]
    errs = np.array(errs)
    assert errs.std(axis=0) == pytest.approx([1.5, 1.5], rel=0.05)
    nees = np.einsum("ni,ij,nj->n", errs, np.linalg.inv(cov), errs)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 2 * len(errs)) / len(errs)
    assert lo < nees.mean() < hi


def test_range_bearing_noise_and_covariance():
    s = _sensors(measurement="range_bearing", pd_at_zero_range=1.0, pd_at_radius=1.0,
                 range_sigma_m=0.8, bearing_sigma_deg=3.0)
    target = np.array([[30.0, 30.0]])
    b0 = s.scan(0, np.zeros((1, 2)), np.zeros((1, 2)), target)[0]
    assert b0.model == MeasurementModel.RANGE_BEARING
    assert b0.cov[0] == pytest.approx(np.diag([0.64, math.radians(3.0) ** 2]))
    z = np.array([s.scan(k, np.zeros((1, 2)), np.zeros((1, 2)), target)[0].z[0] for k in range(3000)])
    assert z.mean(axis=0) == pytest.approx([math.hypot(30, 30), math.pi / 4], abs=0.05)
    assert z.std(axis=0) == pytest.approx([0.8, math.radians(3.0)], rel=0.06)


def test_clutter_count_is_poisson_and_inside_the_sensed_disc():
    s = _sensors(radius=40.0, clutter_per_scan=3.0)
    boat = np.array([[100.0, -50.0]])
    counts = []
    for k in range(3000):
        b = s.scan(k, boat, boat, np.zeros((0, 2)))[0]
        counts.append(len(b))
        if len(b):
            assert np.all(np.linalg.norm(b.z - boat, axis=1) <= 40.0 + 1e-9)
    counts = np.array(counts)
    assert counts.mean() == pytest.approx(3.0, abs=4 * math.sqrt(3.0 / len(counts)))
    assert counts.var() == pytest.approx(3.0, rel=0.1)


def test_detections_use_the_reported_position_and_come_out_after_the_latency():
    s = _sensors(pd_at_zero_range=1.0, pd_at_radius=1.0, position_sigma_m=1e-6, latency_s=0.3, scan_rate_hz=2.0)
    true, reported = np.array([[0.0, 0.0]]), np.array([[1.0, -1.0]])
    target = np.array([[10.0, 0.0]])
    released = {t: s.step(t, true, reported, target) for t in range(0, 1_000_001, 100_000)}
    times = {t: [b.time_us for b in bs] for t, bs in released.items() if bs}
    assert times == {300_000: [0], 800_000: [500_000]}
    b = released[300_000][0]
    assert (b.boat_north_m, b.boat_east_m) == (1.0, -1.0)
    assert b.z[0] == pytest.approx([11.0, -1.0], abs=1e-5)


def test_adding_a_boat_or_target_leaves_the_other_pairs_noise_unchanged():
    def draws(n_boats, n_targets):
        cfg = SensorConfig(radius_m=1e3, pd_at_zero_range=0.8, pd_at_radius=0.8, clutter_per_scan=0.5)
        s = Sensors(cfg, np.full(n_boats, 1e3), list(range(1, n_boats + 1)), RngStreams(11))
        boats = np.array([[0.0, 0.0], [5.0, 5.0], [9.0, 1.0]])[:n_boats]
        targets = np.array([[100.0, 0.0], [-300.0, 200.0], [50.0, 50.0]])[:n_targets]
        out = []
        for k in range(50):
            b = s.scan(k, boats, boats, targets)[0]
            out.append(sorted(map(tuple, b.z.round(9))))
        return out
    base = draws(1, 2)
    more_boats = draws(3, 2)
    assert base == more_boats
    more_targets = draws(1, 3)
    third = np.array([50.0, 50.0])
    stripped = [[z for z in scan if np.linalg.norm(np.array(z) - third) > 20] for scan in more_targets]
    assert [[z for z in scan if np.linalg.norm(np.array(z) - third) > 20] for scan in base] == stripped


def test_heterogeneous_radii_from_a_list_or_a_range():
    rng = RngStreams(5)
    assert SensingConfig(radii_m=(10.0, 20.0, 30.0)).radii_for(3, rng).tolist() == [10, 20, 30]
    with pytest.raises(ConfigError, match=r"world\.sensing\.radii_m: needs one radius per boat \(4\), got 3"):
        SensingConfig(radii_m=(10.0, 20.0, 30.0)).radii_for(4, rng, "s.yaml")
    r5 = SensingConfig(radius_range_m=(20.0, 60.0)).radii_for(5, rng)
    r8 = SensingConfig(radius_range_m=(20.0, 60.0)).radii_for(8, rng)
    assert np.all((r8 >= 20) & (r8 <= 60)) and np.array_equal(r5, r8[:5]) and np.ptp(r8) > 0


@pytest.mark.parametrize("data, message", [
    ({"area": {"north_min_m": 5, "north_max_m": -5}}, "min < max"),
    ({"target_defaults": {"motion": "zigzag"}}, "target_defaults.motion"),
    ({"targets": [{"motion": "waypoints"}]}, "at least one waypoint"),
    ({"sensing": {"sensor": {"radius_m": 0}}}, r"sensing\.sensor\.radius_m: must be > 0"),
    ({"sensing": {"radius_range_m": [50, 10]}}, "low <= high"),
])
def test_bad_world_config_is_reported_with_its_path(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(WorldConfig, data, source="s.yaml", path="world")


def test_world_moves_targets_per_step_and_reports_truth():
    cfg = from_dict(WorldConfig, {"step_s": 0.5, "target_count": 3,
                                  "target_defaults": {"speed_mps": 2.0, "motion": "random_heading"},
                                  "sensing": {"sensor": {"radius_m": 1000, "pd_at_zero_range": 1.0,
                                                          "pd_at_radius": 1.0}}}, source="t")
    w = World(cfg, [1, 2], RngStreams(1))
    boats = np.array([[0.0, 0.0], [10.0, 0.0]])
    start = w.truth(0).pos_ne_m
    moved = []
    for t in range(0, 1_000_001, 20_000):
        batches = w.step(t, boats, boats)
        if w.truth_changed:
            moved.append(t)
        if t == 0:
            assert [b.sysid for b in batches] == [1, 2] and all(len(b) == 3 for b in batches)
    assert moved == [500_000, 1_000_000]
    truth = w.truth(1_000_000)
    assert np.all(np.linalg.norm(truth.pos_ne_m - start, axis=1) <= 2.0 + 1e-9)
    assert np.linalg.norm(truth.vel_ne_mps, axis=1) == pytest.approx([2.0] * 3)
