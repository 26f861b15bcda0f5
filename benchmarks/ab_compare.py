"""Old code against new, interleaved in one process: the speed-up of a change, on a machine
whose speed swings from minute to minute.

Separate runs of the old and the new code (two processes, minutes apart) can differ by 1.5-2x
on a shared machine, far more than most changes. Here a git revision's packages are extracted
as `old_bridge`, `old_autopilot_sim`, `old_swarm_planner` and `old_usv_swarm` beside the work
tree's, and both run in one process, alternating in short slices, so that both see the same
minutes:

- `mission`: an old and a new in-process `Mission` of `configs/paper_10_targets.yaml`, stepped
  one sim second at a time in turn (noise floor about 1.5 %); it also says whether their
  records (truth, tracks, assignments, timeseries rows) are identical;
- `tracker`: an old and a new tracker on the benchmark's scans (`bench_tracking.py`), scan by
  scan, three passes, median per scan; it also says whether their confirmed tracks are
  bit-identical;
- `fleet`: an old and a new `bench_sitl_fleet.py` fleet (boats, their in-process links and a
  client per boat), stepped one sim second at a time in turn; it also says whether the
  boats' states and every client's frame count are identical.

Both sides' numba kernels are compiled before `mission` and `fleet` are timed (`usv_swarm.warm`).

    python benchmarks/ab_compare.py REV fleet [--boats 1000] [--sim-s 10]
    python benchmarks/ab_compare.py REV mission [--mode per_boat] [--duration-s 40] [--radio LOSS DELAY]
    python benchmarks/ab_compare.py REV tracker [single|20|200|jpda|imm ...]
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import re
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bridge", "autopilot_sim", "swarm_planner", "usv_swarm")
_IMPORT = re.compile(r"^(\s*)(from|import) (" + "|".join(PACKAGES) + r")\b", re.MULTILINE)


def extract_old(rev: str, into: Path) -> None:
    """REV's packages under `into`, renamed old_<name>, their imports of each other too."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *PACKAGES], check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        for member in tar.getmembers():
            if not member.isfile():
                continue
            top, _, rest = member.name.partition("/")
            target = into / f"old_{top}" / rest
            target.parent.mkdir(parents=True, exist_ok=True)
            data = tar.extractfile(member).read()
            if member.name.endswith(".py"):
                data = _IMPORT.sub(r"\1\2 old_\3", data.decode()).encode()
            target.write_bytes(data)


def mission(args, old: dict, new: dict) -> dict:
    def config(pkg: dict):
        cfg = pkg["config"].load_yaml(ROOT / "configs" / "paper_10_targets.yaml", pkg["mission_config"].MissionConfig)
        d = pkg["config"].to_dict(cfg)
        d.update(mode=args.mode, duration_s=args.duration_s)
        if args.radio:
            d["radio"] = {"loss": "bernoulli", "jitter": "normal", "jitter_s": 0.02,
                          "loss_prob": args.radio[0], "delay_s": args.radio[1]}
        return pkg["config"].from_dict(pkg["mission_config"].MissionConfig, d, source="ab_compare")

    times: dict[str, list[float]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory() as tmp:
        runs = {name: pkg["inprocess"].Mission(config(pkg), source="ab_compare", record_dir=Path(tmp) / name)
                for name, pkg in (("old", old), ("new", new))}
        for k in range(int(args.duration_s)):
            for name in (("old", "new") if k % 2 == 0 else ("new", "old")):
                t0 = time.perf_counter()
                runs[name].run_for(1.0)
                times[name].append(time.perf_counter() - t0)
        records = {}
        for name, m in runs.items():  # truth, tracks, assignments and timeseries rows
            r = m.record()
            records[name] = repr((r.truth_rows, r.track_rows, r.assignment_rows, r.truth_series, r.planner_series))
            m.close()
    return {"case": f"mission {args.mode} {args.duration_s:g} s" + (f" radio {args.radio}" if args.radio else ""),
            "old_s": round(sum(times["old"]), 3), "new_s": round(sum(times["new"]), 3),
            "new_over_old": round(sum(times["new"]) / sum(times["old"]), 3),
            "identical": records["old"] == records["new"]}


def tracker(case: str, old: dict, new: dict) -> dict:
    import bench_tracking as bt

    from tests.swarm_planner.stonesoup_reference import batch_of, scenario

    sensor = None
    if case == "single":
        data = [(t, [batch_of(t, d)]) for t, _, d in scenario(1, n_targets=8, scans=200, clutter=4.8)]
    elif case == "jpda":
        data, sensor = bt.fleet_scans(20, 60, clutter_per_scan=4.0)
    else:
        data = bt.fleet_scans(20 if case == "imm" else int(case), 60)[0]

    def make(pkg: dict):
        t = pkg["tracker"]
        cfg = (t.TrackerConfig(association=pkg["jpda"].JpdaConfig()) if case == "jpda"
               else t.TrackerConfig(model=pkg["imm"].ImmConfig()) if case == "imm" else t.TrackerConfig())
        model = (pkg["measurement"].SensorModel(sensor.pd_at_zero_range, sensor.pd_at_radius, sensor.clutter_per_scan)
                 if sensor is not None else None)
        return t.MultiTargetTracker(cfg, model)

    times: dict[str, list[float]] = {"old": [], "new": []}
    digests = {}
    for rep in range(3):
        trackers = {"old": make(old), "new": make(new)}
        hashes = {name: hashlib.sha256() for name in trackers}
        for i, (t_us, batches) in enumerate(data):
            for name in (("old", "new") if (rep + i) % 2 == 0 else ("new", "old")):  # each first as often
                t0 = time.perf_counter()
                trackers[name].process(t_us, batches)
                times[name].append(time.perf_counter() - t0)
                ids, x, P = trackers[name].confirmed(t_us)
                hashes[name].update(ids.tobytes() + x.tobytes() + P.tobytes())
        digests = {name: h.hexdigest() for name, h in hashes.items()}
    old_us, new_us = (float(np.median(times[n])) * 1e6 for n in ("old", "new"))
    return {"case": f"tracker {case}", "old_us_per_scan": round(old_us, 1), "new_us_per_scan": round(new_us, 1),
            "new_over_old": round(new_us / old_us, 3), "identical": digests["old"] == digests["new"]}


def fleet(args) -> dict:
    import bench_sitl_fleet as bf

    if args.sim_s < 1 or args.sim_s != int(args.sim_s):
        raise SystemExit(f"--sim-s: a whole number of sim seconds, at least 1 (got {args.sim_s:g})")
    benches = {"old": bf.FleetBench(args.boats, bf.packages("old_")), "new": bf.FleetBench(args.boats)}
    times: dict[str, float] = {"old": 0.0, "new": 0.0}
    ticks_per_s = benches["new"].host.cfg.loop_rate_hz
    for k in range(int(args.sim_s)):
        for name in (("old", "new") if k % 2 == 0 else ("new", "old")):
            bench = benches[name]
            t0 = time.perf_counter()
            for _ in range(ticks_per_s):
                bench.tick()
            times[name] += time.perf_counter() - t0

    def state(bench) -> bytes:
        dyn = bench.host.fleet.dyn
        counts = np.array([(c.link.counters.frames_in, c.link.counters.frames_out) for c in bench.clients])
        return b"".join(a.tobytes() for a in (dyn.north_m, dyn.east_m, dyn.yaw_rad, dyn.surge_mps, counts))
    return {"case": f"fleet {args.boats} boats {args.sim_s:g} s", "old_s": round(times["old"], 3),
            "new_s": round(times["new"], 3), "new_over_old": round(times["new"] / times["old"], 3),
            "identical": state(benches["old"]) == state(benches["new"])}


def check_apart() -> None:
    """Raise if some old_* module holds a function, class or module of the work tree's
    packages: an import the renaming missed would time the new code as the old."""
    for name, module in list(sys.modules.items()):
        if not name.startswith("old_"):
            continue
        for attr, value in vars(module).items():
            origin = value.__name__ if isinstance(value, type(sys)) else getattr(value, "__module__", None)
            if isinstance(origin, str) and origin.split(".")[0] in PACKAGES:
                raise RuntimeError(f"{name}.{attr} comes from the work tree's {origin}: an import was not renamed")


def warm() -> None:
    """Compile both sides' kernels before anything is timed: the old revision's copy is fresh
    (its numba cache empty), and the work tree's cache is stale wherever the change edited
    a kernel's sources. A revision without `usv_swarm.warm` is timed as it comes."""
    import importlib
    import importlib.util
    for prefix in ("old_", ""):
        if importlib.util.find_spec(f"{prefix}usv_swarm.warm") is not None:
            importlib.import_module(f"{prefix}usv_swarm.warm").warm()


def load(prefix: str) -> dict:
    import importlib
    names = {"config": "bridge.config", "inprocess": "usv_swarm.inprocess", "mission_config": "usv_swarm.mission_config",
             "tracker": "swarm_planner.tracking.tracker", "jpda": "swarm_planner.tracking.jpda",
             "imm": "swarm_planner.tracking.imm", "measurement": "swarm_planner.tracking.measurement"}
    return {key: importlib.import_module(prefix + name) for key, name in names.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the git revision to compare the work tree against")
    sub = ap.add_subparsers(dest="what", required=True)
    m = sub.add_parser("mission")
    m.add_argument("--mode", choices=("central", "per_boat"), default="per_boat")
    m.add_argument("--duration-s", type=float, default=40.0)
    m.add_argument("--radio", type=float, nargs=2, metavar=("LOSS", "DELAY_S"), default=None)
    f = sub.add_parser("fleet")
    f.add_argument("--boats", type=int, default=1000)
    f.add_argument("--sim-s", type=float, default=10.0)
    t = sub.add_parser("tracker")
    t.add_argument("cases", nargs="*", default=["single", "20", "200", "jpda", "imm"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        extract_old(args.rev, Path(tmp))
        sys.path[:0] = [tmp, str(ROOT), str(ROOT / "benchmarks")]  # old_*, the work tree, bench_tracking
        old, new = load("old_"), load("")
        if args.what != "tracker":  # the tracker's median of three passes leaves the first one's compiles out
            warm()
        check_apart()  # the modules the warm-ups imported too
        if args.what == "fleet":
            rows = [fleet(args)]
        elif args.what == "mission":
            rows = [mission(args, old, new)]
        else:
            rows = [tracker(c, old, new) for c in args.cases]
        check_apart()
    for row in rows:
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
