"""The planner's side of a mission: MAVLink links to the boats (as a GCS), the target
pictures, the central planner or the per-boat planners, and the planner's part of the record.
It knows the boats only through its links and the data plane."""

from __future__ import annotations

import math

import numpy as np

from autopilot_sim.sensors import SensorConfig
from bridge.dataplane import DataPlaneFactory
from bridge.mavlink_vehicle import GcsLink, step_links
from bridge.payload import TruthBatch
from bridge.rng import RngStreams
from bridge.zenoh_security import SIM, STATION, boat_identity
from swarm_planner.central import CentralPlanner
from swarm_planner.per_boat import BoatPlanner
from swarm_planner.planner import SwarmPlanner
from swarm_planner.ports import BoatSpec, TargetSource
from swarm_planner.tracking.measurement import SensorModel
from swarm_planner.tracking.metrics import TrackScorer
from swarm_planner.tracking.picture import BoatPicture, CentralPicture, fuse_together
from usv_swarm.faults import CENTRAL, FaultSchedule, PlannerFaults, RadioEnds
from usv_swarm.mission_config import MissionConfig
from usv_swarm.recorder import PlannerRecorder


def tracker_sensor(sensor: SensorConfig) -> SensorModel:
    """What the trackers assume of the boats' sensors (JPDA's detection probability and
    clutter density): the simulated sensor's own settings."""
    return SensorModel(sensor.pd_at_zero_range, sensor.pd_at_radius, sensor.clutter_per_scan)


class PlannerSide:
    """Everything that is the planner's: MAVLink links to the boats (GCS), the target
    pictures, the central planner or per-boat planners for `own` sysids, and the planner's
    part of the record. It knows the boats only through its links and the data plane."""

    def __init__(self, cfg: MissionConfig, rng: RngStreams, factory: DataPlaneFactory, sysids: list[int],
                 specs: dict[int, BoatSpec], links: list[GcsLink], own: list[int] | None = None,
                 targets: TargetSource | None = None, record: bool = False, links_for=None,
                 link_columns=None) -> None:
        """`links_for(receiver)` gives the emulated links a receiver (sysid, None: the
        station) hears the data plane over (None: ideal); `link_columns()` the link figures
        of the iteration for timeseries.csv."""
        self.cfg = cfg
        self.rng = rng
        self._links_for = links_for or (lambda receiver: None)
        self._link_columns = link_columns or dict
        self.sysids = list(sysids)
        self.specs = specs
        self.links = links
        self.own = list(sysids if own is None else own)
        area = cfg.world.area
        self.planes = []
        self.pictures: dict[int | None, CentralPicture | BoatPicture] = {}
        self.killed: set[int] = set()
        sensor = tracker_sensor(cfg.world.sensing.sensor)
        if cfg.mode == "central":
            plane = self._plane(factory, None)
            if targets is None:
                self.pictures[None] = CentralPicture(plane, cfg.tracking, sensor)
            self.central = CentralPlanner(links, SwarmPlanner(cfg.planner, area, self.sysids, rng), specs,
                                          targets or self.pictures[None])
            self.boat_planners: list[BoatPlanner] = []
        else:
            self.central = None
            self.boat_planners = []
            for link, s in zip(links, self.own):
                plane = self._plane(factory, s)
                if targets is None:
                    self.pictures[s] = BoatPicture(plane, s, cfg.tracking, cfg.track_share_hz, cfg.neighbour_timeout_s,
                                                 sensor)
                self.boat_planners.append(BoatPlanner(
                    link, specs[s], plane, SwarmPlanner(cfg.planner, area, self.sysids, rng, f"planner/{s}"),
                    targets or self.pictures[s], cfg.dataplane.state_rate_hz, cfg.neighbour_timeout_s))
        # ground truth is for scoring only: its own session, as the simulation (the boats'
        # and the station's sessions may not read it on a secured data plane)
        truth_plane = factory.open(identity=SIM)
        self.planes.append(truth_plane)
        self.truth_sub = truth_plane.subscribe("truth")
        self.truth: TruthBatch | None = None
        self.scorers = {k: TrackScorer(cfg.gospa_cutoff_m) for k in self.pictures}
        self.recorder = PlannerRecorder() if record else None
        self.period_us = int(round(cfg.planner.iteration_s * 1e6))
        self._next_us = 0
        self.faults = PlannerFaults(FaultSchedule(cfg.faults, int(cfg.duration_s * 1e6)), self) if cfg.faults else None

    def _plane(self, factory: DataPlaneFactory, receiver: int | None):
        plane = factory.open(self._links_for(receiver), STATION if receiver is None else boat_identity(receiver))
        self.planes.append(plane)
        return plane

    def subscriptions(self) -> list:
        """Every data-plane subscription this side reads (for lock-step waits)."""
        subs = [self.truth_sub]
        for p in self.pictures.values():
            subs.extend(p.subscriptions())
        for bp in self.boat_planners:
            subs.append(bp.state_sub)
        return subs

    @property
    def down(self) -> set:
        """Planners a `planner_crash` holds now (sysids; CENTRAL: the central planner)."""
        return self.faults.down if self.faults is not None else set()

    def step(self, now_us: int) -> None:
        for batch in self.truth_sub.poll():
            self.truth = batch
        down = self.down
        for key, picture in self.pictures.items():
            if key not in self.killed and key not in down:
                picture.step(now_us)
        if self.central is not None:
            if CENTRAL in down:
                for link in self.links:  # a dead station's input is lost
                    link.link.poll()
            else:
                self.central.step(now_us)
        # the pictures of the boats that plan this tick, fused in one batch (the same results)
        fuse_together([p.targets for p in self.boat_planners if isinstance(p.targets, BoatPicture)
                       and p.sysid not in down and p.sysid not in self.killed and p.iteration_due(now_us)], now_us)
        stepping = []
        for p in self.boat_planners:
            if p.sysid in down:
                p.link.link.poll()
            elif p.sysid not in self.killed:
                stepping.append(p)
        step_links([p.link for p in stepping], now_us)  # their position reports in one batch
        for p in stepping:
            p.after_link(now_us)
        if now_us >= self._next_us:
            self._next_us = now_us + self.period_us
            self._iteration_end(now_us)
        if self.faults is not None:  # for the next tick: both deployments read this tick alike
            self.faults.apply(now_us)

    def quiet_until_us(self, now_us: int, samples: bool = True) -> int:
        """The earliest sim time after `now_us` at which this side may send anything (MAVLink
        to its boats, and with `samples` its boats' state and shared tracks on the data
        plane), if what it hears until then is what settled boats send
        (`BoatsSide.settled`): its lookahead, up to which the boats' side may run ahead in
        the processes deployment. Without `samples`, only what the boats' side hears counts:
        the boats' planners announce to each other, so a planner process that holds every
        boat's planner owes nobody else its samples. Scheduled faults and killed boats give
        none (the next microsecond)."""
        if self.faults is not None or self.killed:
            return now_us + 1
        times = [p.quiet_until_us(now_us, samples) for p in self.boat_planners]
        if samples:
            times += [pic.quiet_until_us(now_us) for key, pic in self.pictures.items() if key is not None]
        if self.central is not None:
            times.append(self.central.quiet_until_us(now_us))
        return min(times)

    def restart(self, key: int | None, now_us: int) -> None:
        """Planner `key` (a sysid; CENTRAL: the central one) starts again after a crash, with
        nothing in memory: a fresh swarm state (its own RNG streams,
        `planner/<sysid|station>/restart/<now_us>`), no tracks, and GCS links that re-learn
        the boats."""
        cfg, area = self.cfg, self.cfg.world.area
        name = f"planner/{'station' if key is CENTRAL else key}/restart/{now_us}"
        fresh = SwarmPlanner(cfg.planner, area, self.sysids, self.rng, name)
        if key is CENTRAL:
            self.central.restart(fresh)
            links = self.links
        else:
            bp = next(p for p in self.boat_planners if p.sysid == key)
            bp.restart(fresh)
            links = [bp.link]
        if key in self.pictures:
            self.pictures[key].restart()
        for link in links:
            link.restart()

    def radio_ends(self) -> dict[int | None, RadioEnds]:
        """Each planner's data-plane ends: over the radio (state and shared tracks; the
        station's detections) and on board (a boat's own detections)."""
        ends: dict[int | None, RadioEnds] = {}
        if self.central is not None:
            pic = self.pictures.get(CENTRAL)
            ends[CENTRAL] = RadioEnds([], pic.subscriptions() if pic is not None else [], [])
        for bp in self.boat_planners:
            pic = self.pictures.get(bp.sysid)
            subs = pic.subscriptions() if pic is not None else []
            ends[bp.sysid] = RadioEnds([bp.state_pub] + ([pic.tracks_pub] if pic is not None else []),
                                       [bp.state_sub] + [s for s in subs if s.source != bp.sysid],
                                       [s for s in subs if s.source == bp.sysid])
        return ends

    def _iteration_end(self, now_us: int) -> None:
        """Score the pictures against the latest truth and record the iteration. A boat's
        planner that is down is not scored (the mean is over the planners that are up); a
        central station that is down leaves the swarm with no picture, scored as empty."""
        scores, tracks = [], []
        down = self.down
        if self.truth is not None:  # every boat's picture scored now is fused in one batch
            fuse_together([p for key, p in self.pictures.items() if isinstance(p, BoatPicture)
                           and key not in self.killed and key not in down], now_us)
        for key, scorer in self.scorers.items():
            if key in self.killed or self.truth is None or (key in down and key is not CENTRAL):
                continue
            picture = self.pictures[key]
            if key in down:
                ids, x, P = np.zeros(0, dtype=int), np.zeros((0, 4)), np.zeros((0, 4, 4))
            elif isinstance(picture, CentralPicture):
                ids, x, P = picture.tracks(now_us)
            else:  # a fused picture has no track ids of its own: rows stand in (no switch count)
                x, P = picture.tracks(now_us)
                ids = np.arange(len(x))
            scores.append(scorer.score(now_us, self.truth.target_id, self.truth.pos_ne_m, ids, x[:, :2]))
            if key not in down:
                tracks.append(("central" if key is None else str(key), ids, x, P))
        if self.recorder is not None:
            self.recorder.iteration(now_us / 1e6, self.inertias(), tracks, scores, self.message_counts(),
                                    self._link_columns(), self.assignments())

    def assignments(self) -> list[tuple[int, np.ndarray]]:
        """(sysid, north-east m of the target estimate it heads for; NaN: searching) of each
        boat this side planned at its last iteration."""
        if self.central is not None:
            if CENTRAL in self.down:
                return []
            return list(zip(self.central.last_ids.tolist(), self.central.last_target_ne_m))
        return [(p.sysid, p.last_target_ne_m) for p in self.boat_planners
                if p.last_plan is not None and p.sysid not in self.killed and p.sysid not in self.down]

    def inertias(self) -> list[float]:
        """The PSO inertia of each planner of this side (the central one, or each boat's)."""
        if self.central is not None:
            return [float(self.central.planner.inertia)]
        return [float(p.planner.inertia) for p in self.boat_planners]

    def message_counts(self) -> tuple[int, int, int]:
        """Data-plane samples published, received and lost, summed over this side's sessions;
        the simulation-only truth stream is not the swarm's traffic and is left out."""
        snaps = [plane.snapshot() for plane in self.planes]
        return tuple(sum(s[k][f] for s in snaps for k in s if k != "truth") for f in ("published", "received", "lost"))

    def rejections(self) -> dict[str, dict[str, int]]:
        """Data-plane samples this side's sessions dropped, per stream and reason (the truth
        stream included: a forged truth would corrupt the metrics)."""
        out: dict[str, dict[str, int]] = {}
        for plane in self.planes:
            for stream, c in plane.snapshot().items():
                for reason, n in c["rejected"].items():
                    per = out.setdefault(stream, {})
                    per[reason] = per.get(reason, 0) + n
        return out

    def restarts(self) -> int:
        """Sequence restarts seen on this side's sessions (a publisher restarted, or a forgery)."""
        return sum(c["restarts"] for plane in self.planes for c in plane.snapshot().values())

    def radio_down(self) -> tuple[int, int]:
        """Data-plane samples not sent (a publisher's radio down) and not heard (a receiver's
        radio or process down), over this side's sessions."""
        snaps = [c for plane in self.planes for c in plane.snapshot().values()]
        return sum(c["muted"] for c in snaps), sum(c["unheard"] for c in snaps)

    def vehicles(self) -> dict:
        return {v.sysid: v for link in self.links for v in link.vehicles.values()}

    def report(self) -> dict:
        """What the run's summary needs from this side (plain data: it crosses processes)."""
        vehicles = self.vehicles()
        planners = [self.central.planner] if self.central is not None else [p.planner for p in self.boat_planners]
        return {
            "converged_at": [p.converged_at for p in planners],
            "scorers": [(sc.gospa, sc.switches, sc.first_track_us) for sc in self.scorers.values()],
            "messages": self.message_counts(),
            "rejected": self.rejections(),
            "restarts": self.restarts(),
            "radio_down": self.radio_down(),
            "frames_out": sum(lk.link.counters.frames_out for lk in self.links),
            "frames_in": sum(lk.link.counters.frames_in for lk in self.links),
            "setpoints_sent": sum(v.counters.setpoints_sent for v in vehicles.values()),
            "target_not_received": sum(v.counters.target_not_received for v in vehicles.values()),
            "rows": self.recorder.rows if self.recorder else [],
            "track_rows": self.recorder.track_rows if self.recorder else [],
            "assignment_rows": self.recorder.assignment_rows if self.recorder else [],
        }

    def close(self) -> None:
        for link in self.links:
            link.close()


def tracking_metrics(reports: list[dict], n_targets: int) -> dict:
    """Mean GOSPA over the pictures, id switches, and each target's first track time (the
    earliest over pictures) from planner reports."""
    scorers = [sc for r in reports for sc in r["scorers"]]
    if not scorers:
        return {}
    first: dict[int, int] = {}
    for _, _, firsts in scorers:
        for t, us in firsts.items():
            first[t] = min(us, first.get(t, us))
    scored = [np.mean(g) for g, _, _ in scorers if g]  # none: a run that ended before any iteration
    return {"gospa_mean_m": float(np.mean(scored)) if scored else math.nan,
            "id_switches": int(sum(sw for _, sw, _ in scorers)),
            "first_track_s": {t: us / 1e6 for t, us in sorted(first.items())},
            "targets_never_tracked": int(n_targets - len(first))}


