"""Wall time and real-time factor of `configs/paper_20_targets.yaml` (20 boats, 20 moving
targets, 600 s), in process and as separate processes, central or per boat. Targets (issue
13): in process >= 200x real time central, >= 50x per boat; processes within 1.5x of in
process. The processes run's `ticks_waited` says how often the boats waited for the planners,
and `cpu_s` the CPU seconds of all its processes (`coordinator_cpu_s` the boats' side's).
Per boat, `--planner-processes N` runs the boats' planners in N processes instead of one a boat.

    python benchmarks/bench_run.py [--duration-s S] [--mode central|per_boat] [--planner-processes N]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import tempfile
from pathlib import Path

from bridge.config import load_yaml
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig
from usv_swarm.processes import run_processes

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=None, help="override the 600 s")
    ap.add_argument("--mode", choices=("central", "per_boat"), default="central")
    ap.add_argument("--planner-processes", type=int, default=None,
                    help="per boat: the boats' planners in this many processes (default one a boat)")
    args = ap.parse_args()
    cfg = load_yaml(ROOT / "configs" / "paper_20_targets.yaml", MissionConfig)
    cfg = dataclasses.replace(cfg, mode=args.mode)
    if args.duration_s:
        cfg = dataclasses.replace(cfg, duration_s=args.duration_s)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        processes = functools.partial(run_processes, planner_processes=args.planner_processes)
        for name, run in (("inprocess", run_mission), ("processes", processes)):
            s = run(cfg, Path(tmp) / name, figures=False)
            rows.append({"deploy": name, "mode": args.mode, "sim_s": s["sim_time_s"], **s["wall"]})
            print(json.dumps(rows[-1]), flush=True)
    print(json.dumps({"processes_over_inprocess": round(rows[1]["seconds"] / rows[0]["seconds"], 2),
                      "cpu_over_inprocess": round(rows[1]["cpu_s"] / rows[0]["cpu_s"], 2)}))


if __name__ == "__main__":
    main()
