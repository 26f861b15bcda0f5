"""The in-process deployment: boats side and planner side in one lock-step process.

Every planner-boat exchange is real MAVLink 2 bytes, over in-process links (the default) or
over TCP on loopback (`links: tcp`, the code path a real ArduPilot endpoint takes). Neighbour
state goes over the data plane (in-process bus by default, Zenoh when configured).

Boats publish their detections on the data plane; the planner's targets are the confirmed
tracks of a `CentralPicture` (central mode) or of each boat's own `BoatPicture` with its
neighbours' shared tracks fused in (per-boat mode). `targets_from: sensed_truth` replaces the
tracker with an oracle (a target's true position, once any boat has sensed it) to study the
planner alone. Tracking quality (GOSPA and its parts, id switches, time to the first track of
each target) is scored against the truth every planner iteration.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from autopilot_sim.sitl_host import SERIAL0
from bridge.clock import CpuStopwatch, Stopwatch, WallClock
from bridge.config import to_dict
from bridge.dataplane import DataPlaneFactory
from bridge.endpoint import parse_endpoint
from bridge.heap import frozen_heap
from bridge.link_accounting import LINK_CSV, IterationMeter, LinkEntry, class_totals, link_rows
from bridge.mavlink_vehicle import GcsLink
from bridge.net import TcpClientTransport, open_transport
from bridge.recording import write_atomic, write_csv
from bridge.rng import RngStreams
from bridge.stream_links import RadioPositions, StreamLinks
from bridge.transport import InProcessTransport
from swarm_planner.ports import TargetSource
from usv_swarm.boats_side import BoatsSide, SensedTruth
from usv_swarm.links import emulate_mavlink, gcs_link, stream_links_for
from usv_swarm.mission_config import MAX_BOATS, MissionConfig
from usv_swarm.planner_side import PlannerSide, tracking_metrics
from usv_swarm.results import RunEnd, failed_by, write_results
from usv_swarm.run_observer import RunObserver, RunRecord


class Mission:
    """The in-process deployment: boats side and planner side in one lock-step process, real
    MAVLink 2 bytes between them (in-process links, or TCP with `links: tcp`) and the data
    plane between everyone. Step with `step()`; sim time in `now_us`."""

    def __init__(self, cfg: MissionConfig, targets: TargetSource | None = None, source: str = "mission",
                 record_dir: Path | None = None) -> None:
        self.cfg = cfg
        self.record_dir = record_dir
        rng = RngStreams(cfg.seed)
        if len(cfg.fleet.resolved_boats()) > MAX_BOATS:
            raise ValueError(f"{source}: a mission addresses boats by MAVLink sysid: at most {MAX_BOATS} boats")
        self.dataplane = DataPlaneFactory(cfg.dataplane)
        self.boats = BoatsSide(cfg, rng, self.dataplane, source, 0 if cfg.links == "tcp" else None, record_dir is not None)
        self.host, self.world, self.sysids, self.specs = self.boats.host, self.boats.world, self.boats.sysids, self.boats.specs
        if cfg.external:
            self.host.vehicles = self.vehicles
        self.mavlink_cfg, dataplane_link = cfg.link_sections()
        self.positions = RadioPositions(dataplane_link.station_ne_m)
        self.emulated_classes = cfg.emulated_classes()
        self._ranged = cfg.ranged_links()
        self.mavlink_emulators: list[LinkEntry] = []
        self.stream_links: list[StreamLinks] = []
        self.links = [self._link(i) for i in range(len(self.sysids))]
        self.sensed = SensedTruth(self.world, self.true_positions)
        oracle = targets or (self.sensed if cfg.targets_from == "sensed_truth" else None)
        self._oracle = oracle is self.sensed
        meter = IterationMeter(self.emulated_classes, self.link_entries)
        self.planner = PlannerSide(cfg, rng, self.dataplane, self.sysids, self.specs, self.links, targets=oracle,
                                   record=record_dir is not None,
                                   links_for=stream_links_for(dataplane_link, cfg.seed, lambda: self.host.now_us,
                                                              self.positions, self.stream_links),
                                   link_columns=meter.columns)
        self.central, self.boat_planners, self.pictures = self.planner.central, self.planner.boat_planners, self.planner.pictures
        self.killed = self.planner.killed
        self.host.tick_hooks.append(self._tick)

    def _link(self, i: int) -> GcsLink:
        if self.cfg.external:
            transport = open_transport(parse_endpoint(self.cfg.external[i].url))
        elif self.cfg.links == "tcp":
            _, url = self.host.endpoints[i]
            transport = TcpClientTransport(parse_endpoint(url))
        else:
            boat_end, transport = InProcessTransport.pair()
            self.host.attach(i, boat_end, SERIAL0)
        s = self.sysids[i]
        transport, entries = emulate_mavlink(self.mavlink_cfg, transport, s, self.cfg.seed, lambda: self.host.now_us,
                                             self.positions)
        self.mavlink_emulators.extend(entries)
        return gcs_link(self.cfg, transport, s, self.host.plane, self.record_dir, self.unix_us)

    def link_entries(self) -> list[LinkEntry]:
        """Every emulated link so far: MAVLink ones, then the data plane's as they opened."""
        return self.mavlink_emulators + [e for links in self.stream_links for e in links.emulators]

    def link_counters(self) -> dict:
        """Emulated links' totals per class (summary.json `links`)."""
        return class_totals(self.link_entries())

    def unix_us(self) -> int:
        """The sim clock as Unix time (the fleet's epoch + sim time; external runs: the wall
        clock's start + elapsed), for logs."""
        epoch = self.host.clock.unix_start_s if self.cfg.external else self.cfg.fleet.epoch_unix_s
        return int(epoch * 1e6) + self.host.now_us

    def wait_ready(self, timeout_s: float, log=print) -> list[int]:
        """External boats: step (wall time) until every boat is GUIDED, armed and placed, or
        the timeout; returns the sysids that never got ready."""
        def missing():
            v = self.vehicles()
            return [s for s in self.sysids if s not in v or not v[s].ready]
        log(f"waiting up to {timeout_s:g} s for {len(self.sysids)} boats to be GUIDED, armed and placed")
        hooks, self.host.tick_hooks = self.host.tick_hooks, [link.step for link in self.links]
        try:  # nothing plans yet: only the GCS side runs (heartbeats, streams, GUIDED, arming)
            self.host.run_until(lambda: not missing(), timeout_s)
        finally:
            self.host.tick_hooks = hooks
        never = missing()
        for s in never:
            v = self.vehicles().get(s)
            why = "no heartbeat" if v is None else (v.last_refusal or f"mode {v.mode}, armed {v.armed}, "
                                                    f"position {'yes' if v.has_position else 'no'}")
            log(f"boat sysid {s} never got ready: {why}")
        return never

    @property
    def now_us(self) -> int:
        return self.host.now_us

    def true_positions(self) -> np.ndarray:
        return self.boats.snapshot().true_ne_m

    def _tick(self, now_us: int) -> None:
        if self._ranged:  # only range models need where the boats are
            self.positions.record(now_us, self.sysids, self.true_positions())
        self.boats.after_step(now_us)
        if self._oracle:
            self.sensed.update()
        self.planner.step(now_us)

    def record(self) -> RunRecord:
        """The run's record so far, for observers (a mission made with `record_dir`)."""
        truth, planner = self.boats.recorder, self.planner.recorder
        return RunRecord(truth.truth_rows, planner.track_rows, planner.assignment_rows, truth.rows, planner.rows,
                         {s: spec.radius_m for s, spec in self.specs.items()})

    def tracking_metrics(self) -> dict:
        return tracking_metrics([self.planner.report()], len(self.world.targets))

    def step(self) -> None:
        self.host.step()

    def run_for(self, seconds: float) -> None:
        self.host.run_for(seconds)

    def run_until(self, done, timeout_s: float) -> bool:
        return self.host.run_until(done, timeout_s)

    def kill_boat(self, sysid: int) -> None:
        """The boat's autopilot goes silent (its links close), as a boat lost at sea; in
        per-boat mode its planner dies with it."""
        self.host.detach(self.sysids.index(sysid))
        self.killed.add(sysid)
        for p in self.boat_planners:
            if p.sysid == sysid:
                p.plane.close()

    def vehicles(self):
        """The planner side's view of every boat (MavlinkVehicle), by sysid."""
        return self.planner.vehicles()

    def close(self) -> None:
        self.planner.close()
        self.host.close()
        self.dataplane.close()


def run_mission(cfg: MissionConfig, out: Path, should_stop=lambda: False, progress=None,
                source: str = "mission", figures: bool = True, speedup: float | None = None,
                observer: RunObserver | None = None) -> dict:
    """Run `cfg` to its duration (or until `should_stop()`), writing the run directory:
    scenario.yaml, summary.json, timeseries.csv, tracks.csv, truth.csv, assignments.csv,
    mavlink/*.tlog, figures/ and report.html. Returns the summary; its `status` says how the
    run ended (an error inside the mission loop, or external boats that never got ready, end
    it as `failed` with the files written so far, and no figures: `usv-swarm plot` draws them).
    `progress(sim_s, duration_s, realtime_factor)` and `observer.iteration` are called once
    per planner iteration, `observer.finish` with the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "scenario.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
    watch, cpu = Stopwatch(), CpuStopwatch()
    m = Mission(cfg, source=source, record_dir=out)
    if speedup is not None and not cfg.external:
        m.host.tick_hooks.insert(0, WallClock(speedup).sleep_until)
    end = RunEnd()
    never_ready: list[int] = []
    try:
        if cfg.external:
            never_ready = m.wait_ready(cfg.ready_timeout_s)
        if never_ready:
            end = RunEnd("failed", f"boats {never_ready} never got ready within {cfg.ready_timeout_s:g} s")
        end_us = m.now_us + int(cfg.duration_s * 1e6)
        step_s = cfg.planner.iteration_s
        with frozen_heap():  # the mission built above lives for the run
            while m.now_us < end_us and end.status == "complete":
                if should_stop():
                    end = RunEnd("interrupted", "stopped by a signal (SIGINT/SIGTERM)")
                    break
                m.run_for(min(step_s, (end_us - m.now_us) / 1e6))
                if progress is not None:
                    progress(m.now_us / 1e6, cfg.duration_s, m.now_us / 1e6 / max(watch.elapsed_s, 1e-9))
                if observer is not None:
                    observer.iteration(m.record())
    except KeyboardInterrupt:
        end = RunEnd("interrupted", "stopped by a signal (SIGINT/SIGTERM)")
    except Exception as exc:  # the run is over: its files say why, and the caller gets the summary
        end = failed_by(exc)
    finally:
        summary = write_results(out, cfg, m.boats, [m.planner.report()], m.now_us / 1e6, end,
                                watch.elapsed_s, {"never_ready": never_ready,
                                                  "links": m.link_counters()}, {"cpu_s": round(cpu.elapsed_s, 3)})
        if m.link_entries():
            write_csv(out / "links.csv", LINK_CSV, link_rows(m.link_entries()))
        m.close()
    if observer is not None:
        observer.finish(summary)
    if figures and summary["status"] == "complete":  # 4 s of drawing would delay a stop: `usv-swarm plot`
        from usv_swarm.figures import draw_run

        draw_run(out)
    return summary
