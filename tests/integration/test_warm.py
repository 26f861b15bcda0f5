"""The set-up's warm-up (`python -m swarm_planner.tracking.warm`) compiles what missions use,
so that no mission stops to compile a tracker kernel."""

import importlib
import pkgutil

import pytest
from numba.core.registry import CPUDispatcher

import swarm_planner.tracking as tracking
from bridge.config import from_dict
from swarm_planner.tracking.warm import warm
from tests.integration.small import SMALL
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig


def _compiled() -> dict[str, set[str]]:
    """Every tracker kernel's compiled (or loaded) signatures in this process."""
    out = {}
    for info in pkgutil.iter_modules(tracking.__path__):
        module = importlib.import_module(f"swarm_planner.tracking.{info.name}")
        for name, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.__module__ == module.__name__:
                out[f"{info.name}.{name}"] = set(map(str, value.signatures))
    return out


@pytest.mark.parametrize("mode", ["central", "per_boat"])
def test_a_mission_after_the_warm_up_compiles_no_tracker_kernel(mode, tmp_path):
    warm()
    before = _compiled()
    assert sum(map(bool, before.values())) >= 10  # the gating, GNN, JPDA, Kalman and track-table kernels
    cfg = from_dict(MissionConfig, {**SMALL, "mode": mode, "duration_s": 20}, source="test")
    assert run_mission(cfg, tmp_path / "run", figures=False)["status"] == "complete"
    after = _compiled()
    new = {name: sorted(after[name] - before[name]) for name in after if after[name] - before[name]}
    assert not new, f"kernels a mission compiled after the warm-up: {new}"
