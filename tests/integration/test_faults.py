"""Faults on purpose (`faults:`): each kind acts as ArduPilot and a real swarm would, the
reactions land in summary.json, and a run with faults is the same run in both deployments."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from autopilot_sim.modes import RoverMode
from bridge.config import ConfigError, from_dict
from usv_swarm.faults import FaultEvent
from usv_swarm.inprocess import Mission, run_mission
from usv_swarm.mission_config import MissionConfig

BASE = {
    "name": "faults", "seed": 3, "duration_s": 50,
    "fleet": {"count": 6, "spacing_m": 10, "params": {"FS_GCS_ENABLE": 1}},
    "world": {"area": {"north_min_m": -100, "north_max_m": 100, "east_min_m": -100, "east_max_m": 100},
              "target_count": 3, "target_defaults": {"motion": "random_heading", "speed_mps": 0.8},
              "sensing": {"sensor": {"radius_m": 40, "clutter_per_scan": 0.2}}},
    "planner": {"max_boats_per_target": 2},
}
GUID_TIMEOUT_S, FS_GCS_TIMEOUT_S, FS_TIMEOUT_S = 3.0, 5.0, 1.5
SETPOINT_REFRESH_S = 0.5


def _cfg(**over) -> MissionConfig:
    return from_dict(MissionConfig, {**BASE, **over}, source="test")


def _reaction(summary: dict, event: int, sysid: int) -> dict:
    return summary["faults"][event]["reactions"][str(sysid)]


@pytest.mark.parametrize("faults, message", [
    ([{"kind": "gps_loss", "at_s": 10, "boats": [9]}], "faults[0] (gps_loss): boats [9] are not in the fleet"),
    ([{"kind": "silent", "at_s": 60, "boats": [1]}], "faults[0] (silent): at_s 60 is not within the run"),
    ([{"kind": "planner_crash", "at_s": 5, "boats": [2]}], "in central mode the planner is the station"),
    ([{"kind": "radio_outage", "at_s": 5}], "faults[0] (radio_outage): name the boats"),
    ([{"kind": "boat_reboot", "at_s": 5, "boats": [2, 2]}], "lists a sysid twice"),
    ([{"kind": "meteor", "at_s": 5, "boats": [2]}], "kind"),
    ([{"kind": "gps_loss", "at_s": 5, "duration_s": -1, "boats": [2]}], "duration_s"),
])
def test_the_faults_section_is_checked_naming_the_event(faults, message):
    with pytest.raises((ConfigError, ValueError), match=message.replace("[", r"\[").replace("]", r"\]")
                       .replace("(", r"\(").replace(")", r"\)")):
        _cfg(faults=faults)


@pytest.mark.parametrize("duration_s, stop_us", [(2.0, 3_000_000), (9.0, 10_000_000), (10.0, 10_000_001), (1e308, 10_000_001),
                                               (None, 10_000_001)])
def test_a_fault_lasting_past_the_run_ends_with_it(duration_s, stop_us):
    """A fault's window in sim us, [start, stop): one lasting to or past the run's end (10 s
    here), however long (1e308 s once overflowed), stops just past the end."""
    assert FaultEvent("gps_loss", at_s=1.0, duration_s=duration_s, boats=(1,)).window_us(10_000_000) == (1_000_000, stop_us)


def test_a_per_boat_planner_crash_stops_its_boat_as_rover_does_and_a_restart_brings_it_back(tmp_path):
    summary = run_mission(_cfg(mode="per_boat", faults=[
        {"kind": "planner_crash", "at_s": 15, "duration_s": 15, "boats": [2]},
        {"kind": "planner_crash", "at_s": 15, "boats": [5]}]), tmp_path / "r", figures=False)
    assert summary["status"] == "complete"
    for sysid in (2, 5):  # the last setpoint came up to one refresh before the crash
        r = _reaction(summary, 0 if sysid == 2 else 1, sysid)
        assert GUID_TIMEOUT_S - SETPOINT_REFRESH_S <= r["guided_timeout_after_s"] <= GUID_TIMEOUT_S + 0.3, r
        # the last GCS heartbeat came up to 1 s before the crash; Rover's 10 Hz check
        assert FS_GCS_TIMEOUT_S + FS_TIMEOUT_S - 1.0 <= r["failsafe_after_s"] <= FS_GCS_TIMEOUT_S + FS_TIMEOUT_S + 0.3, r
    assert _reaction(summary, 0, 2)["resumed_after_s"] < 4.0  # restarted: GUIDED, armed, planned again
    assert _reaction(summary, 1, 5)["resumed_after_s"] is None  # never restarted
    assigned = {int(r["boat"]) for r in csv.DictReader(open(tmp_path / "r" / "assignments.csv"))
                if float(r["time_s"]) > 40}
    assert 2 in assigned and 5 not in assigned


def test_losing_the_central_station_stops_every_boat_and_leaves_the_swarm_without_a_picture(tmp_path):
    summary = run_mission(_cfg(faults=[{"kind": "planner_crash", "at_s": 20}]), tmp_path / "r", figures=False)
    reactions = summary["faults"][0]["reactions"]
    assert summary["faults"][0]["boats"] == "station" and sorted(map(int, reactions)) == list(range(1, 7))
    for r in reactions.values():
        assert r["guided_timeout_after_s"] is not None and r["failsafe_after_s"] is not None
        assert r["resumed_after_s"] is None
    rows = list(csv.DictReader(open(tmp_path / "r" / "timeseries.csv")))
    empty = math.sqrt(20.0 ** 2 / 2 * 3)  # GOSPA (c 20 m, p 2, alpha 2) of no estimate for 3 targets
    after = [float(r["gospa_m"]) for r in rows if float(r["time_s"]) > 21]
    before = [float(r["gospa_m"]) for r in rows if 10 < float(r["time_s"]) < 20]
    assert after and all(g == pytest.approx(empty) for g in after)
    assert min(before) < empty


def test_a_boat_reboot_keeps_its_parameters_and_boots_as_ardupilot(tmp_path):
    m = Mission(_cfg(faults=[{"kind": "boat_reboot", "at_s": 10, "duration_s": 4, "boats": [3]}]))
    try:
        boat = m.host.boats[2]
        m.run_for(9.0)
        assert boat.mode == RoverMode.GUIDED and boat.armed
        boat.param_protocol.store("WP_SPEED", 3.5)  # as a PARAM_SET would (kept in storage)
        heard = m.vehicles()[3].last_heartbeat_us
        m.run_for(3.0)  # powered off: nothing sent, motors off
        assert not boat.powered and not boat.armed and m.vehicles()[3].last_heartbeat_us <= heard + 1_000_000
        m.run_for(2.1)  # booted at 14 s
        assert boat.powered and boat.params.get("WP_SPEED") == 3.5
        m.run_for(3.0)  # the GCS brought it back
        assert boat.mode == RoverMode.GUIDED and boat.armed and m.vehicles()[3].alive(m.now_us)
    finally:
        m.close()


def test_a_gps_loss_fires_the_ekf_failsafe_silences_detections_and_the_boat_rejoins(tmp_path):
    m = Mission(_cfg(faults=[{"kind": "gps_loss", "at_s": 15, "duration_s": 10, "boats": [4]}]))
    try:
        boat, pub = m.host.boats[3], m.boats.publisher.detection_pubs[4]
        m.run_for(15.2)
        sent = pub.seq
        assert not boat.position_ready()
        m.run_for(1.5)
        assert boat.ekf_failsafe.active and boat.mode == RoverMode.HOLD
        m.run_for(8.0)
        assert pub.seq == sent  # nothing placed, nothing sent
        m.run_for(5.0)
        assert boat.position_ready() and not boat.ekf_failsafe.active and boat.mode == RoverMode.GUIDED
        assert pub.seq > sent
    finally:
        m.close()


def test_a_central_radio_outage_cuts_the_boat_off_both_ways_and_it_rejoins(tmp_path):
    m = Mission(_cfg(faults=[{"kind": "radio_outage", "at_s": 15, "duration_s": 10, "boats": [5]}]))
    try:
        m.run_for(20.0)
        v, boat = m.vehicles()[5], m.host.boats[4]
        assert not v.alive(m.now_us) and boat.counters.guided_timeouts >= 1
        assert boat.gcs_failsafe.last_seen_us < 15_100_000  # it heard nothing either
        m.run_for(10.0)
        assert v.alive(m.now_us) and boat.mode == RoverMode.GUIDED
        assert m.boats.plane.snapshot()["detections"]["muted"] > 0
    finally:
        m.close()


def test_a_silent_per_boat_planner_is_forgotten_by_its_neighbours_who_count_it_lost(tmp_path):
    m = Mission(_cfg(mode="per_boat", faults=[{"kind": "silent", "at_s": 20, "boats": [6]}]))
    try:
        m.run_for(19.0)
        assert all(6 in p.neighbours for p in m.boat_planners if p.sysid != 6)
        m.run_for(6.0)  # neighbour timeout 3 s
        assert not any(6 in p.neighbours for p in m.boat_planners if p.sysid != 6)
        me = next(p for p in m.boat_planners if p.sysid == 6)
        assert me.neighbours  # it still hears
        assert me.state_pub.muted and me.state_pub.seq > me.state_pub.sent
    finally:
        m.close()


MIXED = [{"kind": "planner_crash", "at_s": 8, "duration_s": 6, "boats": [2]},
         {"kind": "boat_reboot", "at_s": 6, "duration_s": 3, "boats": [3]},
         {"kind": "gps_loss", "at_s": 10, "duration_s": 5, "boats": [4]},
         {"kind": "radio_outage", "at_s": 9, "duration_s": 6, "boats": [5]},
         {"kind": "silent", "at_s": 12, "boats": [6]}]


@pytest.mark.parametrize("mode, faults", [
    ("per_boat", MIXED),
    ("central", [{"kind": "planner_crash", "at_s": 8, "duration_s": 5}, *MIXED[1:]]),
])
def test_a_run_with_faults_is_the_same_run_in_both_deployments(tmp_path, mode, faults):
    from usv_swarm.processes import run_processes

    cfg = _cfg(mode=mode, duration_s=25, faults=faults)
    a = run_mission(cfg, tmp_path / "a", figures=False)
    b = run_processes(cfg, tmp_path / "b", figures=False)
    assert a["status"] == b["status"] == "complete"
    assert {k: v for k, v in a.items() if k != "wall"} == {k: v for k, v in b.items() if k != "wall"}
    assert a["messages"]["dataplane_muted"] > 0
    for name in ("timeseries.csv", "tracks.csv", "truth.csv", "assignments.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    reacted = [r for ev in a["faults"] for r in ev["reactions"].values() if r["failsafe_after_s"] is not None]
    assert reacted  # the faults did something
    assert np.isfinite([float(r["gospa_m"]) for r in csv.DictReader(open(tmp_path / "a" / "timeseries.csv"))
                        if r["gospa_m"]]).all()
