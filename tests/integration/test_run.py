"""`usv-swarm run` end to end: the run directory, determinism, errors, interruption."""

from __future__ import annotations

import csv
import gc
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil

from bridge.config import from_dict
from tests.integration.small import SMALL
from usv_swarm.inprocess import Mission, run_mission
from usv_swarm.mission_config import MissionConfig

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(sys.executable).parent / "usv-swarm"


def _run(tmp_path: Path, name: str, **over) -> tuple[Path, dict]:
    cfg = from_dict(MissionConfig, {**SMALL, **over}, source="test")
    out = tmp_path / name
    return out, run_mission(cfg, out)


def _without_wall(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "wall"}


def test_a_run_writes_a_complete_well_formed_directory(tmp_path):
    out, summary = _run(tmp_path, "a")
    for name in ("scenario.yaml", "summary.json", "timeseries.csv", "tracks.csv", "truth.csv", "assignments.csv"):
        assert (out / name).stat().st_size > 0
    truth = list(csv.DictReader(open(out / "truth.csv")))
    assert all(0 <= float(r["heading_deg"]) < 360 for r in truth if r["kind"] == "boat")
    assert len({r["heading_deg"] for r in truth if r["kind"] == "boat"}) > 10  # they turn
    tracks = list(csv.DictReader(open(out / "tracks.csv")))
    assert tracks and all(float(r["p_nn"]) > 0 and float(r["p_ee"]) > 0
                          and float(r["p_ne"]) ** 2 < float(r["p_nn"]) * float(r["p_ee"]) for r in tracks)
    chosen = [r for r in csv.DictReader(open(out / "assignments.csv")) if r["target_north_m"] != "nan"]
    assert {r["boat"] for r in chosen} == {"1", "2", "3", "4"}  # every boat went after a target
    by_time = {(r["time_s"], float(r["north_m"]), float(r["east_m"])) for r in tracks}
    assert all((r["time_s"], float(r["target_north_m"]), float(r["target_east_m"])) in by_time for r in chosen)
    assert not list(out.rglob(".*.tmp"))
    rows = list(csv.DictReader(open(out / "timeseries.csv")))
    assert len(rows) == 60 and float(rows[-1]["time_s"]) > 58
    assert {"inertia", "mean_distance_m", "coverage", "gospa_m", "exploration_m", "messages_lost"} <= set(rows[0])
    back = from_dict(MissionConfig, yaml.safe_load((out / "scenario.yaml").read_text()), source="resolved")
    assert back.seed == 4 and back.world.target_count == 2
    saved = json.loads((out / "summary.json").read_text())
    assert saved["metrics"]["coverage_final"] == summary["metrics"]["coverage_final"] > 0
    assert saved["wall"]["realtime_factor"] > 1
    log = mavutil.mavlink_connection(str(out / "mavlink" / "boat1.tlog"))
    kinds = set()
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_ACK"} <= kinds
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == ["coverage_map.png", "gospa.png", "inertia.png", "swarm_snapshots.png", "velocity_distance.png"]


def test_same_seed_is_bit_identical_and_another_seed_differs(tmp_path):
    a, sa = _run(tmp_path, "a")
    b, sb = _run(tmp_path, "b")
    c, sc = _run(tmp_path, "c", seed=5)
    assert _without_wall(sa) == _without_wall(sb)
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    for name in ("truth.csv", "tracks.csv", "assignments.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "timeseries.csv").read_bytes() != (c / "timeseries.csv").read_bytes()


def test_a_runs_loop_holds_its_set_up_frozen_and_thaws_it_after(tmp_path):
    """The mission built before the loop is out of the cyclic collector's walks while it runs
    (`bridge.heap`), and back in after, so a sweep worker's next run collects this one's."""
    frozen = []
    cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 5}, source="test")
    run_mission(cfg, tmp_path / "a", progress=lambda *_: frozen.append(gc.get_freeze_count()), figures=False)
    assert len(frozen) == 5 and min(frozen) > 0  # frozen at every iteration of the loop
    assert gc.get_freeze_count() == 0


def test_mean_distance_falls_over_the_mission(tmp_path):
    _, s = _run(tmp_path, "a", duration_s=120)
    m = s["metrics"]
    assert m["mean_distance_last_quarter_m"] < 0.6 * m["mean_distance_first_quarter_m"]


def test_plot_redraws_the_figures_and_the_report(tmp_path):
    out, _ = _run(tmp_path, "a", duration_s=20)
    drawn = [*(out / "figures").glob("*.png"), out / "figures" / "mission.gif", out / "report.html"]
    assert len(drawn) == 7
    for f in drawn:
        f.unlink()
    res = subprocess.run([str(CLI), "plot", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and all(f.stat().st_size > 1000 for f in drawn)
    assert sorted(res.stdout.split()) == sorted(str(f) for f in drawn)


@pytest.mark.parametrize("body, message", [
    ("fleet: {count: -1}\n", "fleet.count: must be >= 0, got -1"),
    ("world: {target_defaults: {motion: teleport}}\n", "world.target_defaults.motion: must be one of"),
    ("planner: {apso: {c4: 1}}\n", "planner.apso.c4: unknown"),
    ("fleet: {count: 3}\nworld: {sensing: {radii_m: [10, 20]}}\n", "world.sensing.radii_m: needs one radius per boat (3), got 2"),
    ("fleet: {count: 0}\n", "fleet: a mission needs 1 to 255 boats (MAVLink system ids), got 0"),
    ("fleet: {count: 256}\n", "fleet: a mission needs 1 to 255 boats (MAVLink system ids), got 256"),
    ("duration_s: 1000000000000\n", "duration_s: must be <= 604800, got 1000000000000.0"),
    ("name: [*x]\n", "not valid YAML"),
    ("fleet: {boats: [{params: {SIM_GPS_NOISE: 10000000.0}}]}\n", "fleet.boats[0]: params.SIM_GPS_NOISE: must be within 0..100"),
    ("fleet: {boats: [{}, {params: {SIM_HULL_ACCEL: 1000}}]}\n", "fleet.boats[1]: params.SIM_HULL_ACCEL: must be within 0.01..20"),
])
def test_broken_scenarios_give_the_documented_errors(tmp_path, body, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(body)
    for cmd in ("validate", "run"):
        res = subprocess.run([str(CLI), cmd, str(bad), "--quiet"] if cmd == "run" else [str(CLI), cmd, str(bad)],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 2, res.stderr
        assert str(bad) in res.stderr and message in res.stderr, res.stderr


def test_validate_prints_the_resolved_scenario():
    res = subprocess.run([str(CLI), "validate", str(ROOT / "configs" / "quickstart.yaml")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0
    resolved = yaml.safe_load(res.stdout)
    assert resolved["planner"]["apso"]["c1"] == 1.5 and resolved["fleet"]["count"] == 6


def _logged_sim_s(tlog: Path) -> float:
    """Sim time of the last frame a run has logged so far (0 before the log exists)."""
    if not tlog.exists():
        return 0.0
    log = mavutil.mavlink_connection(str(tlog))
    last = None
    while (m := log.recv_match()) is not None:
        last = m._timestamp
    return 0.0 if last is None else last - MissionConfig().fleet.epoch_unix_s


def test_sigint_mid_run_leaves_complete_files(tmp_path):
    scenario = tmp_path / "long.yaml"
    scenario.write_text(yaml.safe_dump({**SMALL, "duration_s": 3600}))
    out = tmp_path / "run"
    proc = subprocess.Popen([str(CLI), "run", str(scenario), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while _logged_sim_s(out / "mavlink" / ".boat1.tlog.tmp") < 5.0:  # let it fly 5 s of sim time
        assert time.monotonic() < deadline, "the run never got going"
        with pytest.raises(subprocess.TimeoutExpired):  # waits on the process, fails if it ended
            proc.wait(timeout=0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["sim_time_s"] < 3600
    rows = list(csv.DictReader(open(out / "timeseries.csv")))
    assert len(rows) >= 1
    assert (out / "mavlink" / "boat1.tlog").exists() and not list(out.rglob(".*.tmp"))
    assert "interrupted at" in stdout


def test_an_external_endpoints_run_flies_usv_swarm_sitl_over_tcp(tmp_path):
    sitl = subprocess.Popen([str(CLI), "sitl", "--count", "3", "--base-port", "0"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        urls = [sitl.stdout.readline().split("mavlink=")[1].strip() for _ in range(3)]
        scenario = yaml.safe_load((ROOT / "configs" / "external_endpoints.yaml").read_text())
        scenario["external"] = [{"url": u, "sysid": i + 1, "radius_m": 60, "max_speed_mps": 2.0}
                                for i, u in enumerate(urls)]
        scenario["duration_s"] = 12
        scenario["ready_timeout_s"] = 20
        scenario["world"]["target_count"] = 1
        scenario["world"]["target_defaults"] = {"motion": "static", "north_m": 30, "east_m": 10}
        cfg = from_dict(MissionConfig, scenario, source="external")
        summary = run_mission(cfg, tmp_path / "ext", figures=False)
    finally:
        sitl.terminate()
        sitl.communicate(timeout=30)
    assert summary["never_ready"] == [] and not summary["interrupted"]
    assert summary["messages"]["setpoints_sent"] > 3 * 12
    assert summary["metrics"]["targets_never_tracked"] == 0
    rows = list(csv.DictReader(open(tmp_path / "ext" / "timeseries.csv")))
    assert float(rows[-1]["mean_distance_m"]) < float(rows[0]["mean_distance_m"])  # they close in, for real


LOSSY_RADIO = {"delay_s": 0.15, "jitter": "uniform", "jitter_s": 0.05, "loss": "bernoulli", "loss_prob": 0.25,
               "comm_range_m": 60, "range_loss_start_m": 20, "range_loss_at_range": 0.5}


@pytest.mark.parametrize("mode, radio, groups", [("central", None, None), ("per_boat", None, None),
                                                 ("central", LOSSY_RADIO, None), ("per_boat", LOSSY_RADIO, None),
                                                 ("per_boat", LOSSY_RADIO, 3), ("per_boat", None, 1),
                                                 ("per_boat", LOSSY_RADIO, 1)])
def test_a_processes_run_equals_the_inprocess_run(tmp_path, mode, radio, groups):
    """Every output the same, with one planner process per boat, the boats' planners
    shared unevenly between fewer processes (3 for 4 boats: the per-iteration means are
    recomputed from each planner's own values, not averaged per process), or all in one
    (whose samples bind no lookahead: nobody else hears them)."""
    from usv_swarm.processes import run_processes

    cfg = from_dict(MissionConfig, {**SMALL, "mode": mode, "duration_s": 20, "radio": radio}, source="test")
    a = run_mission(cfg, tmp_path / "a", figures=False)
    b = run_processes(cfg, tmp_path / "b", figures=False, planner_processes=groups)
    assert _without_wall(a) == _without_wall(b)
    for name in ("timeseries.csv", "tracks.csv", "truth.csv", "assignments.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # the boats ran ahead to the planners' lookahead most ticks, over a lossy radio too
    # (there central, less often: setpoints held by the radio go on the wire when due, and
    # a boat between lost heartbeats can be heard again as soon as the radio brings one)
    waited = b["wall"]["ticks_waited"] / b["wall"]["ticks"]
    assert waited < (0.6 if radio is not None and mode == "central" else 1 / 3), b["wall"]
    # a settled tick that told the planners nothing new went without its `go`; the radio's
    # range model needs the boats' positions of every tick
    gos = b["wall"]["gos"] / b["wall"]["ticks"]
    assert gos == 1.0 if radio is not None else gos < 0.5, b["wall"]
    # the CPU of every process: the planners' added to the coordinator's
    assert b["wall"]["cpu_s"] > b["wall"]["coordinator_cpu_s"] > 0 and a["wall"]["cpu_s"] > 0, (a["wall"], b["wall"])
    if groups == 1:  # its boats' announcements bind no lookahead: about 0.15 a tick, 0.23 if they did
        assert b["wall"]["acknowledgements"] < 0.19 * b["wall"]["ticks"], b["wall"]
    assert bool(a["links"]) == (radio is not None)
    if radio is not None:
        assert all(c["lost"] > 0 and c["delivered"] > 0 for c in a["links"].values())
        assert (tmp_path / "a" / "links.csv").read_bytes() == (tmp_path / "b" / "links.csv").read_bytes()
    assert sorted(p.name for p in (tmp_path / "b" / "mavlink").glob("*.tlog")) == [f"boat{i}.tlog" for i in (1, 2, 3, 4)]


def test_a_planner_steps_the_ticks_whose_go_was_left_out_before_the_next_one():
    """The coordinator leaves out the `go` of a tick that tells nothing and awaits no
    acknowledgement, unless none went out for a second of wall time; a planner puts the
    ticks left out before the next `go`, a tick length apart, as the `go`s they would have been."""
    import json

    from bridge.pubsub import InProcessBus
    from usv_swarm.processes import GO_AT_LEAST_EVERY_S, _Clock, _goes_out

    quiet = {"k": 3, "now_us": 80_000, "published": {}, "sync": False, "frames": {}}
    assert not _goes_out(quiet, True, 0.0)
    assert _goes_out(quiet, False, 0.0)  # an acknowledgement is awaited
    assert _goes_out(quiet, True, GO_AT_LEAST_EVERY_S)  # the planners must hear the coordinator
    assert _goes_out({**quiet, "frames": {"2": 7}}, True, 0.0) and _goes_out({**quiet, "sync": True}, True, 0.0)
    assert _goes_out({**quiet, "positions": []}, True, 0.0)

    session = InProcessBus().session()
    clock, pub = _Clock(session.subscribe("go"), 20_000), session.publisher("go")
    pub.put(json.dumps({"k": 0, "now_us": 20_000, "published": {"truth/0": 1}, "sync": True, "frames": {}}).encode())
    pub.put(json.dumps({"k": 3, "now_us": 80_000, "published": {}, "sync": False, "frames": {"1": 5}}).encode())
    assert clock.poll() and not clock.stopped
    assert [(g["k"], g["now_us"], g["frames"], g["sync"]) for g in clock.pending] == [
        (0, 20_000, {}, True), (1, 40_000, {}, False), (2, 60_000, {}, False), (3, 80_000, {"1": 5}, False)]
    pub.put(json.dumps({"stop": True}).encode())
    assert clock.poll() and clock.stopped and len(clock.pending) == 4


def test_per_boat_planners_in_two_processes_over_emulated_mavlink_both_ways_equal_the_inprocess_run(tmp_path):
    """The uplink emulated at the boats' end (its figures joined to the rows of two planner
    processes), the downlink and the data plane's radio at the planners': the same run."""
    from usv_swarm.processes import run_processes

    cfg = from_dict(MissionConfig, {**SMALL, "mode": "per_boat", "duration_s": 12, "radio": LOSSY_RADIO,
                                    "mavlink_link": {"up": LOSSY_RADIO, "down": LOSSY_RADIO}}, source="test")
    a = run_mission(cfg, tmp_path / "a", figures=False)
    b = run_processes(cfg, tmp_path / "b", figures=False, planner_processes=2)
    assert _without_wall(a) == _without_wall(b)
    assert sorted(a["links"]) == ["mavlink_down", "mavlink_up", "state", "tracks"]
    for name in ("timeseries.csv", "tracks.csv", "assignments.csv", "links.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_a_processes_run_over_reordering_boat_to_planner_mavlink_is_lock_step_and_the_same(tmp_path):
    """A boat's stale heartbeat overtaking a newer one can make a planner command at once,
    so no lookahead holds: every tick waits for the planners, and the run is the same."""
    from usv_swarm.processes import run_processes

    radio = {**LOSSY_RADIO, "reorder_prob": 0.3, "reorder_gap_s": 1.5}
    cfg = from_dict(MissionConfig, {**SMALL, "mode": "central", "duration_s": 10, "radio": radio}, source="test")
    a = run_mission(cfg, tmp_path / "a", figures=False)
    b = run_processes(cfg, tmp_path / "b", figures=False)
    assert _without_wall(a) == _without_wall(b) and a["links"]["mavlink_down"]["reordered"] > 0
    assert b["wall"]["ticks_synced"] == b["wall"]["ticks"] == b["wall"]["gos"], b["wall"]  # (how many then waited is the wall's)
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == (tmp_path / "b" / "timeseries.csv").read_bytes()


@pytest.mark.parametrize("mode, radio", [("central", None), ("per_boat", None), ("central", LOSSY_RADIO),
                                         ("per_boat", LOSSY_RADIO)])
def test_the_planner_side_sends_nothing_before_its_lookahead(mode, radio):
    """The processes deployment lets the boats run ahead to the planner side's lookahead
    (`quiet_until_us`). In process, every tick: while the boats stay settled, the side sends
    no frame and no sample before the lookahead it gave at its last sync, and its emulated
    links put no frame on the wire before it either (lost heartbeats, acks and setpoints
    included); and the boats do settle, so most ticks are checked."""
    from bridge.linkem import EmulatedTransport
    from usv_swarm.processes import LookaheadPromise

    cfg = from_dict(MissionConfig, {**SMALL, "mode": mode, "duration_s": 30, "radio": radio}, source="test")
    m = Mission(cfg)
    side = m.planner
    pubs = [p.state_pub for p in side.boat_planners] + [pic.tracks_pub for k, pic in side.pictures.items() if k]
    emulated = [lk.link.transport for lk in side.links if isinstance(lk.link.transport, EmulatedTransport)]
    assert bool(emulated) == (radio is not None and mode == "central")  # per boat, the radio is the data plane's
    promise = LookaheadPromise(side, emulated)  # raises at a tick that breaks it
    # ... and the promise of MAVLink alone (a planner process holding every boat's planner)
    mavlink_only = LookaheadPromise(side, emulated, samples=False)
    seen = {"was_settled": False, "checked": 0, "ticks": 0, "mavlink_only_checked": 0}

    def audit(now_us: int) -> None:
        frames = ([lk.link.counters.frames_out for lk in side.links], [t.released_out for t in emulated])
        settled = m.boats.settled()
        sync = not (settled and seen["was_settled"])
        seen["checked"] += promise.kept(now_us, sync, (*frames, [p.sent for p in pubs]))
        seen["mavlink_only_checked"] += mavlink_only.kept(now_us, sync, frames)
        seen["was_settled"] = settled
        seen["ticks"] += 1

    m.host.tick_hooks.append(audit)
    try:
        m.run_for(cfg.duration_s)
    finally:
        m.close()
    assert seen["checked"] > (0.25 if emulated else 0.6) * seen["ticks"], seen  # see the test above
    if mode == "per_boat":  # the boats' announcements to each other bound the lookahead about half the time
        assert seen["ticks"] - seen["mavlink_only_checked"] < 0.7 * (seen["ticks"] - seen["checked"]), seen
    else:  # the central planner announces nothing
        assert seen["mavlink_only_checked"] == seen["checked"], seen


def test_the_cli_runs_the_processes_deployment(tmp_path):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump({**SMALL, "duration_s": 5}))
    res = subprocess.run([str(CLI), "run", str(scenario), "--deploy", "processes", "--out", str(tmp_path / "r"),
                          "--quiet"], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["sim_time_s"] == pytest.approx(5.0)


def test_speedup_paces_the_run_to_the_wall_clock_and_keeps_the_results(tmp_path):
    from bridge.clock import Stopwatch

    cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 4}, source="test")
    fast = run_mission(cfg, tmp_path / "fast", figures=False)
    watch = Stopwatch()
    paced = run_mission(cfg, tmp_path / "paced", figures=False, speedup=2.0)
    assert watch.elapsed_s >= 1.9  # 4 s of sim time at twice real time
    assert _without_wall(fast) == _without_wall(paced)


def test_emulated_mavlink_links_delay_and_lose_deterministically_and_are_counted(tmp_path):
    link = {"up": {"delay_s": 0.3, "loss": "bernoulli", "loss_prob": 0.2},
            "down": {"delay_s": 0.1, "jitter": "uniform", "jitter_s": 0.02, "loss": "bernoulli", "loss_prob": 0.1}}
    cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 40, "mavlink_link": link}, source="test")
    a = run_mission(cfg, tmp_path / "a", figures=False)
    b = run_mission(cfg, tmp_path / "b", figures=False)
    ideal = run_mission(from_dict(MissionConfig, {**SMALL, "duration_s": 40}, source="test"), tmp_path / "c", figures=False)
    assert _without_wall(a) == _without_wall(b)
    up, down = a["links"]["mavlink_up"], a["links"]["mavlink_down"]
    assert up["links"] == down["links"] == 4
    assert up["sent"] > 0 and 0.15 < up["lost"] / up["sent"] < 0.25
    assert down["sent"] > 0 and 0.07 < down["lost"] / down["sent"] < 0.13
    assert 299 < up["latency_p50_ms"] < 301 and 80 < down["latency_p50_ms"] < 120
    assert ideal["links"] == {} and not (tmp_path / "c" / "links.csv").exists()
    rows = list(csv.DictReader(open(tmp_path / "a" / "timeseries.csv")))
    assert sum(int(r["link_mavlink_up_sent"]) for r in rows) <= up["sent"]
    assert sum(int(r["link_mavlink_up_dropped"]) for r in rows) > 0
    per_link = list(csv.DictReader(open(tmp_path / "a" / "links.csv")))
    assert sorted((r["class"], r["receiver"]) for r in per_link if r["sender"] == "station") == [
        ("mavlink_up", str(s)) for s in (1, 2, 3, 4)]
    assert sum(int(r["sent"]) for r in per_link if r["class"] == "mavlink_up") == up["sent"]
    assert a["messages"]["mavlink_frames_in"] < ideal["messages"]["mavlink_frames_in"]
    assert a["messages"]["setpoints_sent"] > 0


def test_emulated_boat_links_with_loss_and_jitter_are_deterministic_and_counted_per_stream(tmp_path):
    link = {"state": {"delay_s": 0.2, "jitter": "normal", "jitter_s": 0.05, "loss": "bernoulli", "loss_prob": 0.3},
            "tracks": {"delay_s": 0.5, "loss": "gilbert_elliott", "ge_good_to_bad": 0.2, "ge_bad_to_good": 0.5}}
    cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 30, "mode": "per_boat", "dataplane_link": link}, source="test")
    a = run_mission(cfg, tmp_path / "a", figures=False)
    b = run_mission(cfg, tmp_path / "b", figures=False)
    assert _without_wall(a) == _without_wall(b)
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == (tmp_path / "b" / "timeseries.csv").read_bytes()
    state, tracks = a["links"]["state"], a["links"]["tracks"]
    assert state["links"] == tracks["links"] == 12  # 4 boats, each hearing 3 others
    assert 0.25 < state["lost"] / state["sent"] < 0.35 and 0 < tracks["lost"] < tracks["sent"]
    assert 150 < state["latency_p50_ms"] < 260 and tracks["latency_p50_ms"] >= 500
    assert a["messages"]["dataplane_lost"] >= state["lost"]  # emulated loss shows as sequence gaps
    rows = list(csv.DictReader(open(tmp_path / "a" / "timeseries.csv")))
    assert sum(int(r["link_state_delivered"]) for r in rows) <= state["delivered"]
    assert all(r["link_tracks_latency_ms"] == "nan" or float(r["link_tracks_latency_ms"]) >= 500 for r in rows)


def test_boats_beyond_communication_range_never_hear_each_other(tmp_path):
    from usv_swarm.inprocess import Mission

    def neighbours_heard(range_m: float) -> tuple[set[int], dict]:
        cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 20, "mode": "per_boat",
                                        "dataplane_link": {"state": {"comm_range_m": range_m}}}, source="test")
        m = Mission(cfg)
        heard: set[int] = set()
        try:
            for _ in range(100):
                m.run_for(0.2)
                heard |= {n for p in m.boat_planners for n in p.neighbours}
            return heard, m.link_counters()["state"]
        finally:
            m.close()

    far, counters = neighbours_heard(1.0)  # boats start 10 m apart and stay apart
    assert far == set() and counters["out_of_range"] == counters["sent"] > 0
    near, counters = neighbours_heard(10_000.0)
    assert near == {1, 2, 3, 4} and counters["out_of_range"] == 0


def test_central_detections_reach_the_station_only_within_range(tmp_path):
    near = dict(SMALL, duration_s=20, dataplane_link={"detections": {"comm_range_m": 10_000}})
    far = dict(SMALL, duration_s=20, dataplane_link={"detections": {"comm_range_m": 1, "delay_s": 0.1},
                                                       "station_ne_m": [500, 500]})
    a = run_mission(from_dict(MissionConfig, near, source="test"), tmp_path / "a", figures=False)
    b = run_mission(from_dict(MissionConfig, far, source="test"), tmp_path / "b", figures=False)
    assert a["links"]["detections"]["delivered"] > 0 and a["links"]["detections"]["links"] == 4
    assert b["links"]["detections"]["delivered"] == 0 and b["metrics"]["targets_never_tracked"] == 2


@pytest.mark.parametrize("mode, classes", [("central", ["detections", "mavlink_down", "mavlink_up"]),
                                           ("per_boat", ["state", "tracks"])])
def test_the_radio_degrades_what_crosses_it_in_each_mode(tmp_path, mode, classes):
    radio = {"delay_s": 0.25, "loss": "bernoulli", "loss_prob": 0.2}
    own = {"mavlink_link": {"down": {"delay_s": 0.05}}} if mode == "central" else {}
    cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 10, "mode": mode, "radio": radio, **own}, source="test")
    links = run_mission(cfg, tmp_path / mode, figures=False)["links"]
    assert sorted(links) == classes
    for cls in classes:
        want = 50 if cls == "mavlink_down" else 250  # a class's own model wins over the radio
        assert want - 1 < links[cls]["latency_p50_ms"] < want + 1 and links[cls]["delivered"] > 0


def test_the_processes_deployment_refuses_corrupting_planner_to_boat_frames(tmp_path):
    from usv_swarm.processes import run_processes

    cfg = from_dict(MissionConfig, {**SMALL, "mavlink_link": {"up": {"corrupt_prob": 0.01}}}, source="test")
    with pytest.raises(ValueError, match="corrupting planner-to-boat MAVLink runs in process only"):
        run_processes(cfg, tmp_path / "p", figures=False)


@pytest.mark.parametrize("mode, n, expected", [("central", 2, "per-boat planning"), ("per_boat", 0, "1..4"),
                                               ("per_boat", 5, "1..4")])
def test_planner_processes_is_refused_where_it_cannot_apply(tmp_path, mode, n, expected):
    from usv_swarm.processes import run_processes

    cfg = from_dict(MissionConfig, {**SMALL, "mode": mode}, source="test")
    with pytest.raises(ValueError, match=expected):
        run_processes(cfg, tmp_path / "p", figures=False, planner_processes=n)
    assert not (tmp_path / "p").exists()  # refused before anything starts


@pytest.mark.parametrize("extra, message", [([], "needs --deploy processes"),
                                            (["--deploy", "processes"], "planner_processes applies to per-boat")])
def test_the_cli_refuses_planner_processes_where_they_cannot_apply(tmp_path, extra, message):
    scenario = tmp_path / "central.yaml"
    scenario.write_text(yaml.safe_dump({**SMALL, "mode": "central"}))
    cli = Path(sys.executable).with_name("usv-swarm")
    res = subprocess.run([str(cli), "run", str(scenario), "--out", str(tmp_path / "out"), "--quiet",
                          "--planner-processes", "2", *extra], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, res.stderr
