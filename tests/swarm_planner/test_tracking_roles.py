"""Conformance of every tracking role variant, and the math of JPDA, the turn model and IMM."""

from __future__ import annotations

import itertools
import typing

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from bridge.config import ConfigError, from_dict
from bridge.payload import DetectionBatch, MeasurementModel
from swarm_planner.tracking.association import Associator
from swarm_planner.tracking.fusion import fuse_pictures
from swarm_planner.tracking.imm import ImmConfig, ImmFilter
from swarm_planner.tracking.jpda import JpdaConfig, exact_marginals, lbp_marginals, marginals
from swarm_planner.tracking.kalman import pair_innovations
from swarm_planner.tracking.measurement import Scan, SensorModel
from swarm_planner.tracking.metrics import gospa
from swarm_planner.tracking.models import CoordinatedTurnModel, LinearMotionModel
from swarm_planner.tracking.tracker import (
    ASSOCIATORS,
    DELETERS,
    FILTERS,
    INITIATORS,
    AssociationConfig,
    ModelConfig,
    MultiTargetTracker,
    TrackerConfig,
)
from swarm_planner.tracking.tracks import TrackTable

MODEL_CONFIGS = {cfg().kind: cfg for cfg in typing.get_args(ModelConfig)}
ASSOCIATION_CONFIGS = {cfg().kind: cfg for cfg in typing.get_args(AssociationConfig)}
SENSOR = SensorModel(pd_at_zero_range=0.9, pd_at_radius=0.9, clutter_per_scan=1.0)


def _filter(kind: str):
    return FILTERS[kind](TrackerConfig(model=MODEL_CONFIGS[kind]()), None)


def _table(filt, pos, sigma=1.5, speed_sigma=2.0):
    tr = TrackTable(filt.dim, filt.extra)
    x, P, extra = filt.prior(pos, np.repeat(np.eye(2)[None] * sigma ** 2, len(pos), 0), speed_sigma)
    tr.add(x, P, 0, extra)
    return tr


def _batch(t_us, z, sigma=1.0, boat=(0.0, 0.0), radius=1e4, sysid=1):
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    return DetectionBatch(sysid, t_us, boat[0], boat[1], MeasurementModel.POSITION_NE, z,
                          np.repeat(np.eye(2)[None] * sigma ** 2, len(z), 0), radius)


# ------------------------------------------------------------------ registries and config

def test_every_registry_kind_has_its_config_and_an_unknown_kind_names_the_choices():
    assert set(FILTERS) == set(MODEL_CONFIGS) == {"cv", "ca", "ct", "imm"}
    assert set(ASSOCIATORS) == set(ASSOCIATION_CONFIGS) == {"gnn", "jpda"}
    assert set(INITIATORS) == {TrackerConfig().initiator.kind} and set(DELETERS) == {TrackerConfig().deleter.kind}
    cfg = from_dict(TrackerConfig, {"model": {"kind": "imm", "ct_sojourn_s": 4},
                                    "association": {"kind": "jpda", "pd": 0.8},
                                    "initiator": {"kind": "m_of_n", "confirm_m": 2}})
    assert cfg.model == ImmConfig(ct_sojourn_s=4.0) and cfg.association == JpdaConfig(pd=0.8)
    with pytest.raises(ConfigError, match=r"model\.kind: must be one of \['cv', 'ca', 'ct', 'imm'\], got 'ukf'"):
        from_dict(TrackerConfig, {"model": {"kind": "ukf"}})
    with pytest.raises(ConfigError, match=r"association\.pd: must be <= 1"):
        from_dict(TrackerConfig, {"association": {"kind": "jpda", "pd": 1.5}})
    with pytest.raises(ConfigError, match=r"association\.exact_max_events: unknown field"):
        from_dict(TrackerConfig, {"association": {"kind": "gnn", "exact_max_events": 3}})


def test_jpda_without_pd_or_clutter_needs_the_sensor_model():
    with pytest.raises(ValueError, match="jpda needs pd and clutter_per_m2"):
        MultiTargetTracker(TrackerConfig(association=JpdaConfig(pd=0.9)))
    MultiTargetTracker(TrackerConfig(association=JpdaConfig()), SENSOR)
    tr = MultiTargetTracker(TrackerConfig(association=JpdaConfig()), SENSOR)
    tr.process(0, [_batch(0, [0.0, 0.0], radius=float("nan"))])
    with pytest.raises(ValueError, match="states no sensing radius"):
        tr.process(500_000, [_batch(500_000, [0.0, 0.0], radius=float("nan"))])


# ------------------------------------------------------------------ filter conformance

@pytest.mark.parametrize("kind", sorted(MODEL_CONFIGS))
def test_filter_contract(kind):
    """Shapes, SPD covariances, `predicted` leaving the table alone, a sure hypothesis
    equalling an assigned detection and a sure miss leaving the prediction unchanged."""
    filt = _filter(kind)
    rng = np.random.default_rng(1)
    pos = rng.normal(0, 20, (5, 2))
    tr = _table(filt, pos)
    assert tr.x.shape == (5, filt.dim) and tr.P.shape == (5, filt.dim, filt.dim)
    assert np.array_equal(filt.H @ tr.x.T, pos.T)
    x_before = tr.x.copy()
    x_ahead, P_ahead = filt.predicted(tr, np.ones(5, dtype=bool), 0.5)
    assert np.array_equal(tr.x, x_before)
    filt.predict(tr, 0.5)
    assert np.allclose(tr.x, x_ahead) and np.allclose(tr.P, P_ahead)
    z = pos + rng.normal(0, 1, pos.shape)
    R = np.repeat(np.eye(2)[None], 5, 0)
    rows = np.arange(5)
    a, b = _table(filt, pos), _table(filt, pos)
    for t in (a, b):
        filt.predict(t, 0.5)
    filt.update(a, rows, z, R)
    filt.update_mixture(b, rows, np.zeros(5), rows, z, R, np.ones(5))
    assert np.allclose(a.x, b.x, atol=1e-9) and np.allclose(a.P, b.P, atol=1e-9)
    for name in a.extra:
        assert np.allclose(a.extra[name], b.extra[name], atol=1e-9)
    c = _table(filt, pos)
    filt.predict(c, 0.5)
    x_pred, P_pred = c.x.copy(), c.P.copy()
    filt.update_mixture(c, rows, np.ones(5), rows, z, R, np.zeros(5))
    assert np.allclose(c.x, x_pred) and np.allclose(c.P, P_pred)
    # the innovations a caller already has (JPDA's layers) give the same numbers, bit for bit
    beta = rng.uniform(0.1, 0.9, 5)
    d, e = _table(filt, pos), _table(filt, pos)
    for t in (d, e):
        t.x[:, 2:4] = [1.5, -0.5]  # moving, so that a turning model's prediction differs
        if "xm" in t.extra:  # the IMM's models: moving, the turn model turning
            t.extra["xm"][:, :, 2:4] = [1.5, -0.5]
            t.extra["xm"][:, 1, 4] = 0.4
        filt.predict(t, 0.5)
    filt.update_mixture(d, rows, 1.0 - beta, rows, z, R, beta)
    filt.update_mixture(e, rows, 1.0 - beta, rows, z, R, beta, innovations=pair_innovations(e.x, e.P, z, R))
    assert np.array_equal(d.x, e.x) and np.array_equal(d.P, e.P)
    for name in d.extra:
        assert np.array_equal(d.extra[name], e.extra[name])
    for P in np.concatenate([a.P, tr.P]):
        assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)


def _simulate(kind, runs, steps, dt, sigma, rng):
    """Truth trajectories (runs, steps + 1, dim) drawn from the filter's own prior and
    dynamics; for the IMM, the mode switches as its Markov chain."""
    filt = _filter(kind)
    _, P0, _ = filt.prior(np.zeros((1, 2)), np.eye(2)[None] * sigma ** 2, 2.0)
    truth = rng.multivariate_normal(np.zeros(filt.dim), P0[0], runs)
    imm = isinstance(filt, ImmFilter)
    models = filt.models if imm else (filt.model,)
    mode = (rng.random(runs) < filt.mu0[1]).astype(int) if imm else np.zeros(runs, dtype=int)
    states = [truth]
    for _ in range(steps):
        nxt = np.empty_like(truth)
        for j, model in enumerate(models):
            sel = mode == j
            if isinstance(model, CoordinatedTurnModel):
                mean, Q = model.transition(truth[sel], dt)[0], model.Q(dt)
            else:
                F, Q = model.FQ(dt)
                mean = truth[sel] @ F.T
            if imm:
                Q = models[1].Q(dt)  # the turn rate keeps wandering while the target goes straight
            nxt[sel] = mean + rng.multivariate_normal(np.zeros(len(Q)), Q, int(sel.sum()))
        truth = nxt
        states.append(truth)
        if imm:
            mode = np.where(rng.random(runs) < filt.transition(dt)[mode, 1 - mode], 1 - mode, mode)
    return filt, np.stack(states, axis=1)


#: turn-rate noise of the NEES runs: the regime the EKF is meant for, where w dt stays small
#: across the spread of w over the run (at 10x this, 20 s of turn-rate random walk spread w to
#: 0.2 rad/s and the EKF's NEES drifts 10 % high: docs/tracking.md)
NEES_TURN_Q = 2e-4


@pytest.mark.parametrize("kind", sorted(MODEL_CONFIGS))
def test_nees_within_chi_square_bounds_for_every_model(kind, monkeypatch):
    """Mean NEES over runs inside the two-sided 99 % chi-square interval of one step's
    average (a bound the time average, correlated over steps, cannot be tighter than), both
    over the run and at its last step. The whole state is scored, except for the IMM: its
    [n, e, vn, ve] block, since its constant-velocity mode does not model the turn rate the
    truth keeps wandering while it goes straight."""
    if kind in ("ct", "imm"):
        cls = MODEL_CONFIGS[kind]
        monkeypatch.setitem(MODEL_CONFIGS, kind, lambda: cls(turn_q_rad2ps3=NEES_TURN_Q))
    rng = np.random.default_rng(7)
    runs, steps, dt, sigma = 200, 40, 0.5, 1.5
    filt, truth = _simulate(kind, runs, steps, dt, sigma, rng)
    R = np.repeat(np.eye(2)[None] * sigma ** 2, runs, 0)
    tr = TrackTable(filt.dim, filt.extra)
    x, P, extra = filt.prior(truth[:, 0, :2] + rng.normal(0, sigma, (runs, 2)), R, 2.0)
    tr.add(x, P, 0, extra)
    dof = 4 if kind == "imm" else filt.dim
    nees = []
    for k in range(1, steps + 1):
        filt.predict(tr, dt)
        filt.update(tr, np.arange(runs), truth[:, k, :2] + rng.normal(0, sigma, (runs, 2)), R)
        e = truth[:, k, :dof] - tr.x[:, :dof]
        nees.append(np.einsum("ti,tij,tj->t", e, np.linalg.inv(tr.P[:, :dof, :dof]), e).mean())
    lo, hi = stats.chi2.ppf([0.005, 0.995], dof * runs) / runs
    assert lo < np.mean(nees) < hi and lo < nees[-1] < hi, (np.mean(nees), nees[-1], lo, hi)


# ------------------------------------------------------------------ the turn model

@settings(max_examples=100, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(0.05, 2.0), st.integers(0, 10_000))
def test_turn_jacobian_matches_finite_differences(w, dt, seed):
    model = CoordinatedTurnModel(0.05, 0.002, 0.1)
    x = np.r_[np.random.default_rng(seed).normal(0, 5, 4), w][None]
    _, J = model.transition(x, dt)
    h = 1e-6
    num = np.stack([(model.transition(x + h * e, dt)[0] - model.transition(x - h * e, dt)[0])[0] / (2 * h)
                    for e in np.eye(5)], axis=1)
    assert np.allclose(J[0], num, atol=1e-5 * (1 + np.abs(num).max()))


def test_turn_model_goes_straight_at_zero_rate_and_turns_a_quarter_circle():
    ct = CoordinatedTurnModel(0.05, 0.002, 0.1)
    cv = LinearMotionModel(1, 0.05)
    x = np.array([[3.0, -2.0, 1.0, 0.5, 0.0]])
    P = np.diag([1.0, 2.0, 0.5, 0.4, 0.0])[None]  # the rate known to be 0
    xc, Pc = ct.predict(x, P, 0.7)
    xv, Pv = cv.predict(x[:, :4], P[:, :4, :4], 0.7)
    assert np.allclose(xc[0, :4], xv[0]) and np.allclose(Pc[0, :4, :4], Pv[0])
    quarter = np.array([[0.0, 0.0, 2.0, 0.0, np.pi / 2 / 10]])  # 2 m/s north, turning east
    end = ct.transition(quarter, 10.0)[0][0]
    radius = 2.0 / (np.pi / 20)
    assert np.allclose(end[:4], [radius, radius, 0.0, 2.0])


# ------------------------------------------------------------------ JPDA marginals

def _brute_force(t, d, w, n):
    """The definition: every joint event as a product of per-track choices, those using a
    detection twice left out."""
    options = [[(-1, 1.0)] + [(int(d[k]), float(w[k])) for k in np.flatnonzero(t == i)] for i in range(n)]
    beta, miss, total = np.zeros(len(w)), np.zeros(n), 0.0
    for event in itertools.product(*options):
        dets = [j for j, _ in event if j >= 0]
        if len(dets) != len(set(dets)):
            continue
        p = float(np.prod([v for _, v in event]))
        total += p
        for i, (j, _) in enumerate(event):
            if j < 0:
                miss[i] += p
            else:
                beta[np.flatnonzero((t == i) & (d == j))] += p
    return beta / total, miss / total


@st.composite
def clusters(draw, max_tracks=5, max_dets=5):
    n, m = draw(st.integers(1, max_tracks)), draw(st.integers(1, max_dets))
    gate = np.array(draw(st.lists(st.booleans(), min_size=n * m, max_size=n * m))).reshape(n, m)
    gate[np.arange(n), np.arange(n) % m] = True  # every track has a candidate
    t, d = np.nonzero(gate)
    _, d = np.unique(d, return_inverse=True)  # detections without a track are not pairs
    w = np.array(draw(st.lists(st.floats(1e-3, 1e3), min_size=len(t), max_size=len(t))))
    return t, d, w, n, int(d.max()) + 1


@settings(max_examples=150, deadline=None)
@given(clusters())
def test_jpda_marginals_match_brute_force_enumeration_and_sum_to_one(cluster):
    t, d, w, n, m = cluster
    beta, miss = marginals(t, d, w, n, m, JpdaConfig(exact_max_events=10 ** 9))
    ref_beta, ref_miss = _brute_force(t, d, w, n)
    assert np.allclose(beta, ref_beta, rtol=1e-9, atol=1e-12)
    assert np.allclose(miss, ref_miss, rtol=1e-9, atol=1e-12)
    assert np.allclose(np.bincount(t, beta, n) + miss, 1.0)
    assert np.all(np.bincount(d, beta, m) <= 1.0 + 1e-12)  # a detection is one track's at most
    e_beta, e_miss = exact_marginals(t, d, w, n)
    assert np.allclose(e_beta, ref_beta, rtol=1e-9, atol=1e-12) and np.allclose(e_miss, ref_miss, rtol=1e-9, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(clusters(max_tracks=6, max_dets=6))
def test_loopy_belief_propagation_gives_probabilities(cluster):
    t, d, w, n, m = cluster
    beta, miss = lbp_marginals(t, d, w, n, m, 1e-12, 10_000)
    assert np.allclose(np.bincount(t, beta, n) + miss, 1.0)
    assert np.all(beta >= 0) and np.all(miss >= 0) and np.all(np.bincount(d, beta, m) <= 1.0 + 1e-9)


@st.composite
def trees(draw, max_nodes=9):
    """A cluster without cycles: each new node hangs on one earlier node of the other side."""
    n_nodes = draw(st.integers(2, max_nodes))
    side, parent = [0, 1], [None, 0]  # node 0 a track, node 1 a detection joined to it
    for k in range(2, n_nodes):
        p = draw(st.integers(0, k - 1))
        side.append(1 - side[p])
        parent.append(p)
    index = {}
    for k, s in enumerate(side):
        index[k] = sum(1 for q in side[:k] if q == s)
    t, d = [], []
    for k in range(1, n_nodes):
        a, b = (k, parent[k]) if side[k] == 0 else (parent[k], k)
        t.append(index[a])
        d.append(index[b])
    w = np.array(draw(st.lists(st.floats(1e-3, 1e3), min_size=len(t), max_size=len(t))))
    return np.array(t), np.array(d), w, side.count(0), side.count(1)


@settings(max_examples=150, deadline=None)
@given(trees())
def test_loopy_belief_propagation_is_exact_without_cycles(tree):
    t, d, w, n, m = tree
    beta, miss = lbp_marginals(t, d, w, n, m, 1e-14, 10_000)
    ref_beta, ref_miss = _brute_force(t, d, w, n)
    assert np.allclose(beta, ref_beta, atol=1e-8) and np.allclose(miss, ref_miss, atol=1e-8)


def test_loopy_belief_propagation_is_mostly_within_a_few_percent():
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(300):
        n, m = rng.integers(2, 7, 2)
        gate = rng.random((n, m)) < 0.6
        gate[np.arange(n), np.arange(n) % m] = True
        t, d = np.nonzero(gate)
        _, d = np.unique(d, return_inverse=True)
        w = np.exp(rng.uniform(np.log(1e-3), np.log(1e3), len(t)))
        beta, _ = lbp_marginals(t, d, w, n, int(d.max()) + 1, 1e-12, 10_000)
        errors.append(np.max(np.abs(beta - exact_marginals(t, d, w, n)[0])))  # = brute force, above
    assert np.median(errors) < 1e-3 and np.percentile(errors, 90) < 0.05


def test_big_clusters_switch_to_belief_propagation():
    t, d = np.nonzero(np.ones((4, 4), dtype=bool))  # 5^4 = 625 joint events by the bound
    w = np.linspace(0.5, 2.0, 16)
    exact = marginals(t, d, w, 4, 4, JpdaConfig(exact_max_events=625))
    approx = marginals(t, d, w, 4, 4, JpdaConfig(exact_max_events=624))
    assert np.allclose(exact[0], _brute_force(t, d, w, 4)[0])
    assert not np.allclose(exact[0], approx[0], atol=1e-6)
    assert np.allclose(exact[0], approx[0], atol=0.1)


def test_jpda_takes_several_boats_batches_one_sensor_after_another():
    """One scan of three boats' batches updates each track as the batches taken one at a
    time would (the vectorised layers change nothing)."""
    rng = np.random.default_rng(4)
    truth = np.array([[0.0, 0.0], [6.0, 1.0], [40.0, 40.0]])
    boats = [(0.0, 0.0), (20.0, 0.0), (40.0, 30.0)]
    cfg = TrackerConfig(association=JpdaConfig())
    filt = FILTERS["cv"](cfg, None)
    assoc: Associator = ASSOCIATORS["jpda"](cfg, SENSOR)
    batches = [_batch(0, np.vstack([truth + rng.normal(0, 1, truth.shape), rng.uniform(-10, 50, (2, 2))]),
                      boat=b, radius=60.0, sysid=s + 1) for s, b in enumerate(boats)]
    together, apart = _table(filt, truth + 0.5), _table(filt, truth + 0.5)
    for t in (together, apart):
        filt.predict(t, 0.5)
    hit, used = assoc.associate(together, filt, Scan.of(batches), 13.8)
    hits_apart = []
    for b in batches:
        h, _ = assoc.associate(apart, filt, Scan.of([b]), 13.8)
        hits_apart.append(h)
    assert np.allclose(together.x, apart.x, atol=1e-12) and np.allclose(together.P, apart.P, atol=1e-12)
    assert np.array_equal(hit, np.any(hits_apart, axis=0)) and hit.all() and used.sum() >= 3


@pytest.mark.parametrize("association", sorted(ASSOCIATION_CONFIGS))
def test_associator_contract(association):
    """A track far from every detection is only predicted; a track with one clean detection
    moves onto it and is hit; detections nobody takes stay free."""
    cfg = TrackerConfig(association=ASSOCIATION_CONFIGS[association]())
    filt = FILTERS["cv"](cfg, None)
    assoc = ASSOCIATORS[association](cfg, SENSOR)
    tr = _table(filt, np.array([[0.0, 0.0], [100.0, 0.0]]))
    filt.predict(tr, 0.5)
    before = tr.x.copy()
    hit, used = assoc.associate(tr, filt, Scan.of([_batch(0, [[0.5, -0.5], [300.0, 300.0]], radius=500.0)]), 13.8)
    assert hit.tolist() == [True, False] and used.tolist() == [True, False]
    assert np.array_equal(tr.x[1], before[1])
    assert np.linalg.norm(tr.x[0, :2] - [0.5, -0.5]) < np.linalg.norm(before[0, :2] - [0.5, -0.5])


# ------------------------------------------------------------------ IMM

def test_imm_model_probabilities_follow_a_turn():
    """Straight at 2 m/s, a half turn at pi/8 rad/s over 8 s, straight again (sigma 1 m,
    2 Hz): the turn model's probability is low on the legs, high through the turn once it
    has shown (2 s in), and the turn-rate estimate goes back to 0 after it."""
    tr = MultiTargetTracker(TrackerConfig(model=ImmConfig()))
    rng = np.random.default_rng(3)
    pos, heading, dt = np.zeros(2), 0.0, 0.5
    mu_ct, rate_est = {}, {}
    for k in range(140):
        t = k * dt
        heading += (np.pi / 8 if 30 <= t < 38 else 0.0) * dt
        pos = pos + 2.0 * dt * np.array([np.cos(heading), np.sin(heading)])
        tr.process(int(t * 1e6), [_batch(int(t * 1e6), pos + rng.normal(0, 1.0, 2))])
        mu_ct[t], rate_est[t] = float(tr.tracks.extra["mu"][0, 1]), float(tr.tracks.x[0, 4])
    straight = [mu for t, mu in mu_ct.items() if 15 <= t < 30 or t >= 45]
    turning = [mu for t, mu in mu_ct.items() if 32 <= t < 38]
    assert np.mean(straight) < 0.2 and np.mean(turning) > 0.6, (np.mean(straight), np.mean(turning))
    assert np.mean([r for t, r in rate_est.items() if 33 <= t < 38]) > 0.2
    assert max(abs(r) for t, r in rate_est.items() if t >= 45) < 0.05


# ------------------------------------------------------------------ fusion with every model

@pytest.mark.parametrize("kind", sorted(MODEL_CONFIGS))
def test_decentralised_pictures_agree_after_fusion_with_every_model(kind):
    rng = np.random.default_rng(2)
    truth = np.array([[0.0, 0.0], [80.0, 0.0], [40.0, 60.0]])
    cfg = TrackerConfig(model=MODEL_CONFIGS[kind]())
    boats = [MultiTargetTracker(cfg), MultiTargetTracker(cfg)]
    for k in range(20):
        t = k * 500_000
        boats[0].process(t, [_batch(t, truth[:2] + rng.normal(0, 1, (2, 2)), boat=(0, 0), radius=90)])
        boats[1].process(t, [_batch(t, truth[1:] + rng.normal(0, 1, (2, 2)), boat=(60, 30), radius=60)])
    (_, xa, Pa), (_, xb, Pb) = boats[0].confirmed(), boats[1].confirmed()
    xa, Pa, xb, Pb = xa[:, :4], Pa[:, :4, :4], xb[:, :4], Pb[:, :4, :4]
    fa = fuse_pictures(xa, Pa, [(xb, Pb)], boats[0].threshold)
    fb = fuse_pictures(xb, Pb, [(xa, Pa)], boats[0].threshold)
    assert len(fa[0]) == len(fb[0]) == 3
    assert gospa(fa[0][:, :2], fb[0][:, :2], c=10.0).distance < 2.0
    assert gospa(truth, fa[0][:, :2], c=10.0).missed == 0


# ------------------------------------------------------------------ small and large paths

def _fleet_scans(seed, boats=9, targets=12, scans=60, clutter=1.0, radius=50.0):
    """Boats on a 3x3 grid 60 m apart, targets crossing the area, pd 0.9, sigma 2 m."""
    rng = np.random.default_rng(seed)
    grid = (np.arange(3) - 1) * 60.0
    boat = np.array([(a, b) for a in grid for b in grid])[:boats]
    pos = rng.uniform(-90, 90, (targets, 2))
    vel = rng.normal(0, 1.0, (targets, 2))
    out = []
    for k in range(scans):
        pos = pos + vel * 0.5
        batches = []
        for s, b in enumerate(boat):
            near = np.linalg.norm(pos - b, axis=1) <= radius
            seen = pos[near & (rng.random(targets) < 0.9)]
            n = rng.poisson(clutter)
            r, a = radius * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
            z = np.vstack([seen + rng.normal(0, 2.0, seen.shape), b + np.stack([r * np.cos(a), r * np.sin(a)], 1)])
            batches.append(_batch(k * 500_000, z[rng.permutation(len(z))], sigma=2.0, boat=tuple(b), radius=radius,
                                  sysid=s + 1))
        out.append((k * 500_000, batches))
    return out


@pytest.mark.parametrize("association", sorted(ASSOCIATION_CONFIGS))
def test_small_problem_paths_give_the_same_results_as_the_vectorised_ones(association, monkeypatch):
    """Brute-force pairs, union-find and dense coverage (small scans) against the sweep and
    scipy's components (forced for every scan): identical tracks, bit for bit."""
    import swarm_planner.tracking.clusters as clusters
    import swarm_planner.tracking.gating as gating
    import swarm_planner.tracking.tracker as tracker

    cfg = TrackerConfig(association=ASSOCIATION_CONFIGS[association]())
    data = _fleet_scans(5)

    def run():
        tr = MultiTargetTracker(cfg, SENSOR)
        out = []
        for t_us, batches in data:
            tr.process(t_us, batches)
            out.append((tr.tracks.ids.copy(), tr.tracks.x.copy(), tr.tracks.P.copy()))
        return out

    small = run()
    for module in (gating, tracker):
        monkeypatch.setattr(module, "COMPILED_PAIRS", 0)
    monkeypatch.setattr(clusters, "SMALL_EDGES", -1)
    large = run()
    assert sum(len(ids) for ids, _, _ in small) > 500
    for (ia, xa, Pa), (ib, xb, Pb) in zip(small, large):
        assert np.array_equal(ia, ib) and np.array_equal(xa, xb) and np.array_equal(Pa, Pb)
