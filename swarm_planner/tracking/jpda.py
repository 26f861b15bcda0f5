"""Joint probabilistic data association (Fortmann, Bar-Shalom and Scheffe 1983).

A joint event assigns each track at most one detection of a batch and each detection at most
one track; the rest are missed tracks and clutter. With detection probability pd_i, gate
probability P_G and clutter density lambda (per m^2), an event's probability is

    p(event) ~ prod_{i assigned j} pd_i N(z_j; Hx_i, S_ij) / lambda  *  prod_{i missed} (1 - pd_i P_G)

(Stone Soup's PDAHypothesiser weights), and the marginal beta_ij = p(i takes j) sums it over
the events. Each track's posterior is the mixture of its prediction (beta_i0) and its
detection updates (beta_ij), moment-matched (Stone Soup's MultiTargetMixtureTracker). A
detection is used - it will not start a track - and a track is hit when some beta_ij exceeds
the track's beta_i0, as in Stone Soup.

Per batch: the gated pairs split into clusters (connected components of tracks and
detections). Dividing each track's weights by its miss weight, w_ij = L_ij / (1 - pd_i P_G):

- a cluster with one track is PDA: beta_ij = w_ij / (1 + sum_j w_ij);
- a cluster with one detection: beta_ij = w_ij / (1 + sum_i w_ij);
- otherwise, if the cluster has at most `exact_max_events` joint events by the bound
  prod_i (1 + candidates_i) (default 1000: e.g. four tracks with four candidates each, or
  nine tracks with one each), the events are enumerated exactly;
- larger clusters get loopy belief propagation (Williams and Lau 2014): messages
  mu_ij = w_ij / (1 + sum_{j' != j} w_ij' nu_ij'), nu_ij = 1 / (1 + sum_{i' != i} mu_i'j)
  iterated to a fixed point, beta_ij = w_ij nu_ij / (1 + sum_j' w_ij' nu_ij'). It is exact
  on clusters without cycles and close on the others (tested against enumeration).

Confirmed tracks associate first; tentative tracks then share what they left, so a clutter
track starting next to a target does not draw probability from the target's track (Stone
Soup's initiator likewise holds tentative tracks apart, on the detections the tracks left).

Several boats' batches in one scan are taken one sensor after another, in sysid order, each
on the estimates the previous ones left (sequential multi-sensor JPDA): candidate pairs are
gated once on the prediction, then re-gated and weighted batch by batch. Batches that share
no track are independent, so they run together in one vectorised layer: a batch goes in the
layer after the last one holding any of its tracks, which gives each track its batches in
sysid order, exactly as one batch at a time would.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from bridge.jit import kernel
from swarm_planner.tracking.association import Associator
from swarm_planner.tracking.clusters import union_find
from swarm_planner.tracking.gating import gated_pairs
from swarm_planner.tracking.kalman import LOG_2PI, innovation_inverse
from swarm_planner.tracking.measurement import SensorModel

#: a sensor configured without clutter still gets this density (per m^2) in the weights,
#: so that no detection's weight is infinite
MIN_CLUTTER_PER_M2 = 1e-9


@dataclass(frozen=True)
class JpdaConfig:
    """JPDA. `pd` and `clutter_per_m2`, when given, override the sensor model (which the
    mission passes from the simulated sensor: pd(r) per batch, clutter_per_scan / (pi rho^2)).
    Clusters beyond `exact_max_events` joint events get loopy belief propagation, iterated
    until no message moves more than `lbp_tolerance` or `lbp_max_iterations`."""

    kind: Literal["jpda"] = "jpda"
    pd: float | None = field(default=None, metadata=bounds(gt=0, le=1))
    clutter_per_m2: float | None = field(default=None, metadata=bounds(gt=0))
    exact_max_events: int = field(default=1000, metadata=bounds(ge=1))
    lbp_tolerance: float = field(default=1e-9, metadata=bounds(gt=0))
    lbp_max_iterations: int = field(default=200, metadata=bounds(ge=1))


class JpdaAssociator(Associator):
    def __init__(self, cfg: JpdaConfig, sensor: SensorModel | None, gate_probability: float) -> None:
        if sensor is None and (cfg.pd is None or cfg.clutter_per_m2 is None):
            raise ValueError("jpda needs pd and clutter_per_m2: set them in tracking.association, "
                             "or give the tracker the sensor model")
        self.cfg = cfg
        self.sensor = sensor
        self.gate_probability = gate_probability

    def _pd_and_clutter(self, pos: np.ndarray, batch: np.ndarray, scan) -> tuple[np.ndarray, np.ndarray]:
        """Per pair: the track's detection probability by the batch's sensor, and the
        batch's clutter density (per m^2)."""
        cfg = self.cfg
        radius = scan.radius_m[batch]
        if (cfg.pd is None or cfg.clutter_per_m2 is None) and np.isnan(radius).any():
            raise ValueError("a batch states no sensing radius: jpda then needs pd and clutter_per_m2 "
                             "set in tracking.association")
        if cfg.pd is not None:
            pd = np.full(len(batch), cfg.pd)
        else:
            rel = pos - scan.boat_ne_m[batch]
            pd = self.sensor.pd(np.hypot(rel[:, 0], rel[:, 1]), radius)
        clutter = (np.full(len(batch), cfg.clutter_per_m2) if cfg.clutter_per_m2 is not None
                   else self.sensor.clutter_per_m2(radius))
        return pd, np.maximum(clutter, MIN_CLUTTER_PER_M2)

    def associate(self, tracks, filt, scan, threshold):
        hit = np.zeros(len(tracks), dtype=bool)
        used = np.zeros(len(scan), dtype=bool)
        ti, di, _ = gated_pairs(tracks.x[:, :2], tracks.P[:, :2, :2], scan.z, scan.R, threshold)
        first = tracks.confirmed[ti]
        self._associate(tracks, filt, scan, threshold, ti[first], di[first], hit, used)
        rest = ~first & ~used[di]
        self._associate(tracks, filt, scan, threshold, ti[rest], di[rest], hit, used)
        return hit, used

    def _associate(self, tracks, filt, scan, threshold, ti: np.ndarray, di: np.ndarray,
                   hit: np.ndarray, used: np.ndarray) -> None:
        """JPDA of the candidate pairs (ti, di), batch layer after batch layer; marks the
        tracks hit and the detections used."""
        if not ti.size:
            return
        layer = layers(ti, scan.group[di])
        for k in range(int(layer.max()) + 1):
            t, d, y, Sinv, det, d2 = _layer_pairs(tracks.x, tracks.P, scan.z, scan.R, ti, di, layer, k, threshold)
            if not t.size:
                continue
            pos = tracks.x[t, :2]
            pd, clutter = self._pd_and_clutter(pos, scan.group[d], scan)
            miss = 1.0 - pd * self.gate_probability  # per pair: in a layer a track has one sensor
            w = pd * np.exp(-0.5 * d2 - LOG_2PI - 0.5 * np.log(det)) / clutter / miss
            beta, beta_miss = marginals(t, d, w, len(tracks), len(scan), self.cfg)
            rows = np.unique(t)
            filt.update_mixture(tracks, rows, beta_miss[rows], np.searchsorted(rows, t), scan.z[d], scan.R[d], beta,
                                innovations=(y, Sinv, det))
            taken = beta > beta_miss[t]
            hit[t[taken]] = True
            used[d[taken]] = True


@kernel
def layers(track: np.ndarray, batch: np.ndarray) -> np.ndarray:
    """Per pair, the layer of its batch: one more than the last layer of any earlier batch
    (in batch order) that holds one of its tracks."""
    last = np.full(track.max() + 1, -1)  # per track, the last layer holding it
    layer_of = np.zeros(batch.max() + 1, np.int64)
    order = np.argsort(batch, kind="mergesort")
    lo = 0
    while lo < len(order):
        b, hi, top = batch[order[lo]], lo, -1
        while hi < len(order) and batch[order[hi]] == b:
            top = max(top, last[track[order[hi]]])
            hi += 1
        layer_of[b] = top + 1
        for q in range(lo, hi):
            last[track[order[q]]] = top + 1
        lo = hi
    return layer_of[batch]


@kernel
def _layer_pairs(x, P, z, R, ti, di, layer, k, threshold):
    """The pairs of layer k inside the gate on the tracks' estimates now: (tracks,
    detections, innovations y, S^-1, det S, d^2)."""
    n = 0
    for p in range(len(ti)):
        n += layer[p] == k
    t, d = np.empty(n, np.int64), np.empty(n, np.int64)
    y, Sinv, det, d2 = np.empty((n, 2)), np.empty((n, 2, 2)), np.empty(n), np.empty(n)
    n = 0
    for p in range(len(ti)):
        if layer[p] != k:
            continue
        r, j = ti[p], di[p]
        y0, y1 = z[j, 0] - x[r, 0], z[j, 1] - x[r, 1]
        D, i00, i01, i10, i11 = innovation_inverse(P[r], R[j])
        m = y0 * (i00 * y0 + i01 * y1) + y1 * (i10 * y0 + i11 * y1)
        if m < threshold:
            t[n], d[n], y[n, 0], y[n, 1], det[n], d2[n] = r, j, y0, y1, D, m
            Sinv[n, 0, 0], Sinv[n, 0, 1], Sinv[n, 1, 0], Sinv[n, 1, 1] = i00, i01, i10, i11
            n += 1
    return t[:n], d[:n], y[:n], Sinv[:n], det[:n], d2[:n]


def marginals(t: np.ndarray, d: np.ndarray, w: np.ndarray, n: int, m: int,
              cfg: JpdaConfig) -> tuple[np.ndarray, np.ndarray]:
    """Association probabilities of pairs (t (k,) in [0, n), d (k,) in [0, m)) with
    miss-normalised weights w (k,): (beta (k,), beta_miss (n,), meaningful for the tracks
    that have pairs); module docstring.

    A cluster with two tracks and two detections or more holds a pair whose track and
    detection both have other candidates (the middle of any track-detection-track-detection
    path); without such pairs every cluster is a star, solved in closed form, and the graph
    need not be split at all. Compiled (numba): a scan's clusters are many and small, and
    array operations on a few pairs each cost more in call overhead than in arithmetic."""
    return _marginals(np.asarray(t, dtype=np.int64), np.asarray(d, dtype=np.int64), np.asarray(w, dtype=np.float64),
                      n, m, cfg.exact_max_events, cfg.lbp_tolerance, cfg.lbp_max_iterations)


@kernel
def _marginals(t, d, w, n, m, exact_max_events, tolerance, max_iterations):
    k = len(t)
    t_degree, d_degree = np.zeros(n, np.int64), np.zeros(m, np.int64)
    row, col = np.zeros(n), np.zeros(m)
    for p in range(k):
        t_degree[t[p]] += 1
        d_degree[d[p]] += 1
        row[t[p]] += w[p]
        col[d[p]] += w[p]
    beta, beta_miss = np.empty(k), np.ones(n)
    core = np.zeros(k, np.bool_)
    any_core = False
    for p in range(k):
        if d_degree[d[p]] > 1:  # a star around the detection, unless the track has others too
            beta[p] = w[p] / (1.0 + col[d[p]])
            beta_miss[t[p]] = (1.0 + col[d[p]] - w[p]) / (1.0 + col[d[p]])
            core[p] = t_degree[t[p]] > 1
            any_core |= core[p]
        else:  # a star around the track, or one pair
            beta[p] = w[p] / (1.0 + row[t[p]])
            beta_miss[t[p]] = 1.0 / (1.0 + row[t[p]])
    if not any_core:
        return beta, beta_miss
    # clusters: components of the graph of tracks (nodes 0..n-1) and detections (n..n+m-1)
    count, label = union_find(n + m, t, n + d)
    cluster = label[t]
    solve = np.zeros(count, np.bool_)
    for p in range(k):
        if core[p]:
            solve[cluster[p]] = True
    by_cluster = np.argsort(cluster, kind="mergesort")  # each cluster's pairs in pair order
    local_t, local_d = np.full(n, -1), np.full(m, -1)
    lo = 0
    while lo < k:
        c = cluster[by_cluster[lo]]
        hi = lo
        while hi < k and cluster[by_cluster[hi]] == c:
            hi += 1
        if solve[c]:
            kk = by_cluster[lo:hi]  # in pair order: the sort is stable
            rows, cols = np.unique(t[kk]), np.unique(d[kk])
            for i in range(len(rows)):
                local_t[rows[i]] = i
            for j in range(len(cols)):
                local_d[cols[j]] = j
            tl, dl = local_t[t[kk]], local_d[d[kk]]
            counts = np.bincount(tl)
            events = 1.0
            for i in range(len(rows)):
                events *= 1.0 + counts[i]
            if events <= exact_max_events:
                b, miss = exact_marginals(tl, dl, w[kk], len(rows))
            else:
                b, miss = lbp_marginals(tl, dl, w[kk], len(rows), len(cols), tolerance, max_iterations)
            beta[kk] = b
            beta_miss[rows] = miss
        lo = hi
    return beta, beta_miss


@kernel
def exact_marginals(t, d, w, n):
    """Marginals by enumerating every joint event, depth first, track by track: each event
    extends with 'missed' or one of the track's candidates not yet taken (detections: any
    ids >= 0). An event's weight is the product of its choices' in track order."""
    k = len(t)
    by_track = np.argsort(t, kind="mergesort")
    start = np.zeros(n + 1, np.int64)
    for p in range(k):
        start[t[p] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    taken = np.zeros(d.max() + 1 if k else 1, np.bool_)
    chosen = np.full(n, -1)  # per track of the event so far, its pair (-1: missed)
    option = np.zeros(n + 1, np.int64)  # per track, the next option to try (0: missed)
    weight = np.ones(n + 1)  # weight[i]: the product of tracks 0..i-1's choices
    beta, miss = np.zeros(k), np.zeros(n)
    total = 0.0
    i = 0
    while i >= 0:
        if i == n:  # a whole event
            total += weight[n]
            for j in range(n):
                if chosen[j] >= 0:
                    beta[chosen[j]] += weight[n]
                else:
                    miss[j] += weight[n]
            i -= 1
            continue
        if chosen[i] >= 0:  # undo the choice last tried at this track
            taken[d[chosen[i]]] = False
            chosen[i] = -1
        o = option[i]
        if o == 0:
            option[i] = 1
            weight[i + 1] = weight[i]
            i += 1
            option[i] = 0
            continue
        while start[i] + o - 1 < start[i + 1] and taken[d[by_track[start[i] + o - 1]]]:
            o += 1
        if start[i] + o - 1 < start[i + 1]:
            p = by_track[start[i] + o - 1]
            taken[d[p]] = True
            chosen[i] = p
            option[i] = o + 1
            weight[i + 1] = weight[i] * w[p]
            i += 1
            option[i] = 0
        else:
            i -= 1
    return beta / total, miss / total


@kernel
def lbp_marginals(t, d, w, n, m, tolerance, max_iterations):
    """Marginals by loopy belief propagation (module docstring), messages on the pairs."""
    k = len(t)
    nu, mu = np.ones(k), np.empty(k)
    row, col = np.empty(n), np.empty(m)
    for _ in range(max_iterations):
        row[:] = 0.0
        for p in range(k):
            row[t[p]] += w[p] * nu[p]
        for p in range(k):
            mu[p] = w[p] / (1.0 + row[t[p]] - w[p] * nu[p])
        col[:] = 0.0
        for p in range(k):
            col[d[p]] += mu[p]
        moved = 0.0
        for p in range(k):
            nu_next = 1.0 / (1.0 + col[d[p]] - mu[p])
            moved = max(moved, abs(nu_next - nu[p]))
            nu[p] = nu_next
        if moved < tolerance:
            break
    row[:] = 0.0
    for p in range(k):
        row[t[p]] += w[p] * nu[p]
    beta = np.empty(k)
    for p in range(k):
        beta[p] = w[p] * nu[p] / (1.0 + row[t[p]])
    return beta, 1.0 / (1.0 + row)
