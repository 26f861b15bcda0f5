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

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bridge.config import bounds
from swarm_planner.tracking.association import Associator
from swarm_planner.tracking.clusters import components
from swarm_planner.tracking.gating import gated_pairs
from swarm_planner.tracking.kalman import LOG_2PI, inverse_2x2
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
            sel = layer == k
            t, d = ti[sel], di[sel]
            pos = tracks.x[t, :2]
            y = scan.z[d] - pos
            Sinv, det = inverse_2x2(tracks.P[t, :2, :2] + scan.R[d])
            d2 = np.einsum("ki,kij,kj->k", y, Sinv, y)
            inside = d2 < threshold
            t, d, d2, det, pos, y, Sinv = t[inside], d[inside], d2[inside], det[inside], pos[inside], y[inside], Sinv[inside]
            if not t.size:
                continue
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


def layers(track: np.ndarray, batch: np.ndarray) -> np.ndarray:
    """Per pair, the layer of its batch: one more than the last layer of any earlier batch
    (in batch order) that holds one of its tracks."""
    tracks_of: dict[int, set[int]] = {}
    for t, b in zip(track.tolist(), batch.tolist()):
        tracks_of.setdefault(b, set()).add(t)
    last: dict[int, int] = {}
    layer_of: dict[int, int] = {}
    for b in sorted(tracks_of):
        k = 1 + max(last.get(t, -1) for t in tracks_of[b])
        layer_of[b] = k
        for t in tracks_of[b]:
            last[t] = k
    return np.array([layer_of[b] for b in batch.tolist()], dtype=np.int64)


def marginals(t: np.ndarray, d: np.ndarray, w: np.ndarray, n: int, m: int,
              cfg: JpdaConfig) -> tuple[np.ndarray, np.ndarray]:
    """Association probabilities of pairs (t (k,) in [0, n), d (k,) in [0, m)) with
    miss-normalised weights w (k,): (beta (k,), beta_miss (n,), meaningful for the tracks
    that have pairs); module docstring.

    A cluster with two tracks and two detections or more holds a pair whose track and
    detection both have other candidates (the middle of any track-detection-track-detection
    path); without such pairs every cluster is a star, solved in closed form, and the graph
    need not be split at all."""
    t_degree, d_degree = np.bincount(t, minlength=n), np.bincount(d, minlength=m)
    row = np.bincount(t, w, n)
    col = np.bincount(d, w, m)
    shared = d_degree[d] > 1  # star around a detection (else around a track, or one pair)
    beta = np.where(shared, w / (1.0 + col[d]), w / (1.0 + row[t]))
    beta_miss = np.ones(n)
    beta_miss[t] = np.where(shared, (1.0 + col[d] - w) / (1.0 + col[d]), 1.0 / (1.0 + row[t]))
    core = (t_degree[t] > 1) & shared
    if not core.any():
        return beta, beta_miss
    # The graph of the tracks and detections in pairs, nodes numbered in id order (tracks,
    # then detections), and its clusters; each cluster holding a core pair is solved.
    t_node = (np.cumsum(t_degree > 0) - 1)[t]
    d_node = (np.cumsum(d_degree > 0) - 1)[d]
    n_tracks = int(np.count_nonzero(t_degree))
    _, label = components(n_tracks + int(d_node.max()) + 1, t_node, n_tracks + d_node)
    cluster = label[t_node]
    for c in sorted(set(cluster[core].tolist())):
        k = np.flatnonzero(cluster == c)
        tk, dk = t[k], d[k]
        rows = np.array(sorted(set(tk.tolist())))
        tl = np.searchsorted(rows, tk)  # the cluster's own track numbers
        if math.prod(1 + count for count in Counter(tl.tolist()).values()) <= cfg.exact_max_events:
            beta[k], beta_miss[rows] = exact_marginals(tl, dk, w[k], len(rows))
        else:
            cols = np.array(sorted(set(dk.tolist())))
            beta[k], beta_miss[rows] = lbp_marginals(tl, np.searchsorted(cols, dk), w[k], len(rows), len(cols),
                                                     cfg.lbp_tolerance, cfg.lbp_max_iterations)
    return beta, beta_miss


_MISSED = np.array([-1])  # an event's choice for a track it leaves missed
_ONE = np.array([1.0])


def exact_marginals(t: np.ndarray, d: np.ndarray, w: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Marginals by enumerating every joint event, track by track: each event extends with
    'missed' or one of the track's candidates not yet taken (detections: any ids)."""
    events = np.zeros((1, 0), dtype=np.int64)  # per event, the choice of each track so far
    weight = np.ones(1)
    for i in range(n):
        mine = t == i
        options = np.concatenate((_MISSED, d[mine]))
        choice = np.add.outer(np.zeros(len(events), dtype=np.int64), options).ravel()
        grown = np.repeat(events, len(options), axis=0)
        weight = np.multiply.outer(weight, np.concatenate((_ONE, w[mine]))).ravel()
        free = (choice < 0) | ~(grown == choice[:, None]).any(axis=1)
        events = np.concatenate((grown[free], choice[free, None]), axis=1)
        weight = weight[free]
    total = weight.sum()
    beta = weight @ (events[:, t] == d[None, :]) / total
    return beta, weight @ (events < 0) / total


def lbp_marginals(t: np.ndarray, d: np.ndarray, w: np.ndarray, n: int, m: int, tolerance: float,
                  max_iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Marginals by loopy belief propagation (module docstring), messages on the pairs."""
    nu = np.ones(len(w))
    for _ in range(max_iterations):
        mu = w / (1.0 + np.bincount(t, w * nu, n)[t] - w * nu)
        nu_next = 1.0 / (1.0 + np.bincount(d, mu, m)[d] - mu)
        done = np.max(np.abs(nu_next - nu)) < tolerance
        nu = nu_next
        if done:
            break
    row = np.bincount(t, w * nu, n)
    return w * nu / (1.0 + row[t]), 1.0 / (1.0 + row)
