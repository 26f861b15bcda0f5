"""The paper's other experiments, over seeds, for docs/results.md: 5 / 10 / 20 dynamic
targets, pursuit-evasion with 10, and the effect of the sensing radius (paper_10_targets
with all radii 25 m against all 60 m). Mean +- 95 % CI per scenario.

`--inertia`: the paper's claim that boats slow down as the inertia weight falls, on
paper_20_targets with the linear schedule (eq. 3) and the adaptive one: per run, the
correlation of the weight with the swarm's mean speed over the mission (timeseries.csv)
and the mean speed in its first and last quarters.

    python benchmarks/paper_experiments.py [--seeds N] [--workers W] [--inertia]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import multiprocessing as mp
import tempfile
from pathlib import Path

import numpy as np

from bridge.config import from_dict, load_yaml, to_dict
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig
from usv_swarm.stats import mean_ci

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("mean_distance_m", "mean_distance_first_quarter_m", "mean_distance_last_quarter_m", "gospa_mean_m",
        "coverage_final", "exploitation_mean", "average_velocity_mps", "targets_never_tracked")


def _one(job):
    name, data, seed, out = job
    cfg = from_dict(MissionConfig, {**data, "seed": seed}, source=name)
    return name, run_mission(cfg, Path(out) / f"{name}-{seed}", figures=False)["metrics"]


def _inertia_run(job):
    """(schedule, seed, corr(w, mean speed), first-quarter speed, last-quarter speed)."""
    schedule, data, seed, out = job
    cfg = from_dict(MissionConfig, {**data, "seed": seed}, source=f"inertia {schedule}")
    run_dir = Path(out) / f"inertia-{schedule}-{seed}"
    run_mission(cfg, run_dir, figures=False)
    with open(run_dir / "timeseries.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    w = np.array([float(r["inertia"]) for r in rows])
    speed = np.array([float(r["mean_speed_mps"]) for r in rows])
    quarter = len(rows) // 4
    corr = float(np.corrcoef(w, speed)[0, 1]) if w.std() > 0 and speed.std() > 0 else float("nan")
    return schedule, seed, corr, float(speed[:quarter].mean()), float(speed[-quarter:].mean())


def inertia_study(seeds: int, workers: int) -> None:
    base = to_dict(load_yaml(ROOT / "configs" / "paper_20_targets.yaml", MissionConfig))
    with tempfile.TemporaryDirectory() as tmp:
        jobs = []
        for schedule in ("linear", "adaptive"):
            data = json.loads(json.dumps(base))
            data["planner"]["apso"]["inertia"] = schedule
            jobs += [(schedule, data, seed, tmp) for seed in range(1, seeds + 1)]
        with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            for schedule, seed, corr, first, last in pool.map(_inertia_run, jobs):
                print(json.dumps({"inertia": schedule, "seed": seed, "corr_w_speed": round(corr, 3),
                                  "speed_first_quarter_mps": round(first, 2),
                                  "speed_last_quarter_mps": round(last, 2)}), flush=True)


def scenarios() -> dict[str, dict]:
    load = lambda f: to_dict(load_yaml(ROOT / "configs" / f, MissionConfig))  # noqa: E731
    out = {f"{n}_targets": load(f"paper_{n}_targets.yaml") for n in (5, 10, 20)}
    out["pursuit_evasion_10"] = load("pursuit_evasion_10.yaml")
    for r in (25, 60):
        d = load("paper_10_targets.yaml")
        d["world"]["sensing"] = {**d["world"]["sensing"], "radius_range_m": None,
                                 "sensor": {**d["world"]["sensing"]["sensor"], "radius_m": r}}
        out[f"10_targets_radius_{r}m"] = d
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--inertia", action="store_true", help="the inertia-schedule study instead")
    args = ap.parse_args()
    if args.inertia:
        inertia_study(args.seeds, args.workers)
        return
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(name, data, seed, tmp) for name, data in scenarios().items() for seed in range(1, args.seeds + 1)]
        with cf.ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(_one, jobs))
    for name in scenarios():
        mine = [m for n, m in results if n == name]
        row = {"scenario": name, "runs": len(mine)}
        for k in KEYS:
            mean, ci = mean_ci([m.get(k) for m in mine])
            row[k] = [round(mean, 3), round(ci, 3) if ci == ci else None]
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
