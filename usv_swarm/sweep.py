"""`usv-swarm sweep`: one base scenario, many changes to it, run in parallel, resumable,
tabulated and plotted.

A sweep file::

    name: loss_latency
    base: paper_10_targets      # a scenario file (relative to this file), a packaged name, or a mapping
    set: {duration_s: 300, radio: {loss: bernoulli}}   # changes made to every run (optional)
    grid:                            # the Cartesian product of these, by dotted path
      radio.loss_prob: [0.0, 0.1, 0.3]
      mode: [central, per_boat]
    runs:                            # and/or a list of changes, each crossed with the grid
      - {planner.pattern.kind: spiral}
    seeds: 3                         # replicates: the base seed, +1, +2 (optional)
    metrics: [coverage_final, gospa_mean_m]   # results.csv columns (optional)
    baseline: {radio.loss_prob: 0.0}  # the reference cell of paired.csv (optional)

Every run is a full scenario, checked before anything runs (an error names the sweep file,
the run and its changes). A run's directory is named by a hash of its resolved scenario, so
a re-started sweep skips the runs that completed (their summary.json's `status` says so) and
re-runs a changed, interrupted or failed one. Killing the sweep process (even by SIGKILL)
ends its worker processes too. Runs execute on local processes, or on a Dask distributed cluster (one engine
behind `concurrent.futures`: `distributed.Client.get_executor`). `results.csv` (one row per
run: its changes, seed and metrics) is rewritten atomically as each run finishes;
`summary.csv` holds the mean and 95 % confidence interval per combination of changes, over
seeds; `figures/<metric>.png` plots each metric against each swept variable. With a
`baseline` (values of grid keys), `paired.csv` gives each other combination's change
against it, run by run: every run is paired with the baseline run that differs from it only
in the baseline's keys (the same seed, so the same targets and sensor noise), and each
metric's change is the mean and 95 % CI over the pairs. Runs of one seed share so much
that paired changes are far tighter than differences of `summary.csv`'s means. On a Dask
cluster the workers write the run directories, so `--out` must be a filesystem they share
with the client (a sweep resumes from what it finds there).
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import itertools
import json
import math
import os
import signal
from dataclasses import dataclass
from pathlib import Path

from bridge.config import ConfigError, from_dict, load_yaml_mapping, to_dict
from bridge.recording import write_csv, write_json
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig
from usv_swarm.scenario_library import resolve
from usv_swarm.stats import mean_ci
from usv_swarm.supervise import exit_with

DEFAULT_METRICS = ("coverage_final", "gospa_mean_m", "mean_distance_m", "mean_distance_last_quarter_m",
                   "convergence_time_s", "targets_never_tracked", "exploitation_mean", "link_delivery_ratio")


@dataclass(frozen=True)
class Job:
    """One run of a sweep: its position, its changes (dotted path -> value) and scenario."""

    index: int
    changes: dict
    data: dict

    @property
    def run_id(self) -> str:
        blob = json.dumps(self.data, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]


@dataclass(frozen=True)
class Sweep:
    name: str
    jobs: list[Job]
    params: list[str]
    metrics: tuple[str, ...]
    #: grid key -> value: the reference cell of `paired.csv` (empty: no pairing)
    baseline: dict


def set_path(data: dict, path: str, value, where: str) -> None:
    """Set `data[a][b]...` for the dotted `path`, creating absent or null sections."""
    keys = path.split(".")
    node = data
    for i, k in enumerate(keys[:-1]):
        child = node.get(k)
        if child is None:
            child = node[k] = {}
        elif not isinstance(child, dict):
            raise ConfigError(where, ".".join(keys[: i + 1]), f"is {child!r}, not a section: cannot set {path}")
        node = child
    node[keys[-1]] = value


def _changes(raw, where: str) -> dict:
    if raw is None:
        return {}
    if not isinstance(raw, dict) or not all(isinstance(k, str) and k for k in raw):
        raise ConfigError(where, "", f"expected a mapping of dotted paths to values, got {raw!r}")
    return dict(raw)


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file: every run's scenario is parsed before any runs."""
    path = resolve(path)
    src = str(path)
    spec = load_yaml_mapping(path)
    unknown = set(spec) - {"name", "description", "base", "set", "grid", "runs", "seeds", "metrics", "baseline"}
    if unknown:
        raise ConfigError(src, ", ".join(sorted(unknown)), "unknown sweep keys (expected name, description, base, "
                          "set, grid, runs, seeds, metrics, baseline)")
    base = spec.get("base")
    if isinstance(base, str):  # a file beside the sweep file, else a packaged scenario's name
        beside = path.parent / base
        base = load_yaml_mapping(beside if beside.is_file() else resolve(base))
    elif not isinstance(base, dict):
        raise ConfigError(src, "base", "expected a scenario file name or a scenario mapping")
    common = _changes(spec.get("set"), f"{src}: set")
    grid = _changes(spec.get("grid"), f"{src}: grid")
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(src, f"grid.{k}", f"expected a non-empty list of values, got {values!r}")
    runs = spec.get("runs") or [{}]
    if not isinstance(runs, list):
        raise ConfigError(src, "runs", "expected a list of mappings of dotted paths to values")
    runs = [_changes(r, f"{src}: runs[{i}]") for i, r in enumerate(runs)]
    seeds = spec.get("seeds", 1)
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise ConfigError(src, "seeds", f"expected a positive integer, got {seeds!r}")
    if seeds > 1 and ("seed" in grid or "seed" in common or any("seed" in r for r in runs)):
        raise ConfigError(src, "seeds", "seeds replicate the base seed: do not also sweep `seed`")
    metrics = tuple(spec.get("metrics") or DEFAULT_METRICS)
    baseline = _changes(spec.get("baseline"), f"{src}: baseline")
    for k, v in baseline.items():
        if k not in grid:
            raise ConfigError(src, f"baseline.{k}", f"is not a grid key (grid: {', '.join(grid) or 'none'})")
        if v not in grid[k]:
            raise ConfigError(src, f"baseline.{k}", f"{v!r} is not one of the grid's values {grid[k]!r}")
    defaults = to_dict(from_dict(MissionConfig, {**base}, source=f"{src}: base"))
    base_seed = defaults["seed"]
    params = list(dict.fromkeys([*(k for r in runs for k in r), *grid]))
    jobs = []
    for run in runs:
        for values in itertools.product(*grid.values()):
            for k in range(seeds):
                changes = {**run, **dict(zip(grid, values))}
                if seeds > 1:
                    changes["seed"] = base_seed + k
                data = json.loads(json.dumps(defaults))
                where = f"{src}: run {len(jobs)} {_label(changes)}"
                for p, v in {**common, **changes}.items():
                    set_path(data, p, v, where)
                data = to_dict(from_dict(MissionConfig, data, source=where))
                jobs.append(Job(len(jobs), changes, data))
    ids: dict[str, Job] = {}
    for job in jobs:
        twin = ids.setdefault(job.run_id, job)
        if twin is not job:
            raise ConfigError(src, "", f"run {job.index} {_label(job.changes)} is the same scenario as run "
                              f"{twin.index} {_label(twin.changes)}")
    if seeds > 1:
        params.append("seed")
    return Sweep(str(spec.get("name") or path.stem), jobs, params, metrics, baseline)


def _label(changes: dict) -> str:
    return "(" + ", ".join(f"{k}={v}" for k, v in changes.items()) + ")"


def row_of(summary: dict, metrics: tuple[str, ...]) -> dict:
    """A run's metrics from its summary.json; `link_delivery_ratio` is the share of what was
    sent over every emulated link that arrived intact, once (duplicates and corrupted
    packets left out; NaN with no emulated link)."""
    m = summary["metrics"]
    links = summary.get("links") or {}
    sent = sum(c.get("sent", 0) for c in links.values())
    intact = sum(c.get("delivered", 0) - c.get("duplicated", 0) - c.get("corrupted", 0) for c in links.values())
    derived = {"link_delivery_ratio": intact / sent if sent else math.nan}
    return {k: derived[k] if k in derived else m.get(k) for k in metrics}


def run_job(data: dict, out: str, source: str) -> dict:
    """Run one scenario to its directory (on a worker process) and return its summary."""
    cfg = from_dict(MissionConfig, data, source=source)
    return run_mission(cfg, Path(out), source=source, figures=False)


def finished(run_dir: Path) -> dict | None:
    """The summary of a run that completed (status `complete`), None otherwise: a resumed
    sweep re-runs interrupted and failed runs, and those whose summary predates the status."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and summary.get("status") == "complete" else None


def _worker_init(sweep_pid: int) -> None:
    """Worker processes leave Ctrl-C to the sweep, which lets running runs finish, and exit
    if the sweep process dies (even by SIGKILL): no orphan keeps running."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with(sweep_pid)


def sweep(spec: Sweep, out: Path, workers: int = 1, cluster: str | None = None, should_stop=lambda: False,
          log=print) -> dict:
    """Run every job of `spec` not finished yet in `out`; returns counts of ran, skipped,
    failed and whether it was interrupted. results.csv, summary.csv and figures follow."""
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    write_json(out / "sweep.json", {"name": spec.name, "params": spec.params, "metrics": list(spec.metrics),
                                    "runs": [{"index": j.index, "run": j.run_id, "changes": j.changes} for j in spec.jobs]})
    rows: dict[int, dict] = {}
    todo = []
    for job in spec.jobs:
        done = finished(out / "runs" / job.run_id)
        if done is not None:
            rows[job.index] = row_of(done, spec.metrics)
        else:
            todo.append(job)
    skipped = len(rows)
    log(f"sweep {spec.name}: {len(spec.jobs)} runs, {skipped} already finished, {len(todo)} to run")
    failed: list[str] = []
    interrupted = False
    if todo:
        executor, client = _executor(workers, cluster)
        pending: dict = {}
        try:
            pending.update({executor.submit(run_job, j.data, str(out / "runs" / j.run_id),
                                            f"sweep {spec.name} run {j.index}"): j for j in todo})
            while pending:
                if should_stop() and not interrupted:
                    interrupted = True
                    cancelled = [f for f in pending if f.cancel()]
                    for f in cancelled:
                        pending.pop(f)
                    log(f"sweep {spec.name}: stopping, {len(cancelled)} runs not started, waiting for {len(pending)}")
                    continue
                done, _ = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    job = pending.pop(f)
                    try:
                        summary = f.result()
                        if summary["status"] != "complete":
                            raise RuntimeError(f"{summary['status']}: {summary['reason']}")
                        rows[job.index] = row_of(summary, spec.metrics)
                    except Exception as exc:  # a run's error is reported, the sweep goes on
                        failed.append(f"run {job.index} {_label(job.changes)}: {exc}")
                        log(f"sweep {spec.name}: run {job.index} failed: {exc}")
                        continue
                    _write_results(out, spec, rows)
                    log(f"sweep {spec.name}: {len(rows)}/{len(spec.jobs)} done (run {job.index} {_label(job.changes)})")
        finally:
            for f in pending:
                f.cancel()
            executor.shutdown(wait=True)
            if client is not None:
                client.close()
    _write_results(out, spec, rows)
    if rows:
        _write_summary(out, spec, rows)
        if spec.baseline:
            _write_paired(out, spec, rows)
    return {"ran": len(rows) - skipped, "skipped": skipped, "failed": failed, "interrupted": interrupted,
            "total": len(spec.jobs)}


def _executor(workers: int, cluster: str | None):
    """(executor, client): local processes, or a Dask distributed cluster at `cluster`."""
    if cluster is not None:
        from distributed import Client

        client = Client(cluster)
        return client.get_executor(pure=False), client
    import multiprocessing as mp

    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                  initializer=_worker_init, initargs=(os.getpid(),)), None


def _cell(v):
    return json.dumps(v, sort_keys=True) if isinstance(v, (dict, list)) else v


def _write_results(out: Path, spec: Sweep, rows: dict[int, dict]) -> None:
    head = ["run", "index", *spec.params, *spec.metrics]
    lines = []
    for job in spec.jobs:
        if job.index in rows:
            lines.append([job.run_id, job.index, *_key(job.changes, spec.params),
                          *(rows[job.index].get(m) for m in spec.metrics)])
    write_csv(out / "results.csv", head, lines)


def _varied(spec: Sweep) -> list[str]:
    """The swept parameters but the seed: what a cell of summary.csv and paired.csv is."""
    return [p for p in spec.params if p != "seed"]


def _key(changes: dict, params: list[str]) -> tuple:
    return tuple(_cell(changes.get(p)) for p in params)


def _write_summary(out: Path, spec: Sweep, rows: dict[int, dict]) -> None:
    """summary.csv: mean and 95 % CI per combination of changes (over seeds), and figures."""
    from usv_swarm.figures import draw_sweep

    varied = _varied(spec)
    groups: dict[tuple, list[dict]] = {}
    for job in spec.jobs:
        if job.index in rows:
            groups.setdefault(_key(job.changes, varied), []).append(rows[job.index])
    head = [*varied, "runs", *(c for m in spec.metrics for c in (m, m + "_ci95"))]
    table = []
    for key, members in groups.items():
        cells = []
        for m in spec.metrics:
            cells.extend(mean_ci([r.get(m) for r in members]))
        table.append([*key, len(members), *cells])
    write_csv(out / "summary.csv", head, table)
    points = [({p: _cell(job.changes.get(p)) for p in varied}, rows[job.index]) for job in spec.jobs if job.index in rows]
    draw_sweep(points, varied, spec.metrics, out / "figures")


def _write_paired(out: Path, spec: Sweep, rows: dict[int, dict]) -> None:
    """paired.csv: per combination of changes other than the baseline's, the mean and 95 % CI
    of each metric's change against its baseline run (same changes but the baseline's keys,
    same seed), over the pairs that both finished (`pairs`); a metric undefined in a run of
    a pair (NaN: a swarm that never converged) leaves that pair out of its mean."""
    by_key = {_key(job.changes, spec.params): job for job in spec.jobs}
    varied = _varied(spec)
    deltas: dict[tuple, list[dict]] = {}
    for job in spec.jobs:
        ref = by_key.get(_key({**job.changes, **spec.baseline}, spec.params))
        if ref is None or ref is job or job.index not in rows or ref.index not in rows:
            continue
        run, base = rows[job.index], rows[ref.index]
        change = {m: (run[m] - base[m] if isinstance(run.get(m), (int, float)) and isinstance(base.get(m), (int, float))
                      else None) for m in spec.metrics}
        deltas.setdefault(_key(job.changes, varied), []).append(change)
    head = [*varied, "pairs", *(c for m in spec.metrics for c in ("d_" + m, "d_" + m + "_ci95"))]
    table = []
    for cell, members in deltas.items():
        table.append([*cell, len(members), *(x for m in spec.metrics for x in mean_ci([d[m] for d in members]))])
    write_csv(out / "paired.csv", head, table)
