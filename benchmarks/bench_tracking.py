"""Tracker cost per scan against Stone Soup's, measured in the same run on the same detections.

Rows (issue 15's targets):

- `single`: one sensor, 8 constant-velocity targets, about 12 detections a scan (pd 0.9,
  4.8 false alarms), the default tracker (GNN, constant velocity) against Stone Soup's GNN
  tracker (tests/swarm_planner/stonesoup_reference.py);
- `fleet`: boats on a grid, targets moving (random heading, 1 m/s) in an area scaled with the
  fleet, the simulated sensors (pd 0.9, sigma 2 m, 0.5 false alarms per boat and scan, radius
  50 m, 2 Hz): 20 boats x 20 targets and 200 x 200, default tracker against Stone Soup's GNN;
- `jpda`: 20 x 20 with 4 false alarms per boat and scan, our JPDA (pd and clutter density from
  the sensor model) against Stone Soup's JPDA (PDA hypothesiser, exact by EHM);
- `imm`: the 20 x 20 fleet with the IMM filter, for its cost (Stone Soup 1.9 has no IMM).

One scan = every boat's batch at one time; Stone Soup takes all of a scan's detections as one
set, which is how its MultiTargetTracker takes them. Figures are medians of per-scan wall
times after a warm-up: ours alone, and ours and Stone Soup's alternated scan by scan (`row`
says why both); the machine is shared, so the ratio measured in one run is the figure to
compare (../shared/FIGURES.md).

    python benchmarks/bench_tracking.py [row ...]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the Stone Soup reference, shared with the tests

from autopilot_sim.sensors import SensorConfig, Sensors  # noqa: E402
from autopilot_sim.targets import TargetConfig, Targets  # noqa: E402
from bridge.area import AreaConfig  # noqa: E402
from bridge.rng import RngStreams  # noqa: E402
from swarm_planner.tracking.imm import ImmConfig  # noqa: E402
from swarm_planner.tracking.jpda import JpdaConfig  # noqa: E402
from swarm_planner.tracking.measurement import SensorModel  # noqa: E402
from swarm_planner.tracking.tracker import MultiTargetTracker, TrackerConfig  # noqa: E402
from tests.swarm_planner.stonesoup_reference import batch_of, scenario, stonesoup_tracker  # noqa: E402

#: issue 15's targets: (ours, us per scan at most; ours against Stone Soup, at least)
TARGETS = {"single": (100.0, 100.0), "fleet 20": (400.0, None), "fleet 200": (3000.0, None),
           "jpda 20": (2000.0, 50.0), "imm 20": (None, None)}
WARMUP = 10


def fleet_scans(n: int, count: int, clutter_per_scan: float = 0.5, seed: int = 1):
    """[(time_us, batches)] of n boats and n targets, and the sensor's config."""
    side = int(np.ceil(np.sqrt(n)))
    spacing = 60.0
    half = side * spacing / 2
    g = (np.arange(side) - (side - 1) / 2) * spacing
    boats = np.array([(a, b) for a in g for b in g])[:n]
    rng = RngStreams(seed)
    area = AreaConfig(-half, half, -half, half)
    targets = Targets(tuple(TargetConfig("random_heading", speed_mps=1.0) for _ in range(n)), area, 0.5, rng)
    sensor = SensorConfig(radius_m=50.0, pd_at_zero_range=0.9, pd_at_radius=0.9, position_sigma_m=2.0,
                          clutter_per_scan=clutter_per_scan)
    sensors = Sensors(sensor, np.full(n, 50.0), list(range(1, n + 1)), rng)
    out = []
    for k in range(count):
        targets.step(boats)
        out.append((k * 500_000, sensors.scan(k * 500_000, boats, boats, targets.pos_ne_m)))
    return out, sensor


def row(name: str, data, cfg: TrackerConfig, sensor, ss_kind: str | None, ss_scans: int, **jpda) -> dict:
    """Per-scan medians, in two passes over the scans.

    - Beside Stone Soup: ours and Stone Soup's trackers alternate scan by scan over the first
      `ss_scans` scans, so that both see the same minutes of a shared machine
      (`stonesoup_us_per_scan`, `ours_us_beside_stonesoup`).
    - Alone: a fresh tracker of ours over every scan (`ours_us_per_scan`, against the
      target).

    Each of Stone Soup's scans turns over tens of thousands of Python objects, and the scan
    of ours right after it ran 1.4-2.4x slower for the caches it left (a scan of ours leaves
    Stone Soup's next one next to nothing to refill). So the speed-up, `speedup`, is Stone
    Soup's scan over ours alone, each at its own steady state in the same run;
    `speedup_beside` is over ours right after Stone Soup's, the bound from below."""
    interleaved, theirs = [], []
    if ss_kind is not None:
        tr = MultiTargetTracker(cfg, sensor)
        scans = [(t_us, np.concatenate([b.z for b in batches])) for t_us, batches in data[:ss_scans]]
        stonesoup = iter(stonesoup_tracker(ss_kind, scans, tr.threshold, cfg.gate_probability, **jpda))
        for t_us, batches in data[:ss_scans]:
            t0 = time.perf_counter()
            tr.process(t_us, batches)
            interleaved.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            next(stonesoup)
            theirs.append(time.perf_counter() - t0)
    tr = MultiTargetTracker(cfg, sensor)
    ours = []
    for t_us, batches in data:
        t0 = time.perf_counter()
        tr.process(t_us, batches)
        ours.append(time.perf_counter() - t0)
    us = float(np.median(ours[WARMUP:]) * 1e6)
    out = {"row": name, "detections_per_scan": round(float(np.mean([sum(len(b) for b in bs) for _, bs in data])), 1),
           "ours_us_per_scan": round(us, 1), "confirmed_tracks": int(tr.tracks.confirmed.sum())}
    target_us, target_ratio = TARGETS[name]
    if target_us is not None:
        out["target_us"] = target_us
    if ss_kind is not None:
        settled = min(3, ss_scans - 1)  # Stone Soup's first scans build its tracks
        ss = float(np.median(theirs[settled:]) * 1e6)
        beside = float(np.median(interleaved[settled:]) * 1e6)
        out.update({"stonesoup": ss_kind, "stonesoup_us_per_scan": round(ss, 1), "speedup": round(ss / us, 1),
                    "ours_us_beside_stonesoup": round(beside, 1), "speedup_beside": round(ss / beside, 1)})
        if target_ratio is not None:
            out["target_speedup"] = target_ratio
    return out


def main(rows: list[str]) -> None:
    default = TrackerConfig()
    if "single" in rows:
        data = [(t, [batch_of(t, d)]) for t, _, d in scenario(1, n_targets=8, scans=200, clutter=4.8)]
        print(json.dumps(row("single", data, default, None, "gnn", 60)), flush=True)
    for n, ss_scans in ((20, 40), (200, 10)):
        if f"fleet {n}" in rows or "fleet" in rows:
            data, _ = fleet_scans(n, 60)
            print(json.dumps(row(f"fleet {n}", data, default, None, "gnn", ss_scans)), flush=True)
    if "jpda" in rows:
        data, sensor = fleet_scans(20, 60, clutter_per_scan=4.0)
        model = SensorModel(sensor.pd_at_zero_range, sensor.pd_at_radius, sensor.clutter_per_scan)
        print(json.dumps(row("jpda 20", data, TrackerConfig(association=JpdaConfig()), model, "jpda", 12,
                             pd=0.9, clutter_per_m2=float(model.clutter_per_m2(np.array(50.0))))), flush=True)
    if "imm" in rows:
        data, _ = fleet_scans(20, 60)
        print(json.dumps(row("imm 20", data, TrackerConfig(model=ImmConfig()), None, None, 0)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["single", "fleet", "jpda", "imm"])
