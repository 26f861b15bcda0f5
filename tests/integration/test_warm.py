"""The set-up's warm-up (`python -m usv_swarm.warm`) compiles what runs use, so that no
mission stops to compile a kernel (the fleet's, MAVLink's or the tracker's)."""

import importlib
import pkgutil

import pytest
from numba.core.registry import CPUDispatcher

import autopilot_sim
import bridge
import swarm_planner
from bridge.config import from_dict
from tests.integration.small import SMALL
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig
from usv_swarm.warm import warm


def _compiled() -> dict[str, set[str]]:
    """Every kernel's compiled (or loaded) signatures in this process, of the packages that
    have kernels."""
    out = {}
    for package in (bridge, autopilot_sim, swarm_planner):
        for info in pkgutil.walk_packages(package.__path__, f"{package.__name__}."):
            module = importlib.import_module(info.name)
            for name, value in vars(module).items():
                if isinstance(value, CPUDispatcher) and value.__module__ == module.__name__:
                    out[f"{info.name}.{name}"] = set(map(str, value.signatures))
    return out


@pytest.mark.parametrize("mode", ["central", "per_boat"])
def test_a_mission_after_the_warm_up_compiles_no_kernel(mode, tmp_path):
    warm()
    before = _compiled()
    assert sum(map(bool, before.values())) >= 15  # the fleet's, the gating, GNN, JPDA, Kalman and track-table kernels
    assert before["autopilot_sim.control._control"] and before["autopilot_sim.boat_models.skid._step"]
    assert before["bridge.mavlink_batch._framed"] and before["bridge.frame_table._walk"]
    cfg = from_dict(MissionConfig, {**SMALL, "mode": mode, "duration_s": 20}, source="test")
    assert run_mission(cfg, tmp_path / "run", figures=False)["status"] == "complete"
    after = _compiled()
    new = {name: sorted(after[name] - before[name]) for name in after if after[name] - before[name]}
    assert not new, f"kernels a mission compiled after the warm-up: {new}"


def _signatures_at_start(conn) -> None:
    """In a planner process: how many layouts of a tracker kernel it holds before any call."""
    from swarm_planner.tracking import gating
    conn.send(len(gating._every_pair_gated.signatures))


def test_planner_processes_start_with_the_tracker_kernels_loaded():
    """Forked from a server that loaded them (`usv_swarm.planner_preload`): no planner
    process spends its first scans loading or compiling kernels."""
    from usv_swarm.processes import _planner_context
    ctx = _planner_context()
    ours, theirs = ctx.Pipe()
    child = ctx.Process(target=_signatures_at_start, args=(theirs,))
    child.start()
    try:
        assert ours.poll(60), "the planner process said nothing"
        assert ours.recv() > 0
    finally:
        child.join(10)
