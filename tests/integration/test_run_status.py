"""Honest run status and a dead or silent participant that never hangs a run: real errors,
real signals and real SIGKILLs of planner, coordinator and sweep processes, with the
detection and stop times measured against issue 13's and 14's bounds."""

from __future__ import annotations

import csv
import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
import yaml

from bridge.clock import Stopwatch
from bridge.config import from_dict
from tests.integration.test_run import _logged_sim_s
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig
from usv_swarm.sweep import finished

CLI = Path(sys.executable).parent / "usv-swarm"
SMALL = {
    "name": "small", "seed": 4, "duration_s": 20,
    "fleet": {"count": 4, "spacing_m": 10},
    "world": {"area": {"north_min_m": -80, "north_max_m": 80, "east_min_m": -80, "east_max_m": 80},
              "target_count": 2, "sensing": {"sensor": {"radius_m": 40}}},
}
THREE = {"count": 3, "spacing_m": 10}  # per-boat runs with three planner processes (CPU is shared)
DETECT_S = 3.0  # a lost process is detected (and the run's summary written) within this
STOP_S = 2.0  # SIGINT / SIGTERM stop a run within this
ORPHAN_S = 5.0  # after the coordinator is killed, no planner is alive after this


def _cfg(**over) -> MissionConfig:
    return from_dict(MissionConfig, {**SMALL, **over}, source="test")


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _files_complete(out: Path) -> list[dict]:
    """The run directory's files are whole (no temporary left) and timeseries.csv parses."""
    assert not list(out.rglob(".*.tmp")), list(out.rglob(".*.tmp"))
    for name in ("scenario.yaml", "summary.json", "timeseries.csv", "tracks.csv", "truth.csv"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "timeseries.csv", newline="") as f:
        return list(csv.DictReader(f))


class _Raise:
    """A progress callback that raises once the run passes `at_s` of sim time."""

    def __init__(self, at_s: float) -> None:
        self.at_s = at_s

    def __call__(self, sim_s: float, duration_s: float, rtf: float) -> None:
        if sim_s >= self.at_s:
            raise RuntimeError(f"boom at {sim_s:g} s")


def test_a_complete_run_says_so_and_an_error_in_the_loop_ends_it_as_failed_with_its_files(tmp_path):
    ok = run_mission(_cfg(duration_s=5), tmp_path / "ok", figures=False)
    assert (ok["status"], ok["reason"], ok["interrupted"]) == ("complete", "", False)
    assert finished(tmp_path / "ok")["sim_time_s"] == ok["sim_time_s"] == 5.0
    bad = run_mission(_cfg(), tmp_path / "bad", progress=_Raise(6.0), figures=False)
    assert bad["status"] == "failed" and not bad["interrupted"]
    assert bad["reason"].startswith("RuntimeError: boom at 6 s (at test_run_status.py:")
    assert 6.0 <= bad["sim_time_s"] < 7.0 and _summary(tmp_path / "bad")["reason"] == bad["reason"]
    rows = _files_complete(tmp_path / "bad")
    assert [float(r["time_s"]) for r in rows] == [0.02, 1.02, 2.02, 3.02, 4.02, 5.02]  # every iteration so far
    assert finished(tmp_path / "bad") is None  # a resumed sweep runs it again
    stopped = run_mission(_cfg(), tmp_path / "stopped", should_stop=lambda: True, figures=False)
    assert (stopped["status"], stopped["interrupted"]) == ("interrupted", True)
    assert finished(tmp_path / "stopped") is None


def test_external_boats_that_never_get_ready_fail_the_run_by_name(tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as silent:  # accepts, never speaks MAVLink
        port = silent.getsockname()[1]
        cfg = _cfg(external=[{"url": f"tcp:127.0.0.1:{port}", "sysid": 7}], ready_timeout_s=1.0,
                   world={**SMALL["world"], "target_count": 1})
        summary = run_mission(cfg, tmp_path / "ext", figures=False)
    assert summary["status"] == "failed" and summary["never_ready"] == [7]
    assert summary["reason"] == "boats [7] never got ready within 1 s" and summary["sim_time_s"] < 2
    _files_complete(tmp_path / "ext")


def _scenario(tmp_path: Path, **over) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({**SMALL, "duration_s": 3600, **over}))
    return path


def _start(tmp_path: Path, scenario: Path, *extra: str) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "run"
    proc = subprocess.Popen([str(CLI), "run", str(scenario), "--out", str(out), "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, out


def _fork_servers(proc: subprocess.Popen) -> list[psutil.Process]:
    """The process's fork servers (`multiprocessing.forkserver`, which forks the planners)."""
    return [c for c in psutil.Process(proc.pid).children() if "multiprocessing.forkserver" in " ".join(c.cmdline())]


def _planners(proc: subprocess.Popen) -> list[psutil.Process]:
    """The coordinator's planner processes (forked by its fork server), or a sweep's
    workers (spawned Pythons running `multiprocessing`)."""
    forked = [c for server in _fork_servers(proc) for c in server.children()]
    spawned = [c for c in psutil.Process(proc.pid).children()
               if "multiprocessing.spawn" in " ".join(c.cmdline())]
    return forked + spawned


def _wait_for(cond, what: str, proc: subprocess.Popen, timeout_s: float = 120.0):
    """Wait (on the process: it must not end) until `cond()` is truthy; returns it."""
    watch = Stopwatch()
    while not (got := cond()):
        assert watch.elapsed_s < timeout_s, f"never: {what}"
        try:
            proc.wait(timeout=0.05)
        except subprocess.TimeoutExpired:
            continue
        pytest.fail(f"the run ended (exit {proc.returncode}) before {what}: {proc.communicate()}")
    return got


def _flying(out: Path, sim_s: float):
    """True once boat 1's link has logged `sim_s` of sim time (its tlog grows as it flies)."""
    return lambda: _logged_sim_s(out / "mavlink" / ".boat1.tlog.tmp") >= sim_s


def _gone(procs: list[psutil.Process]) -> bool:
    """Every process has exited (a zombie left to a reaper counts as exited)."""
    def dead(p: psutil.Process) -> bool:
        try:
            return p.status() == psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return True
    return all(dead(p) for p in procs)


def _wait_until(cond, timeout_s: float) -> float:
    """Seconds until `cond()` (polled every 20 ms), or fail after `timeout_s`."""
    watch = Stopwatch()
    while not cond():
        assert watch.elapsed_s < timeout_s, f"not within {timeout_s} s"
        psutil.wait_procs([], timeout=0.02)
    return watch.elapsed_s


@pytest.mark.parametrize("mode", ["central", "per_boat"])
def test_a_planner_killed_mid_run_fails_the_run_within_3_s_with_its_files(tmp_path, mode):
    proc, out = _start(tmp_path, _scenario(tmp_path, mode=mode), "--deploy", "processes")
    try:
        planners = _wait_for(lambda: len(p := _planners(proc)) == (4 if mode == "per_boat" else 1) and p,
                             "the planner processes", proc)
        _wait_for(_flying(out, 3.0), "3 s of flight", proc)
        victim = planners[-1]
        victim.send_signal(signal.SIGKILL)
        detected_s = _wait_until(lambda: (out / "summary.json").exists(), DETECT_S)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 1, stderr
    summary = _summary(out)
    assert summary["status"] == "failed" and not summary["interrupted"]
    name = f"boat {len(planners)}" if mode == "per_boat" else "central"
    assert f"planner process {len(planners) - 1} ({name}) (pid {victim.pid}) was killed by SIGKILL" in summary["reason"]
    assert summary["reason"] in stderr and "failed at" in stdout
    assert summary["sim_time_s"] > 3.0
    rows = _files_complete(out)
    assert len(rows) >= 3 and all(r["coverage"] != "nan" for r in rows)
    assert _gone(planners)
    print(f"{mode}: planner SIGKILL to summary.json {detected_s:.2f} s")


@pytest.mark.parametrize("sig, when", [(signal.SIGINT, "flying"), (signal.SIGTERM, "flying"),
                                       (signal.SIGTERM, "starting")])
def test_sigint_and_sigterm_stop_a_processes_run_within_2_s(tmp_path, sig, when):
    proc, out = _start(tmp_path, _scenario(tmp_path, mode="per_boat", fleet=THREE), "--deploy", "processes")
    try:
        planners = _wait_for(lambda: len(p := _planners(proc)) == 3 and p, "the planner processes", proc)
        if when == "flying":
            _wait_for(_flying(out, 2.0), "2 s of flight", proc)
        watch = Stopwatch()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
        stop_s = watch.elapsed_s
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert stop_s < STOP_S, f"stopped {stop_s:.2f} s after {sig.name}"
    summary = _summary(out)
    assert (summary["status"], summary["interrupted"]) == ("interrupted", True)
    assert summary["reason"] == "stopped by a signal (SIGINT/SIGTERM)"
    _files_complete(out)
    assert _gone(planners)
    print(f"{sig.name} while {when}: stopped in {stop_s:.2f} s")


def test_killing_the_coordinator_leaves_no_planner_alive_after_5_s(tmp_path):
    proc, out = _start(tmp_path, _scenario(tmp_path, mode="per_boat", fleet=THREE), "--deploy", "processes")
    try:
        planners = _wait_for(lambda: len(p := _planners(proc)) == 3 and p, "the planner processes", proc)
        planners += _fork_servers(proc)  # which must not outlive the coordinator either
        _wait_for(_flying(out, 2.0), "2 s of flight", proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        orphaned_s = _wait_until(lambda: _gone(planners), ORPHAN_S)
    finally:
        proc.kill()
        for p in planners:
            if not _gone([p]):
                p.kill()
    assert len(planners) == 4
    print(f"coordinator SIGKILL: planners and their fork server gone in {orphaned_s:.2f} s")


def test_killing_a_sweep_ends_its_workers(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "base": {**SMALL, "duration_s": 600},
                                    "grid": {"seed": [1, 2, 3]}}))
    proc = subprocess.Popen([str(CLI), "sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        workers = _wait_for(lambda: len(p := _planners(proc)) == 2 and p, "the sweep's workers", proc)
        _wait_for(lambda: len(list((tmp_path / "out" / "runs").glob("*/mavlink/.boat1.tlog.tmp"))) == 2,
                  "two runs going", proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        gone_s = _wait_until(lambda: _gone(workers), ORPHAN_S)
    finally:
        proc.kill()
        for p in workers:
            if not _gone([p]):
                p.kill()
    print(f"sweep SIGKILL: workers gone in {gone_s:.2f} s")


def test_a_planner_that_crashes_on_a_garbage_clock_message_fails_the_run_by_its_error(tmp_path):
    """Issue 14's hostile case on an unsecured plane: a stranger publishes garbage on the
    clock key; the planner's error comes back over its pipe and names the run's failure,
    nothing hangs."""
    import threading

    from bridge.zenoh_pubsub import ZenohPubSub
    from usv_swarm.processes import run_processes

    with socket.socket() as s:  # a free port for the embedded router, so the stranger can reach it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # An open plane (--zenoh-insecure): with the default access rules a stranger cannot publish
    # on the clock keys at all (tests/integration/test_secured_dataplane.py).
    cfg = _cfg(duration_s=3600, dataplane={"zenoh": {"router_listen": f"tcp/127.0.0.1:{port}",
                                                     "security": {"auth": "off", "access_control": False}}})
    out = tmp_path / "run"
    done = threading.Event()

    def stranger() -> None:
        while not done.is_set() and _logged_sim_s(out / "mavlink" / ".boat1.tlog.tmp") < 2.0:
            done.wait(0.05)
        if not done.is_set():
            session = ZenohPubSub([f"tcp/127.0.0.1:{port}"])
            session.publisher("usv/fleet/clock/go").put(b"\xff not json")
            session.close()

    thread = threading.Thread(target=stranger, daemon=True)
    thread.start()
    try:
        summary = run_processes(cfg, out, figures=False)
    finally:
        done.set()
        thread.join(timeout=10)
    assert summary["status"] == "failed" and 2.0 <= summary["sim_time_s"] < 3600
    assert "planner process 0 (central)" in summary["reason"] and "failed: UnicodeDecodeError" in summary["reason"]
    _files_complete(out)
