"""`usv-swarm sweep`: expansion and checks, local processes against a Dask cluster on
loopback, interruption and resumption."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bridge.config import ConfigError
from bridge.linkem import LinkModel
from usv_swarm.sweep import load_sweep, sweep

CLI = Path(sys.executable).parent / "usv-swarm"
BASE = {
    "name": "tiny", "seed": 2, "duration_s": 8,
    "fleet": {"count": 3, "spacing_m": 10},
    "world": {"area": {"north_min_m": -60, "north_max_m": 60, "east_min_m": -60, "east_max_m": 60},
              "target_count": 2, "sensing": {"sensor": {"radius_m": 30}}},
    "radio": {"loss": "bernoulli"},
}


def _write(tmp_path: Path, **spec) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "base": BASE, **spec}, sort_keys=False))
    return path


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_grid_crossed_with_a_list_and_seeds_expands_to_checked_scenarios(tmp_path):
    spec = load_sweep(_write(tmp_path, set={"duration_s": 5},
                             grid={"radio.loss_prob": [0.0, 0.3], "mode": ["central", "per_boat"]},
                             runs=[{"planner.pattern.kind": "spiral"}, {"planner.pattern.kind": "lawnmower"}], seeds=2))
    assert len(spec.jobs) == 2 * 2 * 2 * 2
    assert spec.params == ["planner.pattern.kind", "radio.loss_prob", "mode", "seed"]
    j = spec.jobs[5]
    assert j.changes == {"planner.pattern.kind": "spiral", "radio.loss_prob": 0.3, "mode": "central", "seed": 3}
    assert j.data["radio"]["loss_prob"] == 0.3 and j.data["duration_s"] == 5 and j.data["seed"] == 3
    assert j.data["planner"]["pattern"]["kind"] == "spiral"
    assert len({job.run_id for job in spec.jobs}) == len(spec.jobs)
    assert load_sweep(tmp_path / "sweep.yaml").jobs[5].run_id == j.run_id  # stable across loads


def test_a_null_section_is_created_and_bad_changes_are_named(tmp_path):
    spec = load_sweep(_write(tmp_path, grid={"dataplane_link.state.delay_s": [0.5]}))
    assert spec.jobs[0].data["dataplane_link"]["state"] == {**_model_dict(), "delay_s": 0.5}
    with pytest.raises(ConfigError, match=r"run 0.*loss_probability"):
        load_sweep(_write(tmp_path, grid={"radio.loss_probability": [0.1]}))
    with pytest.raises(ConfigError, match=r"run 1.*loss_prob"):
        load_sweep(_write(tmp_path, grid={"radio.loss_prob": [0.1, 1.5]}))
    with pytest.raises(ConfigError, match="not a section"):
        load_sweep(_write(tmp_path, grid={"seed.x": [1]}))
    with pytest.raises(ConfigError, match="grid.mode"):
        load_sweep(_write(tmp_path, grid={"mode": []}))
    with pytest.raises(ConfigError, match="seeds"):
        load_sweep(_write(tmp_path, grid={"seed": [1, 2]}, seeds=2))


def _model_dict() -> dict:
    from bridge.config import to_dict

    return to_dict(LinkModel())


def test_a_dask_cluster_on_loopback_gives_the_results_of_local_processes(tmp_path):
    from distributed import LocalCluster

    spec = load_sweep(_write(tmp_path, grid={"radio.loss_prob": [0.0, 0.5], "mode": ["central", "per_boat"]}))
    local = sweep(spec, tmp_path / "local", workers=2, log=lambda line: None)
    assert local == {"ran": 4, "skipped": 0, "failed": [], "interrupted": False, "total": 4}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        on_dask = subprocess.run([str(CLI), "sweep", str(tmp_path / "sweep.yaml"), "--out", str(tmp_path / "dask"),
                                  "--cluster", cluster.scheduler_address], capture_output=True, text=True, timeout=300)
    assert on_dask.returncode == 0, on_dask.stderr
    assert "4 ran, 0 skipped, 0 failed of 4" in on_dask.stdout
    a, b = (tmp_path / "local" / "results.csv").read_bytes(), (tmp_path / "dask" / "results.csv").read_bytes()
    assert a == b
    rows = _rows(tmp_path / "local" / "results.csv")
    assert [(r["radio.loss_prob"], r["mode"]) for r in rows] == [
        ("0.0", "central"), ("0.0", "per_boat"), ("0.5", "central"), ("0.5", "per_boat")]
    ratio = {(r["radio.loss_prob"], r["mode"]): float(r["link_delivery_ratio"]) for r in rows}
    assert ratio[("0.0", "central")] == 1.0 and 0.4 < ratio[("0.5", "central")] < 0.6
    assert len(_rows(tmp_path / "local" / "summary.csv")) == 4
    assert (tmp_path / "local" / "figures" / "coverage_final.png").stat().st_size > 0


def test_an_interrupted_sweep_keeps_its_results_and_resumes_where_it_stopped(tmp_path):
    path = _write(tmp_path, set={"duration_s": 120}, grid={"radio.delay_s": [0.0, 0.1, 0.2, 0.3, 0.4]})
    out = tmp_path / "out"
    proc = subprocess.Popen([str(CLI), "sweep", str(path), "--out", str(out), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:  # stop once the first run is in results.csv
        if " done (run " in line:
            proc.send_signal(signal.SIGINT)
            break
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    first = _rows(out / "results.csv")
    assert 1 <= len(first) < 5
    stamps = {r["run"]: (out / "runs" / r["run"] / "summary.json").stat().st_mtime_ns for r in first}
    again = subprocess.run([str(CLI), "sweep", str(path), "--out", str(out), "--workers", "1"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(first)} already finished, {5 - len(first)} to run" in again.stdout
    rows = _rows(out / "results.csv")
    assert [r["radio.delay_s"] for r in rows] == ["0.0", "0.1", "0.2", "0.3", "0.4"]
    assert rows[: len(first)] == first
    assert {r: (out / "runs" / r / "summary.json").stat().st_mtime_ns for r in stamps} == stamps


def test_two_runs_that_are_one_scenario_are_refused_by_name(tmp_path):
    with pytest.raises(ConfigError, match=r"run 1 \(mode=central\) is the same scenario as run 0"):
        load_sweep(_write(tmp_path, runs=[{}, {"mode": "central"}]))
    with pytest.raises(ConfigError, match="seeds"):
        load_sweep(_write(tmp_path, set={"seed": 5}, seeds=2))


def test_paired_changes_are_each_runs_change_against_its_seeds_baseline_run(tmp_path):
    """paired.csv pairs every run with the baseline run of its seed and its other changes:
    the change of each metric, averaged over the pairs, is what results.csv gives run by run."""
    path = _write(tmp_path, grid={"radio.loss_prob": [0.0, 0.6], "mode": ["central", "per_boat"]}, seeds=2,
                  metrics=["coverage_final", "mean_distance_m"], baseline={"radio.loss_prob": 0.0})
    out = tmp_path / "out"
    sweep(load_sweep(path), out, workers=2, log=lambda line: None)
    runs = _rows(out / "results.csv")
    paired = _rows(out / "paired.csv")
    assert [(r["radio.loss_prob"], r["mode"], r["pairs"]) for r in paired] == [("0.6", "central", "2"),
                                                                              ("0.6", "per_boat", "2")]
    for row in paired:
        changes = []
        for run in runs:
            if (run["radio.loss_prob"], run["mode"]) != ("0.6", row["mode"]):
                continue
            base = next(b for b in runs if (b["radio.loss_prob"], b["mode"], b["seed"]) == ("0.0", row["mode"], run["seed"]))
            changes.append(float(run["mean_distance_m"]) - float(base["mean_distance_m"]))
        assert float(row["d_mean_distance_m"]) == pytest.approx(sum(changes) / len(changes), abs=1e-9)
        spread = abs(changes[0] - changes[1]) / 2  # two pairs: the CI is t(0.975, 1) x |a - b| / 2
        assert float(row["d_mean_distance_m_ci95"]) == pytest.approx(12.7062047 * spread, rel=1e-6)
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "paired_tables.py"
    shown = subprocess.run([sys.executable, str(script), str(out), "--keys", "radio.loss_prob"],
                           capture_output=True, text=True, check=True).stdout
    for row in paired:  # the docs' tables: the same changes, rounded, in bold where the CI excludes 0
        d, half = float(row["d_mean_distance_m"]), float(row["d_mean_distance_m_ci95"])
        text = f"{d:+.1f} ± {half:.1f}".replace("-", "−")
        assert (f"**{text}**" if abs(d) > half else f" {text} ") in shown


def test_a_baseline_must_name_grid_keys_and_values(tmp_path):
    with pytest.raises(ConfigError, match=r"baseline\.mode.*not a grid key"):
        load_sweep(_write(tmp_path, grid={"radio.loss_prob": [0.0, 0.5]}, baseline={"mode": "central"}))
    with pytest.raises(ConfigError, match=r"baseline\.radio\.loss_prob.*0\.1 is not one of"):
        load_sweep(_write(tmp_path, grid={"radio.loss_prob": [0.0, 0.5]}, baseline={"radio.loss_prob": 0.1}))
