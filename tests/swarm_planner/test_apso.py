"""APSO-kNN at the equation level, and the balanced assignment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bridge.area import AreaConfig
from bridge.rng import RngStreams
from swarm_planner.apso import (
    ApsoConfig,
    apso_iteration,
    clamp_norm,
    knn_centroid,
    linear_inertia,
    success_rate_inertia,
    velocity_update,
)
from swarm_planner.assignment import balanced_assignment
from swarm_planner.planner import Boats, Neighbour, PlannerConfig, SwarmPlanner, match_announced


def test_three_term_update_matches_the_hand_computation():
    x, v = np.array([[0.0, 0.0]]), np.array([[1.0, 2.0]])
    p, g, xbar = np.array([[4.0, 0.0]]), np.array([[0.0, 10.0]]), np.array([[-2.0, -2.0]])
    r = np.array([[0.5, 0.25, 1.0]])
    got = velocity_update(0.7, v, x, p, g, xbar, (1.5, 2.0, 0.5), r)
    # 0.7*(1,2) + 1.5*0.5*(4,0) + 2*0.25*(0,10) + 0.5*1*(-2,-2)
    assert got == pytest.approx(np.array([[0.7 + 3.0 - 1.0, 1.4 + 5.0 - 1.0]]))


def test_eq1_and_eq4_are_the_special_cases():
    rng = np.random.default_rng(1)
    x, v, p, g, xbar = (rng.normal(size=(6, 2)) for _ in range(5))
    r = rng.random((6, 3))
    eq1 = 0.6 * v + 1.4 * r[:, :1] * (p - x) + 1.6 * r[:, 1:2] * (g - x)
    eq4 = 0.6 * v + 1.4 * r[:, :1] * (p - x) + 1.6 * r[:, 2:3] * (xbar - x)
    assert velocity_update(0.6, v, x, p, g, xbar, (1.4, 1.6, 0.0), r) == pytest.approx(eq1)
    assert velocity_update(0.6, v, x, p, g, xbar, (1.4, 0.0, 1.6), r) == pytest.approx(eq4)


def test_linear_inertia_endpoints_and_monotone():
    w = [linear_inertia(t, 0.9, 0.4, 100) for t in range(0, 150)]
    assert w[0] == 0.9 and w[100] == pytest.approx(0.4) and w[149] == pytest.approx(0.4)
    assert all(a >= b for a, b in zip(w, w[1:]))
    assert success_rate_inertia(0.0, 0.9, 0.4) == 0.4 and success_rate_inertia(1.0, 0.9, 0.4) == 0.9
    assert success_rate_inertia(0.5, 0.9, 0.4) == pytest.approx(0.65)


@settings(max_examples=100)
@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 40), st.just(2)), elements=st.floats(-1e3, 1e3)),
       st.integers(1, 8))
def test_knn_centroid_equals_brute_force(x, k):
    got = knn_centroid(x, k)
    n = len(x)
    k_eff = min(k, n - 1)
    for i in range(n):
        if k_eff == 0:
            assert got[i] == pytest.approx(x[i])
            continue
        d = np.linalg.norm(x - x[i], axis=1)
        d[i] = np.inf
        order = np.argsort(d, kind="stable")
        kth = d[order[k_eff - 1]]
        if k_eff < n - 1 and np.isclose(d[order[k_eff]], kth):
            continue  # a tie at the k-th distance: either neighbour is right
        assert got[i] == pytest.approx(x[order[:k_eff]].mean(axis=0), abs=1e-6)


@given(hnp.arrays(np.float64, (10, 2), elements=st.floats(-100, 100)), st.floats(0.1, 20))
def test_velocity_clamp_limits_norm_and_keeps_direction(v, vmax):
    got = clamp_norm(v, np.full(10, vmax))
    assert np.all(np.linalg.norm(got, axis=1) <= vmax + 1e-9)
    short = np.linalg.norm(v, axis=1) <= vmax
    assert np.array_equal(got[short], v[short])
    long = ~short
    cross = got[long][:, 0] * v[long][:, 1] - got[long][:, 1] * v[long][:, 0]
    assert np.allclose(cross, 0.0, atol=1e-6)


def test_personal_best_is_reevaluated_against_a_moved_target():
    cfg = ApsoConfig(c1=1.0, c2=0.0, c3=0.0, inertia="constant", w_max=0.0, w_min=0.0)
    x = np.array([[10.0, 0.0]])
    old_best = np.array([[0.0, 0.0]])  # was best for a target at the origin
    res = apso_iteration(cfg, 0, x, np.zeros((1, 2)), old_best, np.array([[12.0, 0.0]]), np.zeros(1, int),
                         np.array([100.0]), np.ones((1, 3)))
    assert res.pbest[0].tolist() == [10.0, 0.0] and res.pbest_fitness_m[0] == pytest.approx(2.0)
    assert res.success_rate == 1.0


def test_convergence_when_the_best_position_settles():
    cfg = PlannerConfig(apso=ApsoConfig(epsilon_m=0.05, iterations=1000))
    planner = SwarmPlanner(cfg, AreaConfig(), [1, 2, 3], RngStreams(1))
    pos = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]])
    boats = lambda p: Boats(np.array([1, 2, 3]), p, np.full(3, 2.0), np.full(3, 20.0))  # noqa: E731
    target = np.array([[10.0, 10.0]])
    for it in range(200):
        plan = planner.plan(boats(pos), target, float(it))
        pos = pos + plan.velocity_ne_mps * cfg.iteration_s
        if planner.converged_at is not None:
            break
    assert planner.converged_at is not None and planner.converged_at < 200
    assert np.min(np.linalg.norm(pos - target, axis=1)) < 2.0


def test_linear_schedule_reaches_its_deadline_as_convergence():
    cfg = PlannerConfig(apso=ApsoConfig(inertia="linear", iterations=5))
    planner = SwarmPlanner(cfg, AreaConfig(), [1], RngStreams(1))
    for it in range(5):
        planner.plan(Boats(np.array([1]), np.array([[0.0, 0.0]]), np.ones(1), np.ones(1)), np.zeros((0, 2)), it)
    assert planner.converged_at == 5


def test_balanced_assignment_spreads_boats_and_sticks():
    boats = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [100.0, 0.0]])
    targets = np.array([[0.0, 5.0], [100.0, 5.0]])
    got = balanced_assignment(boats, targets)
    assert sorted(np.bincount(got, minlength=2).tolist()) == [2, 3]
    assert got[4] == 1
    assert balanced_assignment(boats, np.zeros((0, 2))).tolist() == [-1] * 5
    many = balanced_assignment(boats[:2], np.array([[0.0, 1.0], [1.0, 1.0], [50.0, 50.0]]))
    assert len(set(many.tolist())) == 2
    # near-equal choice: the current one wins with stickiness
    two = np.array([[0.0, 0.0]]), np.array([[10.0, 0.0], [-10.5, 0.0]])
    assert balanced_assignment(*two).tolist() == [0]
    assert balanced_assignment(*two, current=np.array([1]), stickiness_m=1.0).tolist() == [1]


def test_per_boat_planner_agrees_with_central_on_the_same_picture():
    cfg = PlannerConfig()
    ids = [1, 2, 3, 4]
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    targets = np.array([[50.0, 50.0], [-40.0, 0.0]])
    central = SwarmPlanner(cfg, AreaConfig(), ids, RngStreams(3))
    plan = central.plan(Boats(np.array(ids), pos, np.full(4, 2.0), np.full(4, 20.0)), targets, 0.0)
    for row, me in enumerate(ids):
        own = SwarmPlanner(cfg, AreaConfig(), ids, RngStreams(3))
        neigh = [Neighbour(j, pos[k], np.full(2, np.nan)) for k, j in enumerate(ids) if j != me]
        one = own.plan_one(Boats(np.array([me]), pos[row:row + 1], np.full(1, 2.0), np.full(1, 20.0)),
                           neigh, targets, 0.0)
        assert one.target_index[0] == plan.target_index[row]


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 6), st.integers(0, 6))
def test_an_announced_target_is_the_nearest_estimate_within_the_match_distance(seed, n_targets, n_neighbours):
    """Each neighbour's announced target, one by one: nothing finite announced, no estimates,
    or none nearer than the match distance is -1, else the index of the nearest estimate."""
    rng = np.random.default_rng(seed)
    targets = rng.uniform(0, 60, (n_targets, 2))
    announced = rng.uniform(0, 60, (n_neighbours, 2))
    for k in range(n_neighbours):
        r = rng.random()
        if r < 0.15:
            announced[k, rng.integers(2)] = rng.choice([np.nan, np.inf, -np.inf])
        elif r < 0.6 and n_targets:  # near an estimate, some beyond the match distance
            announced[k] = targets[rng.integers(n_targets)] + rng.normal(0, 8, 2)
    got = match_announced(announced, targets, 15.0)
    for k, a in enumerate(announced):
        want = -1
        if n_targets and np.isfinite(a).all():
            d = [math.sqrt((t[0] - a[0]) ** 2 + (t[1] - a[1]) ** 2) for t in targets]
            j = d.index(min(d))
            want = j if d[j] < 15.0 else -1
        assert got[k] == want, (k, a, targets, got)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 8), st.integers(0, 10_000), st.booleans())
def test_cycle_cancelling_finds_the_linear_sum_assignment_optimum(n, m, seed, warm):
    from scipy.optimize import linear_sum_assignment

    from swarm_planner.assignment import min_cost_assignment

    rng = np.random.default_rng(seed)
    cost = rng.uniform(0, 100, (n, m)).round(1)
    cap = math.ceil(n / m)
    start = rng.integers(-1, m, n) if warm else np.full(n, -1)
    got = min_cost_assignment(cost, cap, start)
    assert np.all((got >= 0) & (got < m)) and np.bincount(got, minlength=m).max() <= cap
    rows, cols = linear_sum_assignment(np.tile(cost, (1, cap)))
    assert cost[np.arange(n), got].sum() == pytest.approx(cost[rows, cols % m].sum(), abs=1e-6)


def test_large_problems_take_the_warm_path_and_stay_optimal():
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(4)
    boats, targets = rng.uniform(-500, 500, (300, 2)), rng.uniform(-500, 500, (12, 2))
    a = balanced_assignment(boats, targets)
    for _ in range(3):
        boats = boats + rng.normal(0, 3, boats.shape)
        a = balanced_assignment(boats, targets, a)
    cost = np.linalg.norm(boats[:, None] - targets[None], axis=2)
    rows, cols = linear_sum_assignment(np.tile(cost, (1, 25)))
    assert cost[np.arange(300), a].sum() == pytest.approx(cost[rows, cols % 12].sum())
    assert np.bincount(a, minlength=12).max() <= 25


def test_a_cap_per_target_leaves_the_other_boats_searching():
    boats = np.array([[0.0, float(i)] for i in range(6)])
    got = balanced_assignment(boats, np.array([[10.0, 0.0]]), max_per_target=2)
    assert sorted(got.tolist()) == [-1, -1, -1, -1, 0, 0]
    assert set(np.flatnonzero(got == 0).tolist()) == {0, 1}  # the two nearest


@pytest.mark.parametrize("social, expect_north", [("swarm", 0.0), ("estimate", 10.0)])
def test_the_social_term_pulls_to_the_fittest_boat_or_to_the_estimate(social, expect_north):
    cfg = ApsoConfig(c1=0.0, c2=1.0, c3=0.0, inertia="constant", w_max=0.0, w_min=0.0, social_best=social)
    x = np.array([[0.0, 0.0], [0.0, 40.0]])  # boat 0 is the fittest for a target at (10, 0)
    res = apso_iteration(cfg, 0, x, np.zeros((2, 2)), x.copy(), np.array([[10.0, 0.0]] * 2), np.zeros(2, int),
                         np.full(2, 100.0), np.ones((2, 3)))
    assert res.v[0].tolist() == [expect_north, 0.0]
    assert res.gbest[1].tolist() == [0.0, 0.0]  # eq. 6 is reported either way (convergence)
