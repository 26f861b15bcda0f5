"""Tracker roles against filterpy, the lifecycle, fusion and the metrics."""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from bridge.payload import DetectionBatch, MeasurementModel
from swarm_planner.tracking import gating
from swarm_planner.tracking.deleter import MissesOrSigmaConfig, MissesOrSigmaDeleter
from swarm_planner.tracking.fusion import covariance_intersection, fuse_pictures
from swarm_planner.tracking.gating import (
    ball_pairs,
    gate_radii,
    gate_threshold,
    mahalanobis_sq,
    pair_mahalanobis_sq,
    pairs_within_one_set,
)
from swarm_planner.tracking.initiator import MOfNConfig, MOfNInitiator
from swarm_planner.tracking.kalman import inverse, predict, update_many, update_one
from swarm_planner.tracking.measurement import position_measurements
from swarm_planner.tracking.metrics import TrackScorer, gospa, ospa
from swarm_planner.tracking.models import CoordinatedTurnModel, LinearMotionModel, congruence
from swarm_planner.tracking.tracker import MultiTargetTracker, TrackerConfig
from swarm_planner.tracking.tracks import TrackTable

CV = LinearMotionModel(1, 0.05)


def _filterpy(x, P, q, dt):
    """filterpy's CV filter in our state order [n, e, vn, ve]."""
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x, kf.P = x.copy(), P.copy()
    kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    qa = Q_continuous_white_noise(2, dt, q)
    kf.Q = np.zeros((4, 4))
    for a in range(2):
        kf.Q[np.ix_([a, a + 2], [a, a + 2])] = qa
    kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0.0]])
    return kf


def _spd(draw_seed, dim, scale):
    a = np.random.default_rng(draw_seed).normal(0, scale, (dim, dim))
    return a @ a.T + np.eye(dim) * scale * 0.1


@settings(max_examples=60)
@given(st.integers(0, 10_000), st.floats(0.01, 3.0), st.floats(0.001, 2.0), st.integers(1, 3))
def test_batch_filter_matches_filterpy(seed, dt, q, k):
    rng = np.random.default_rng(seed)
    model = LinearMotionModel(1, q)
    x = rng.normal(0, 10, (1, 4))
    P = _spd(seed, 4, 3.0)[None]
    zs = rng.normal(0, 10, (k, 2))
    Rs = np.stack([_spd(seed + i + 1, 2, 2.0) for i in range(k)])
    kf = _filterpy(x[0], P[0], q, dt)
    kf.predict()
    xp, Pp = predict(model, x, P, dt)
    assert np.allclose(xp[0], kf.x, atol=1e-9, rtol=0) and np.allclose(Pp[0], kf.P, atol=1e-9, rtol=0)
    x1, P1 = update_one(model, xp, Pp, zs[:1], Rs[:1])
    kf1 = _filterpy(kf.x, kf.P, q, dt)
    kf1.update(zs[0], R=Rs[0])
    assert np.allclose(x1[0], kf1.x, atol=1e-9) and np.allclose(P1[0], kf1.P, atol=1e-9)
    for i in range(k):
        kf.update(zs[i], R=Rs[i])
    xm, Pm = update_many(xp, Pp, np.zeros(k, dtype=int), zs, Rs)
    assert np.allclose(xm[0], kf.x, atol=1e-7 * max(1, np.abs(kf.x).max()))
    assert np.allclose(Pm[0], kf.P, atol=1e-9 * max(1, np.abs(kf.P).max()) + 1e-9)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.lists(st.integers(0, 4), min_size=1, max_size=9))
def test_update_many_in_any_order_is_each_tracks_sequential_updates(seed, track_of):
    """Measurements for any tracks, repeated and out of order (GNN's pairs over several
    boats): each track ends as filterpy-style updates one measurement at a time leave it,
    and tracks no measurement names are untouched."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 10, (5, 4))
    P = np.stack([_spd(seed + t, 4, 3.0) for t in range(5)])
    track_of = np.array(track_of)
    z = rng.normal(0, 10, (len(track_of), 2))
    R = np.stack([_spd(seed + 100 + i, 2, 2.0) for i in range(len(track_of))])
    got_x, got_P = update_many(x, P, track_of, z, R)
    for t in range(5):
        want_x, want_P = x[t:t + 1], P[t:t + 1]
        for k in np.flatnonzero(track_of == t):
            want_x, want_P = update_one(CV, want_x, want_P, z[k:k + 1], R[k:k + 1])
        scale = max(1.0, np.abs(want_x).max(), np.abs(want_P).max())
        assert np.allclose(got_x[t], want_x[0], atol=1e-7 * scale, rtol=0)
        assert np.allclose(got_P[t], want_P[0], atol=1e-9 * scale, rtol=0)
        if t not in track_of:
            assert np.array_equal(got_x[t], x[t]) and np.array_equal(got_P[t], P[t])


def _batch(t_us, z, sigma=1.0, boat=(0.0, 0.0), radius=1e4, sysid=1):
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    return DetectionBatch(sysid, t_us, boat[0], boat[1], MeasurementModel.POSITION_NE, z,
                          np.repeat(np.eye(2)[None] * sigma ** 2, len(z), 0), radius)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 1000), st.floats(0.3, 5.0))
def test_a_single_target_converges_and_its_covariance_stays_spd(seed, sigma):
    rng = np.random.default_rng(seed)
    tr = MultiTargetTracker(TrackerConfig(deleter=MissesOrSigmaConfig(max_position_sigma_m=1e3)))
    v = np.array([1.0, -0.5])
    for k in range(80):
        truth = np.array([10.0, 20.0]) + v * k * 0.5
        tr.process(k * 500_000, [_batch(k * 500_000, truth + rng.normal(0, sigma, 2), sigma)])
        for P in tr.tracks.P:
            assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    ids, x, P = tr.confirmed()
    assert len(ids) == 1
    assert np.linalg.norm(x[0, :2] - truth) < 3 * sigma
    assert np.linalg.norm(x[0, 2:] - v) < 0.5 + sigma * 0.3


def test_filter_consistency_nees_and_nis_within_chi_square_bounds():
    runs, steps, dt, sigma = 60, 40, 0.5, 1.5  # CV has q = 0.05
    F, Q = CV.F(dt), CV.Q(dt)
    nees, nis = np.zeros(steps), np.zeros(steps)
    for r in range(runs):
        rng = np.random.default_rng(r)
        truth = np.r_[0.0, 0.0, rng.normal(0, 2.0, 2)]  # drawn from the prior the filter starts with
        x = np.r_[truth[:2] + rng.normal(0, sigma, 2), 0.0, 0.0][None]
        P = np.diag([sigma ** 2, sigma ** 2, 4.0, 4.0])[None]
        R = np.eye(2)[None] * sigma ** 2
        for k in range(steps):
            truth = F @ truth + rng.multivariate_normal(np.zeros(4), Q)
            x, P = predict(CV, x, P, dt)
            z = truth[:2] + rng.normal(0, sigma, 2)
            y, S = z - x[0, :2], P[0, :2, :2] + R[0]
            nis[k] += y @ np.linalg.solve(S, y)
            x, P = update_one(CV, x, P, z[None], R)
            e = truth - x[0]
            nees[k] += e @ np.linalg.solve(P[0], e)
    lo4, hi4 = stats.chi2.ppf([0.005, 0.995], 4 * runs * steps) / (runs * steps)
    lo2, hi2 = stats.chi2.ppf([0.005, 0.995], 2 * runs * steps) / (runs * steps)
    assert lo4 < nees.sum() / (runs * steps) < hi4
    assert lo2 < nis.sum() / (runs * steps) < hi2


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 7), st.sampled_from([2, 4]), st.booleans())
def test_stack_inverse_is_linalg_inv_bit_for_bit_repeated_or_not(seed, k, dim, repeated):
    """`inverse` remembers the inverse of a repeated matrix: the same numbers as
    np.linalg.inv, for every stack size, read-only so that no caller can spoil what it keeps."""
    rng = np.random.default_rng(seed)
    one = _spd(seed, dim, 3.0)
    A = np.repeat(one[None], k, axis=0) if repeated else np.array([_spd(seed + i, dim, 3.0) for i in range(k)]).reshape(k, dim, dim)
    if k > 1 and rng.random() < 0.3:  # one entry off the repeat: not the repeated path
        A[rng.integers(k), 0, 0] += 1e-9
    for _ in range(2):  # computed, then remembered
        got = inverse(A)
        assert got.shape == A.shape and not got.flags.writeable
        assert np.array_equal(got, np.linalg.inv(A))


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 40), st.sampled_from(["cv", "ca", "cv_turn", "ct"]),
       st.floats(0.001, 5.0))
def test_model_predictions_are_numpys_matrix_products_bit_for_bit(seed, n_tracks, kind, dt):
    """The compiled F P F^T + Q chains its fused multiply-adds as BLAS does: the tracker's
    numbers are numpy's `F @ P @ F.T + Q`, byte for byte (signs of zero included)."""
    rng = np.random.default_rng(seed)
    model = CoordinatedTurnModel(0.3, 0.01, 0.1) if kind == "ct" else \
        LinearMotionModel(2 if kind == "ca" else 1, 0.3, 0.1 if kind == "cv_turn" else None)
    x = rng.normal(size=(n_tracks, model.dim)) * rng.choice([1.0, 100.0])
    x[:, -1] *= 0.3  # turn rates of a few tenths of a rad/s
    A = rng.normal(size=(n_tracks, model.dim, model.dim))
    P = A @ A.transpose(0, 2, 1)
    P[:, 0, 1] = P[:, 1, 0] = 0.0  # exact zeros in the products too
    if kind == "ct":
        F, Q = model.transition(x, dt)[1], model.Q(dt)
        expected = F @ P @ np.swapaxes(F, 1, 2) + Q
    else:
        F, Q = model.FQ(dt)
        F = F[None]
        expected = F[0] @ P @ F[0].T + Q
    got = congruence(F, P, Q)
    assert got.shape == expected.shape and got.tobytes() == expected.tobytes()
    strided = np.stack([P, P], axis=1)[:, 1]  # an IMM's mode, a view into its stack
    assert congruence(F, strided, Q).tobytes() == expected.tobytes()


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 30), st.integers(1, 6), st.floats(0.5, 40.0))
def test_lifecycle_masks_are_their_rules_track_by_track(seed, n_tracks, limit, sigma_limit_m):
    """M-of-N's confirmed and abandoned, the deleter's lost (misses or a wide position
    sigma) and the table's keep, each against its rule written as array expressions."""
    rng = np.random.default_rng(seed)
    tr = TrackTable(4)
    A = rng.normal(size=(n_tracks, 4, 4)) * rng.uniform(0.1, 30.0, size=(n_tracks, 1, 1))
    tr.add(rng.normal(size=(n_tracks, 4)), A @ A.transpose(0, 2, 1), 0)
    tr.life[:, 2:5] = rng.integers(0, 8, size=(n_tracks, 3))  # hit counts, opportunities, misses
    tr.confirmed = rng.random(n_tracks) < 0.5
    initiator = MOfNInitiator(MOfNConfig(confirm_m=limit, confirm_n=max(limit, 4)))
    deleter = MissesOrSigmaDeleter(MissesOrSigmaConfig(delete_after_misses=limit, max_position_sigma_m=sigma_limit_m))
    tentative = ~tr.confirmed
    assert np.array_equal(initiator.confirmed(tr), tentative & (tr.hit_count >= limit))
    assert np.array_equal(initiator.abandoned(tr), tentative & (tr.opportunities >= max(limit, 4)))
    sigma_m = np.sqrt(np.linalg.eigvalsh(tr.P[:, :2, :2])[:, -1]) if n_tracks else np.zeros(0)
    lost = deleter.deleted(tr)
    clear = np.abs(sigma_m - sigma_limit_m) > 1e-9 * sigma_limit_m  # eigvalsh's rounding aside
    assert np.array_equal(lost[clear], ((tr.confirmed & (tr.misses >= limit)) | (sigma_m > sigma_limit_m))[clear])
    keep = rng.random(n_tracks) < 0.6
    before = (tr.life.copy(), tr.x.copy(), tr.P.copy(), tr.confirmed.copy())
    tr.keep(keep)
    for got, was in zip((tr.life, tr.x, tr.P, tr.confirmed), before):
        assert np.array_equal(got, was[keep])


@pytest.mark.parametrize("p", [0.5, 0.9, 0.95, 0.99, 0.999, 0.9999])
@pytest.mark.parametrize("dof", [1, 2, 3, 4])
def test_gate_threshold_is_the_chi_square_quantile(p, dof):
    assert gate_threshold(p, dof) == stats.chi2.ppf(p, dof)


def _covariances(rng, k: int) -> np.ndarray:
    """k 2x2 covariances from sub-metre to tens of metres, some long and thin, any axis."""
    sigma = np.exp(rng.uniform(np.log(0.3), np.log(30.0), (k, 2)))
    a = rng.uniform(0, np.pi, k)
    rot = np.stack([np.stack([np.cos(a), -np.sin(a)], -1), np.stack([np.sin(a), np.cos(a)], -1)], -2)
    return rot @ (sigma[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(rot, 1, 2)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 60), st.integers(0, 120), st.floats(1.0, 300.0),
       st.sampled_from(["spread", "north-south line", "east-west line"]))
def test_ball_pairs_are_the_pairs_within_each_rows_radius_row_major(seed, n_a, n_b, side_m, layout):
    """The pairs brute force finds, in row-major order, for points spread out or strung
    along either axis, some exactly on a ball's edge."""
    rng = np.random.default_rng(seed)
    pa, pb = rng.uniform(0, side_m, (n_a, 2)), rng.uniform(0, side_m, (n_b, 2))
    if layout != "spread":  # a line abreast: one coordinate (almost) shared
        axis = 1 if layout == "north-south line" else 0
        pa[:, axis], pb[:, axis] = 7.0, 7.0 + rng.uniform(0, 1e-3, n_b)
    if n_a and n_b and rng.random() < 0.5:  # points exactly on a ball's edge
        pb[0] = pa[0] + [3.0, 4.0]
        pb[1:3] = pa[0] + np.array([[5.0, 0.0], [0.0, -5.0]])[:n_b - 1]  # 5 m along one axis
    radius = rng.choice([0.0, 5.0, 20.0, side_m], n_a)
    d2 = ((pa[:, None, :] - pb[None, :, :]) ** 2).sum(-1)
    want_i, want_j = np.nonzero(d2 <= radius[:, None] ** 2) if n_a and n_b else (np.zeros(0), np.zeros(0))
    for cap in (gating.SWEEP_MAX_CANDIDATES, 0):  # the sweep, then the cKDTree it gives way to
        with mock.patch.object(gating, "SWEEP_MAX_CANDIDATES", cap):
            i, j = ball_pairs(pa, pb, radius)
        assert np.array_equal(i, want_i) and np.array_equal(j, want_j)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 150), st.integers(1, 60), st.booleans())
def test_covered_tracks_are_those_inside_some_boats_disc_small_or_large(seed, n_tracks, n_boats, on_edge):
    """A track counts as seen by the scan (a miss if not detected) when it lies in some
    batch's sensed disc, edge included: brute force's answer, whether the tracks and boats
    are few (every pair) or many (`ball_pairs`)."""
    from swarm_planner.tracking.measurement import Scan
    from swarm_planner.tracking.tracker import _covered
    rng = np.random.default_rng(seed)
    pos, boats = rng.uniform(0, 400, (n_tracks, 2)), rng.uniform(0, 400, (n_boats, 2))
    radius = rng.choice([0.0, 10.0, 50.0], n_boats)
    if on_edge and n_tracks:
        pos[0] = boats[0] + [0.6 * radius[0], 0.8 * radius[0]]
    scan = Scan(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0, dtype=int), boats, radius)
    d2 = ((pos[:, None, :] - boats[None, :, :]) ** 2).sum(-1)
    assert np.array_equal(_covered(pos, scan), (d2 <= radius[None, :] ** 2).any(axis=1))


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 30), st.integers(1, 30))
def test_every_gated_pair_lies_within_its_tracks_radius_and_every_duplicate_candidate_is_found(seed, n_t, n_d):
    """The per-track bounds the large-problem paths search within: every pair that gates
    (detections against tracks, and tracks against each other for the duplicate test) is
    inside the bound, whatever the mix of narrow and wide, round and thin covariances."""
    rng = np.random.default_rng(seed)
    threshold = gate_threshold(0.999)
    pos, P = rng.uniform(0, 150, (n_t, 2)), _covariances(rng, n_t)
    z, R = rng.uniform(0, 150, (n_d, 2)), _covariances(rng, n_d)
    ti, di = np.nonzero(mahalanobis_sq(pos, P, z, R) < threshold)
    dist = np.hypot(*(z[di] - pos[ti]).T)
    assert np.all(dist <= gate_radii(threshold, P, R)[ti])
    a, b = np.nonzero(np.triu(mahalanobis_sq(pos, P, pos, P) < threshold, 1))
    i, j = pairs_within_one_set(pos, P, threshold)
    assert np.all(i < j) and np.all(np.diff(i * n_t + j) > 0)  # each pair once, row-major
    assert set(zip(a.tolist(), b.tolist())) <= set(zip(i.tolist(), j.tolist()))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 12), st.integers(1, 12), st.booleans())
def test_dense_and_compiled_gating_distances_are_each_pairs_bit_for_bit_shared_covariance_or_not(seed, n_t, n_d, shared):
    """The dense d^2 matrix (which takes S per track when every detection has the same
    covariance) and the compiled gates (two sets, and pairs within one set of different
    groups) against each pair's own d^2: the same numbers and pairs, bit for bit."""
    rng = np.random.default_rng(seed)
    pos, P = rng.uniform(0, 150, (n_t, 2)), _covariances(rng, n_t)
    z = rng.uniform(0, 150, (n_d, 2))
    R = np.repeat(_covariances(rng, 1), n_d, axis=0) if shared else _covariances(rng, n_d)
    ti, di = np.divmod(np.arange(n_t * n_d), n_d)
    want = pair_mahalanobis_sq(pos[ti], P[ti], z[di], R[di]).reshape(n_t, n_d)
    assert np.array_equal(mahalanobis_sq(pos, P, z, R), want)
    gi, gj, d2 = gating.gated_pairs(pos, P, z, R, 10.0)  # compiled, every pair tried
    inside = want < 10.0
    assert np.array_equal(gi * n_d + gj, np.flatnonzero(inside)) and np.array_equal(d2, want[inside])
    group = rng.integers(0, 3, n_t)
    oi, oj = gating.gated_pairs_within_one_set(pos, P, 10.0, group)
    a, b = np.divmod(np.arange(n_t * n_t), n_t)
    close = (a < b) & (group[a] != group[b]) & (pair_mahalanobis_sq(pos[a], P[a], pos[b], P[b]) < 10.0)
    assert np.array_equal(oi * n_t + oj, np.flatnonzero(close))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(2, 90))
def test_duplicates_are_every_close_pair_taken_in_order_small_or_large(seed, n):
    """The duplicate test (dense below 65 tracks, ball queries above) drops what comparing
    every pair in row-major order drops: of each pair within the position gate not already
    settled, the tentative or younger track."""
    from swarm_planner.tracking.deleter import MissesOrSigmaDeleter
    from swarm_planner.tracking.tracks import TrackTable

    rng = np.random.default_rng(seed)
    tracks = TrackTable(4)
    P = np.zeros((n, 4, 4))
    P[:, :2, :2] = _covariances(rng, n)
    P[:, 2, 2] = P[:, 3, 3] = 1.0
    x = np.zeros((n, 4))
    x[:, :2] = rng.uniform(0, 40 + 3 * n, (n, 2))
    tracks.add(x, P, 0)
    tracks.confirmed[:] = rng.random(n) < 0.5
    deleter = MissesOrSigmaDeleter()
    want = np.zeros(n, dtype=bool)
    for a in range(n):
        for b in range(a + 1, n):
            d2 = pair_mahalanobis_sq(x[a:a + 1, :2], P[a:a + 1, :2, :2], x[b:b + 1, :2], P[b:b + 1, :2, :2])[0]
            if d2 < deleter.threshold and not (want[a] or want[b]):
                keep_a = (tracks.confirmed[a], -tracks.ids[a]) >= (tracks.confirmed[b], -tracks.ids[b])
                want[b if keep_a else a] = True
    assert np.array_equal(deleter.duplicates(tracks), want)


def test_gating_rejects_an_outlier():
    tr = MultiTargetTracker()
    for k in range(6):
        tr.process(k * 500_000, [_batch(k * 500_000, [k * 0.5, 0.0])])
    before = tr.tracks.x[0].copy()
    tr.process(6 * 500_000, [_batch(6 * 500_000, [3.0 + 60.0, 0.0])])  # 60 sigma away
    assert abs(tr.tracks.x[0, 0] - (before[0] + 0.5 * before[2])) < 1e-6  # predicted only
    assert len(tr.tracks) == 2 and not tr.tracks.confirmed[1]  # the outlier starts a tentative track


def test_two_crossing_targets_keep_their_ids_at_15_m_separation():
    rng = np.random.default_rng(3)
    tr = MultiTargetTracker()
    scorer = TrackScorer(c=20.0)
    for k in range(120):
        t = k * 0.5
        a = np.array([-60.0 + 1.0 * t, 7.5])
        b = np.array([60.0 - 1.0 * t, -7.5])
        truth = np.stack([a, b])
        tr.process(int(t * 1e6), [_batch(int(t * 1e6), truth + rng.normal(0, 1.0, truth.shape))])
        ids, x, _ = tr.confirmed()
        if k > 10:
            scorer.score(int(t * 1e6), np.array([0, 1]), truth, ids, x[:, :2])
    assert scorer.switches == 0
    assert len(tr.confirmed()[0]) == 2


def test_clutter_at_half_an_alarm_per_scan_confirms_no_false_track():
    rng = np.random.default_rng(11)
    tr = MultiTargetTracker()
    for k in range(400):
        n = rng.poisson(0.5)
        r, b = 100 * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
        z = np.stack([r * np.cos(b), r * np.sin(b)], axis=1)
        tr.process(k * 500_000, [_batch(k * 500_000, z, radius=100.0)])
    assert tr.counters.tracks_started > 100 and tr.counters.tracks_confirmed == 0


def test_a_target_that_stops_being_seen_is_deleted_in_coverage_and_out_of_it():
    tr = MultiTargetTracker()
    for k in range(10):
        tr.process(k * 500_000, [_batch(k * 500_000, [5.0, 5.0], radius=50.0)])
    assert len(tr.confirmed()[0]) == 1
    for k in range(10, 15):  # still inside the disc, no detections: misses
        tr.process(k * 500_000, [_batch(k * 500_000, np.zeros((0, 2)), radius=50.0)])
    assert len(tr.tracks) == 0
    tr2 = MultiTargetTracker()
    for k in range(10):
        tr2.process(k * 500_000, [_batch(k * 500_000, [5.0, 5.0], radius=50.0)])
    k = 10
    while len(tr2.tracks) and k < 2000:  # the sensing boat is far away now: no misses, sigma grows
        tr2.process(k * 500_000, [_batch(k * 500_000, np.zeros((0, 2)), boat=(1e4, 0.0), radius=50.0)])
        k += 1
    assert len(tr2.tracks) == 0 and k > 15


def test_several_boats_seeing_a_new_target_start_one_track():
    tr = MultiTargetTracker()
    for k in range(8):
        t = k * 500_000
        tr.process(t, [_batch(t, [10.0 + d, 0.0], sysid=s) for s, d in ((1, 0.3), (2, -0.4), (3, 0.1))])
    assert len(tr.tracks) == 1 and tr.tracks.confirmed[0]


def test_out_of_sequence_batches_are_dropped_and_late_ones_reordered_within_the_window():
    tr = MultiTargetTracker(TrackerConfig(reorder_window_s=0.4))
    tr.add(_batch(1_000_000, [0.0, 0.0]))
    tr.add(_batch(800_000, [0.0, 0.0]))  # late but inside the window
    tr.step(1_500_000)
    assert tr.counters.scans == 2 and tr.time_us == 1_000_000
    tr.add(_batch(900_000, [0.0, 0.0]))  # older than what was processed
    tr.step(2_000_000)
    assert tr.counters.out_of_sequence == 1 and tr.counters.scans == 2


def test_range_bearing_detections_convert_with_the_jacobian():
    b = DetectionBatch(1, 0, 10.0, -5.0, MeasurementModel.RANGE_BEARING, np.array([[100.0, math.pi / 2]]),
                       np.diag([4.0, 1e-4])[None], 200.0)
    z, R = position_measurements(b)
    assert z[0] == pytest.approx([10.0, 95.0])
    assert R[0] == pytest.approx(np.diag([100.0 ** 2 * 1e-4, 4.0]))


def test_covariance_intersection_is_consistent_and_no_worse_than_either_input():
    rng = np.random.default_rng(5)
    Pa, Pb = np.diag([4.0, 1.0]), np.diag([1.0, 4.0])
    nees = []
    for _ in range(4000):
        common = rng.normal(0, 1.0, 2)  # correlated part the fusion does not know of
        ea = common * np.sqrt([3.0, 0.5]) + rng.normal(0, 1, 2) * np.sqrt([1.0, 0.5])
        eb = common * np.sqrt([0.5, 3.0]) + rng.normal(0, 1, 2) * np.sqrt([0.5, 1.0])
        x, P, w = covariance_intersection(ea, Pa, eb, Pb)
        nees.append(x @ np.linalg.solve(P, x))
    assert np.mean(nees) <= 2.0 * 1.05  # consistent: no smaller than the true error
    assert np.trace(P) <= min(np.trace(Pa), np.trace(Pb)) and 0 < w < 1
    assert np.trace(P) < min(np.trace(Pa), np.trace(Pb))


def test_decentralised_pictures_agree_after_fusion():
    rng = np.random.default_rng(2)
    truth = np.array([[0.0, 0.0], [80.0, 0.0], [40.0, 60.0]])
    boats = [MultiTargetTracker(), MultiTargetTracker()]
    for k in range(20):
        t = k * 500_000
        boats[0].process(t, [_batch(t, truth[:2] + rng.normal(0, 1, (2, 2)), boat=(0, 0), radius=90)])
        boats[1].process(t, [_batch(t, truth[1:] + rng.normal(0, 1, (2, 2)), boat=(60, 30), radius=60)])
    (_, xa, Pa), (_, xb, Pb) = boats[0].confirmed(), boats[1].confirmed()
    thr = boats[0].threshold
    fa = fuse_pictures(xa, Pa, [(xb, Pb)], thr)
    fb = fuse_pictures(xb, Pb, [(xa, Pa)], thr)
    assert len(fa[0]) == len(fb[0]) == 3
    assert gospa(fa[0][:, :2], fb[0][:, :2], c=10.0).distance < 2.0
    assert gospa(truth, fa[0][:, :2], c=10.0).missed == 0


def test_gospa_and_ospa_match_hand_computed_examples():
    truth = np.array([[0.0, 0.0], [10.0, 0.0]])
    est = np.array([[0.0, 3.0], [100.0, 100.0], [50.0, 50.0]])
    g = gospa(truth, est, c=5.0, p=2)
    # (0,0)-(0,3): 9; truth (10,0) missed; two false: 25/2 * (1 + 2)
    assert (g.localisation, g.missed, g.false) == (9.0, 1, 2)
    assert g.distance == pytest.approx(math.sqrt(9 + 12.5 * 3))
    assert ospa(truth, est, c=5.0, p=2) == pytest.approx(math.sqrt((9 + 25 + 25) / 3))
    assert ospa(truth, truth, c=5.0) == 0.0 and gospa(np.zeros((0, 2)), np.zeros((0, 2)), 5.0).distance == 0.0
    assert ospa(truth, np.zeros((0, 2)), c=5.0) == 5.0
    assert gospa(truth, np.zeros((0, 2)), c=4.0, p=1).distance == pytest.approx(4.0)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([2, 4]))
def test_covariance_intersection_weight_minimises_the_trace(seed, d):
    rng = np.random.default_rng(seed)
    A, B = rng.normal(size=(d, d)), rng.normal(size=(d, d))
    Pa = A @ A.T + 0.05 * np.eye(d) * rng.uniform(0.1, 10)
    Pb = B @ B.T + 0.05 * np.eye(d) * rng.uniform(0.1, 10)
    xa, xb = rng.normal(size=d), rng.normal(size=d)
    x, P, w = covariance_intersection(xa, Pa, xb, Pb)
    Ia, Ib = np.linalg.inv(Pa), np.linalg.inv(Pb)
    grid = np.linspace(0.0, 1.0, 2001)
    traces = [np.trace(np.linalg.inv(u * Ia + (1 - u) * Ib)) for u in grid]
    assert np.trace(P) <= min(traces) * (1 + 1e-9) + 1e-12
    ref = np.linalg.inv(w * Ia + (1 - w) * Ib)
    assert np.allclose(P, ref, rtol=1e-6, atol=1e-9)
    assert np.allclose(x, ref @ (w * Ia @ xa + (1 - w) * Ib @ xb), rtol=1e-6, atol=1e-9)


def test_equal_covariances_are_weighed_evenly_and_a_degenerate_neighbour_track_is_left_out():
    P = np.diag([4.0, 1.0, 2.0, 2.0])
    x, Pf, w = covariance_intersection(np.zeros(4), P, np.ones(4), P)
    assert w == 0.5 and np.allclose(x, 0.5) and np.allclose(Pf, P)
    own_x, own_P = np.zeros((1, 4)), P[None]
    bad = np.zeros((2, 4, 4))
    bad[1] = np.diag([1.0, -1.0, 1.0, 1.0])  # passes decoding (diagonal is not all negative)...
    bad[1, 1, 1] = 1.0
    bad[1, 0, 1] = bad[1, 1, 0] = 2.0  # ...but is indefinite
    fx, fP = fuse_pictures(own_x, own_P, [(np.zeros((2, 4)), bad)], threshold=9.0)
    assert np.array_equal(fx, own_x) and np.array_equal(fP, own_P)


def _gnn_by_solver(track, det, group, d2):
    """The definition gnn_sparse must reproduce: per group, linear_sum_assignment with
    forbidden pairs at 1e12, pairs in track order."""
    from scipy.optimize import linear_sum_assignment
    out = []
    for g in np.unique(group):
        sel = group == g
        tu, ti = np.unique(track[sel], return_inverse=True)
        du, di = np.unique(det[sel], return_inverse=True)
        cost = np.full((len(tu), len(du)), 1e12)
        cost[ti, di] = d2[sel]
        r, c = linear_sum_assignment(cost)
        out += [(int(tu[i]), int(du[j])) for i, j in zip(r, c) if cost[i, j] < 1e12]
    return sorted(out)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 7), st.integers(1, 7), st.integers(1, 3), st.floats(0.1, 0.9))
def test_gnn_matches_one_assignment_solve_per_batch(seed, n_tracks, n_dets, n_groups, density):
    from swarm_planner.tracking.association import gnn_sparse
    rng = np.random.default_rng(seed)
    dets_group = rng.integers(0, n_groups, n_dets)
    gate = rng.random((n_tracks, n_dets)) < density
    track, det = np.nonzero(gate)
    d2 = rng.uniform(0, 13.8, len(track))
    rows, cols = gnn_sparse(track, det, dets_group[det], d2)
    assert sorted(zip(rows.tolist(), cols.tolist())) == _gnn_by_solver(track, det, dets_group[det], d2)


def test_gnn_over_a_huge_fleets_ids_needs_memory_for_its_pairs_only():
    """Track and batch numbers of a 10,000-boat scan: rivals are found among the pairs, not in
    a table of every track in every batch (4e10 counters here)."""
    from swarm_planner.tracking.association import gnn_sparse
    track = np.array([199_999, 199_999, 5, 150_000])
    det = np.array([0, 1, 1, 2])
    group = np.array([199_999, 199_999, 199_999, 3])
    rows, cols = gnn_sparse(track, det, group, np.array([4.0, 1.0, 2.0, 3.0]))
    assert sorted(zip(rows.tolist(), cols.tolist())) == _gnn_by_solver(track, det, group, np.array([4.0, 1.0, 2.0, 3.0]))


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 7), st.integers(0, 7), st.floats(0.0, 0.6))
def test_dense_gnn_matches_the_solver_with_and_without_contests(seed, n_rows, n_cols, density):
    """gnn (fusion's matching) takes uncontested gated pairs directly: the same pairs, in
    row order, as the solver on the gated rows and columns."""
    from scipy.optimize import linear_sum_assignment

    from swarm_planner.tracking.association import gnn
    rng = np.random.default_rng(seed)
    threshold = 9.0
    d2 = np.where(rng.random((n_rows, n_cols)) < density, rng.uniform(0, threshold, (n_rows, n_cols)),
                  rng.uniform(threshold, 100, (n_rows, n_cols)))
    rows, cols = gnn(d2, threshold)
    assert np.all(np.diff(rows) > 0)
    r0, c0 = np.flatnonzero((d2 < threshold).any(axis=1)), np.flatnonzero((d2 < threshold).any(axis=0))
    expected = []
    if r0.size:
        sub = np.where(d2[np.ix_(r0, c0)] < threshold, d2[np.ix_(r0, c0)], threshold * 1e3)
        r, c = linear_sum_assignment(sub)
        expected = [(int(r0[i]), int(c0[j])) for i, j in zip(r, c) if sub[i, j] < threshold]
    assert list(zip(rows.tolist(), cols.tolist())) == expected


def _picture(rng, n_tracks, spread_m=60.0):
    """Random [n, e, vn, ve] tracks with random SPD covariances."""
    x = np.c_[rng.uniform(-spread_m, spread_m, (n_tracks, 2)), rng.normal(0, 1, (n_tracks, 2))]
    a = rng.normal(0, 1.0, (n_tracks, 4, 4))
    P = a @ a.transpose(0, 2, 1) + np.eye(4) * rng.uniform(0.1, 3.0, (n_tracks, 1, 1))
    return x, P


def _fuse_one_by_one(x, P, others, threshold):
    """The fusion `fuse_many` batches, written plainly for one picture: neighbour after
    neighbour, its fusable tracks matched by gnn on the gating distances, matched pairs
    intersected, the rest appended."""
    from swarm_planner.tracking.association import gnn
    from swarm_planner.tracking.fusion import _positive_definite, covariance_intersection_many
    from swarm_planner.tracking.gating import mahalanobis_sq
    x, P = x.copy(), P.copy()
    for xo, Po in others:
        ok = _positive_definite(Po)
        xo, Po = xo[ok], Po[ok]
        if not len(xo):
            continue
        if not len(x):
            x, P = xo.copy(), Po.copy()
            continue
        rows, cols = gnn(mahalanobis_sq(x[:, :2], P[:, :2, :2], xo[:, :2], Po[:, :2, :2]), threshold)
        if len(rows):
            x[rows], P[rows], _ = covariance_intersection_many(x[rows], P[rows], xo[cols], Po[cols])
        rest = np.ones(len(xo), dtype=bool)
        rest[cols] = False
        x, P = np.concatenate([x, xo[rest]]), np.concatenate([P, Po[rest]])
    return x, P


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.integers(0, 5))
def test_fusing_several_pictures_at_once_gives_each_the_picture_it_gets_alone(seed, n_pictures, n_neighbours):
    """fuse_many batches the pictures' matching, CI and checks; every result is bit-for-bit
    what the plain one-picture fusion gives (neighbours matched, contested, unmatched,
    non-PD, empty, shared by several pictures), and fuse_pictures is fuse_many of one."""
    from swarm_planner.tracking.fusion import fuse_many
    rng = np.random.default_rng(seed)
    pictures = []
    for _ in range(n_pictures):
        own = _picture(rng, int(rng.integers(0, 6)))
        others = []
        for _ in range(int(rng.integers(0, n_neighbours + 1))):
            if pictures and pictures[-1][2] and rng.random() < 0.3:  # the same neighbour's batch as the last picture's
                others.append(pictures[-1][2][min(len(others), len(pictures[-1][2]) - 1)])
                continue
            xo, Po = _picture(rng, int(rng.integers(0, 6)))
            if len(xo) and rng.random() < 0.3:  # one of its tracks cannot be fused
                Po[0] = -Po[0]
            if len(own[0]) and len(xo) and rng.random() < 0.7:  # near-duplicates of own tracks
                m = min(len(xo), len(own[0]))
                xo[:m] = own[0][:m] + rng.normal(0, 0.5, (m, 4))
                Po[:m] = own[1][:m] * rng.uniform(0.5, 2.0)
                if m > 1 and rng.random() < 0.5:  # two of them near one own track: a contest
                    xo[1] = own[0][0] + rng.normal(0, 0.5, 4)
            others.append((xo, Po))
        pictures.append((own[0], own[1], others))
    together = fuse_many(pictures, 9.21)
    assert len(together) == len(pictures)
    for (x, P, others), (xt, Pt) in zip(pictures, together):
        xa, Pa = _fuse_one_by_one(x, P, others, 9.21)
        assert np.array_equal(xa, xt) and np.array_equal(Pa, Pt)
        xs, Ps = fuse_pictures(x, P, others, 9.21)
        assert np.array_equal(xs, xt) and np.array_equal(Ps, Pt)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5))
def test_ci_weights_of_groups_batched_equal_each_group_alone(seed, n_groups):
    from swarm_planner.tracking.fusion import ci_weights
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 4, n_groups)
    c = rng.uniform(0, 2, (sizes.sum(), 4))
    g = rng.uniform(-0.9, 3.0, (sizes.sum(), 4)) * (rng.random((sizes.sum(), 1)) < 0.9)  # some rows flat
    group = np.repeat(np.arange(n_groups), sizes)
    alone = np.concatenate([ci_weights(c[group == k], g[group == k]) for k in range(n_groups)])
    assert np.array_equal(ci_weights(c, g, group), alone)
    assert np.all((alone >= 0) & (alone <= 1))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.tuples(st.integers(1, 6), st.integers(1, 6)), min_size=1, max_size=5))
def test_batched_fusion_distances_are_the_gating_distances_bit_for_bit(seed, shapes):
    """The grids of pairs fuse_many computes its distances on: each picture's rows of the
    table against its neighbour's tracks, row-major, the same d^2 as gating's dense matrix."""
    from swarm_planner.tracking.fusion import _grids
    rng = np.random.default_rng(seed)
    own = [_picture(rng, t) for t, _ in shapes]
    theirs = [_picture(rng, d) for _, d in shapes]
    order = rng.permutation(len(shapes))  # the table's pictures in any order
    X, P = np.concatenate([own[g][0] for g in order]), np.concatenate([own[g][1] for g in order])
    row_start = np.empty(len(shapes), dtype=int)
    row_start[order] = np.cumsum([shapes[g][0] for g in order]) - [shapes[g][0] for g in order]
    XB, PB = np.concatenate([x for x, _ in theirs]), np.concatenate([p for _, p in theirs])
    rows, cols = np.array([t for t, _ in shapes]), np.array([d for _, d in shapes])
    i, j, grid, start = _grids(row_start, rows, cols)
    d2 = pair_mahalanobis_sq(X[i, :2], P[i, :2, :2], XB[j, :2], PB[j, :2, :2])
    for g, ((x, Pg), (xo, Po)) in enumerate(zip(own, theirs)):
        assert np.all(grid[start[g]:start[g] + rows[g] * cols[g]] == g)
        got = d2[start[g]:start[g] + rows[g] * cols[g]].reshape(rows[g], cols[g])
        assert np.array_equal(got, mahalanobis_sq(x[:, :2], Pg[:, :2, :2], xo[:, :2], Po[:, :2, :2]))
