"""A simulated fleet publishing its state, detections and truth over a real Zenoh router."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import SitlHost
from autopilot_sim.world import World, WorldConfig
from autopilot_sim.world_publisher import WorldPublisher
from bridge.clock import LockstepClock
from bridge.config import from_dict
from bridge.dataplane import DataPlane, DataPlaneConfig, DataPlaneFactory
from bridge.rng import RngStreams
from bridge.zenoh_pubsub import ZenohPubSub
from tests.pubsub_helpers import WAIT_S, collect

CLI = Path(sys.executable).parent / "usv-swarm"
WORLD = {"target_count": 2, "target_defaults": {"motion": "static", "north_m": 5.0, "east_m": 5.0},
         "sensing": {"sensor": {"radius_m": 100, "pd_at_zero_range": 1.0, "pd_at_radius": 1.0,
                                "scan_rate_hz": 2.0}}}


def test_host_publishes_state_detections_truth_and_liveliness(zenoh_router):
    factory = DataPlaneFactory(from_dict(DataPlaneConfig, {"transport": "zenoh", "fleet": "t",
                                                           "zenoh": {"connect": [zenoh_router.endpoint]}}, "t"))
    listener = DataPlane(ZenohPubSub([zenoh_router.endpoint]), "t")
    try:
        states, dets, truth = listener.subscribe("state"), listener.subscribe("detections"), listener.subscribe("truth")
        members = listener.membership()
        host = SitlHost(FleetConfig(count=3), 1, LockstepClock(), base_port=None)
        world = World(from_dict(WorldConfig, WORLD, "t"), [1, 2, 3], RngStreams(1))
        pub = WorldPublisher(host.fleet.n, host.fleet.snapshot, world, factory.open(), state_rate_hz=5.0)
        host.tick_hooks.append(pub.step)
        assert pub.state_pubs[0].wait_matched(WAIT_S) and pub.truth_pub.wait_matched(WAIT_S)
        host.run_for(2.0)  # 10 state rounds, 5 scans (t = 0.02, 0.5, 1, 1.5, 2 s), 2 target steps
        got = collect(states, 30)
        assert sorted({m.sysid for m in got}) == [1, 2, 3] and len(got) == 30
        boat2 = [m for m in got if m.sysid == 2][-1]
        assert abs(boat2.east_m - 10.0) < 2.0 and boat2.time_us > 1_500_000
        batches = collect(dets, 15)
        assert len(batches) == 15 and all(len(b) == 2 for b in batches)
        assert np.allclose(batches[0].z, 5.0, atol=10.0)
        t = collect(truth, 3)  # once at the start, then at each of the 2 target steps
        assert len(t) == 3 and t[0].pos_ne_m.tolist() == [[5.0, 5.0], [5.0, 5.0]]
        deadline = time.monotonic() + WAIT_S
        while members.alive != {1, 2, 3} and time.monotonic() < deadline:
            members.wait(0.1)
            members.poll()
        assert members.alive == {1, 2, 3}
        factory.close()
        while members.alive and time.monotonic() < deadline + WAIT_S:
            members.wait(0.1)
            members.poll()
        assert members.alive == set()
    finally:
        factory.close()
        listener.close()


def test_sitl_command_publishes_on_zenoh_when_the_scenario_asks(tmp_path, zenoh_router):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"seed: 3\nfleet: {{count: 2}}\nworld: {WORLD}\n"
                        f"dataplane: {{transport: zenoh, fleet: cli, zenoh: {{connect: [{zenoh_router.endpoint}]}}}}\n")
    listener = DataPlane(ZenohPubSub([zenoh_router.endpoint]), "cli")
    states, dets = listener.subscribe("state"), listener.subscribe("detections")
    proc = subprocess.Popen([str(CLI), "sitl", "--scenario", str(scenario), "--base-port", "0", "--speedup", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert {m.sysid for m in collect(states, 20, timeout_s=20)} == {1, 2}
        assert len(collect(dets, 2, timeout_s=10)) >= 2
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=20)
        listener.close()
    assert re.search(r"data plane: zenoh tcp/127\.0\.0\.1:\d+ fleet=cli", out), (out, err)
    assert proc.returncode == 0, err


def test_sitl_refuses_an_inprocess_data_plane(tmp_path):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("fleet: {count: 1}\ndataplane: {transport: inprocess}\n")
    res = subprocess.run([str(CLI), "sitl", "--scenario", str(scenario), "--base-port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "dataplane.transport: usv-swarm sitl publishes for other processes" in res.stderr


def _inprocess_run(seed: int) -> list[bytes]:
    factory = DataPlaneFactory(DataPlaneConfig())
    raw = factory.open().pubsub.subscribe("usv/fleet/**")
    host = SitlHost(FleetConfig(count=3), seed, LockstepClock(), base_port=None)
    cfg = from_dict(WorldConfig, {**WORLD, "target_defaults": {"motion": "random_heading", "speed_mps": 3.0},
                                  "sensing": {"sensor": {"radius_m": 400, "clutter_per_scan": 1.0}}}, "t")
    pub = WorldPublisher(host.fleet.n, host.fleet.snapshot, World(cfg, [1, 2, 3], RngStreams(seed)), factory.open(), 5.0)
    host.tick_hooks.append(pub.step)
    host.run_for(5.0)
    factory.close()
    return [s.key.encode() + s.payload for s in raw.poll()]


def test_inprocess_runs_are_bit_identical_for_a_seed_and_differ_across_seeds():
    a, b, c = _inprocess_run(4), _inprocess_run(4), _inprocess_run(5)
    assert len(a) > 100 and a == b
    assert a != c


def test_the_world_is_looked_at_only_when_due_and_publishes_what_stepping_every_tick_gives():
    """`WorldPublisher` skips the ticks before `World.next_event_us`: it releases the same
    detection batches and truth at the same ticks as the same world stepped at every tick
    (targets moving every 0.3 s, scans at 3 Hz released 0.13 s late), and it reads the boats'
    positions only on the ticks where something of the world is due."""
    cfg = from_dict(WorldConfig, {**WORLD, "step_s": 0.3,
                                  "target_defaults": {"motion": "random_heading", "speed_mps": 2.0},
                                  "sensing": {"sensor": {"radius_m": 400, "clutter_per_scan": 1.0,
                                                         "scan_rate_hz": 3.0, "latency_s": 0.13}}}, "t")
    host = SitlHost(FleetConfig(count=3), 2, LockstepClock(), base_port=None)
    factory = DataPlaneFactory(DataPlaneConfig())
    listener = factory.open()
    dets, truth = listener.subscribe("detections"), listener.subscribe("truth")
    looked = []

    def snapshot():
        looked.append(host.now_us)
        return host.fleet.snapshot()
    pub = WorldPublisher(3, snapshot, World(cfg, [1, 2, 3], RngStreams(2)), factory.open(), None)
    reference = World(cfg, [1, 2, 3], RngStreams(2))
    due_ticks, released, first = [], 0, True

    def step(now_us):
        nonlocal released, first
        due = now_us >= reference.next_event_us or first  # the first step publishes the truth
        f = host.fleet.snapshot()
        expected = reference.step(now_us, f.true_ne_m, f.reported_ne_m)
        moved = reference.truth_changed
        pub.step(now_us)
        got = dets.poll()
        assert [(b.sysid, b.time_us, b.z.tolist()) for b in got] == [(b.sysid, b.time_us, b.z.tolist()) for b in expected]
        assert pub.truth_changed == moved
        assert [t.pos_ne_m.tolist() for t in truth.poll()] == ([reference.truth(now_us).pos_ne_m.tolist()]
                                                               if moved or first else [])
        released += len(got)
        first = False
        if due:
            due_ticks.append(now_us)
    host.tick_hooks.append(step)
    host.run_for(6.0)
    assert looked == due_ticks and 0 < len(looked) < 300 / 3
    assert released > 30
    factory.close()
