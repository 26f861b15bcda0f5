"""A hostile-input corpus of scenario files: the shipped scenarios with one value replaced by
something absurd, random scenario trees, and fixed nasty files. What `validate` does (load,
check, build the world) must end in a clear error or a valid scenario: never another
exception, never a hang."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.config import ConfigError, from_dict, load_yaml_mapping
from usv_swarm.cli import _check_buildable
from usv_swarm.mission_config import MissionConfig
from usv_swarm.scenario_library import entries

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(sys.executable).parent / "usv-swarm"
MISSIONS = [e.path for e in entries() if e.kind == "mission"]  # sweeps and sitl fleets are other kinds
ABSURD = st.one_of(
    st.sampled_from([0, -1, 2**63, -(2**63), 10**400, 1e308, -1e308, math.inf, math.nan, "", "x" * 10_000,
                     [], {}, [[[]]], None, True, "1e12", "nan", {"count": 10**9}, list(range(300))]),
    st.integers(), st.floats(), st.text(max_size=30), st.lists(st.integers(), max_size=5),
)


def _validate(data, source: str = "hostile.yaml"):
    """What `usv-swarm validate` does after reading the file."""
    cfg = from_dict(MissionConfig, data, source=source)
    _check_buildable(cfg, source)
    return cfg


def _paths(tree, prefix=()):
    """Every (path, value) in a loaded scenario, containers included."""
    yield prefix, tree
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _paths(v, (*prefix, i))


def _replaced(tree, path, value):
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(tree, dict):
        return {**tree, head: _replaced(tree[head], rest, value)}
    return [_replaced(v, rest, value) if i == head else v for i, v in enumerate(tree)]


def _clear_error(exc: Exception, source: str = "hostile.yaml") -> bool:
    return isinstance(exc, (ConfigError, ValueError)) and str(exc).startswith(source) and len(str(exc)) < 2000


@pytest.mark.parametrize("scenario", MISSIONS, ids=lambda p: p.stem)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_shipped_scenario_with_any_value_made_absurd_validates_or_fails_clearly(scenario, data):
    base = load_yaml_mapping(scenario)
    paths = [p for p, _ in _paths(base) if p]
    path = data.draw(st.sampled_from(paths), label="path")
    hostile = _replaced(base, path, data.draw(ABSURD, label="value"))
    try:
        _validate(hostile)
    except Exception as exc:  # noqa: BLE001 - the point: nothing but a clear error
        assert _clear_error(exc), f"{type(exc).__name__}: {str(exc)[:300]}"


_KEYS = st.sampled_from(["name", "seed", "duration_s", "mode", "fleet", "world", "planner", "dataplane", "count",
                         "boats", "area", "targets", "zenoh", "security", "tls", "limits", "radio", "delay_s",
                         "north_min_m", "speed_mps", "connect", "auth"])
_TREES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=10)),
                      lambda kids: st.one_of(st.lists(kids, max_size=3), st.dictionaries(_KEYS, kids, max_size=4)),
                      max_leaves=25)


@settings(max_examples=200, deadline=None)
@given(tree=st.dictionaries(_KEYS, _TREES, max_size=6))
def test_any_scenario_tree_validates_or_fails_clearly(tree):
    try:
        _validate(tree)
    except Exception as exc:  # noqa: BLE001
        assert _clear_error(exc), f"{type(exc).__name__}: {str(exc)[:300]}"


@pytest.mark.parametrize("path, value", [
    (("world", "step_s"), 1.797693134862316e302),  # once an OverflowError: an infinite step in us
    (("world", "step_s"), 1e-300),                 # a zero step: the world's loop would never end
    (("planner", "iteration_s"), 1e-300),          # likewise the planners'
    (("planner", "iteration_s"), 1e308),
    (("world", "sensing", "sensor", "position_sigma_m"), 1e308),  # its square overflows
    (("world", "sensing", "sensor", "position_sigma_m"), 1e-300),  # a singular covariance
    (("world", "sensing", "sensor", "latency_s"), 1e308),
    (("world", "sensing", "sensor", "scan_rate_hz"), 1e-300),
    (("world", "sensing", "sensor", "radius_m"), 1e308),     # batches carry it as a float32
    (("world", "sensing", "radius_range_m"), [25.0, 1e308]),
    (("world", "area", "north_max_m"), 1e9),  # a coverage grid of 20 GiB
    (("fleet", "epoch_unix_s"), 1e308),
    (("fleet", "spacing_m"), 1e9),
    (("world", "target_defaults", "speed_mps"), 1e308),
])
def test_values_that_once_crashed_or_hung_a_run_are_refused_naming_the_field(path, value):
    data = load_yaml_mapping(MISSIONS[0])
    node = data
    for key in path[:-1]:  # the sections the value goes in, made if the scenario has none
        node = node.setdefault(key, {})
    node[path[-1]] = value
    with pytest.raises((ConfigError, ValueError)) as err:
        _validate(data)
    assert _clear_error(err.value) and path[-1] in str(err.value), str(err.value)


@pytest.mark.parametrize("body, message", [
    ("name: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"k{i}: &a{i} [{', '.join(['*a' if i == 0 else f'*a{i - 1}'] * 9)}]\n" for i in range(9)) + "seed: *a8\n",
     "expands to more than"),
    ("name: " + "[" * 5000 + "]" * 5000 + "\n", "nested more than"),
    ("name: x\nfleet: {count: 0}\n", "fleet: a mission needs 1 to 255 boats"),
    ("duration_s: 1000000000000\n", "duration_s: must be <="),
    ("dataplane: {limits: {position_m: -1}}\n", "dataplane.limits.position_m: must be > 0"),
    ("dataplane: {transport: zenoh, zenoh: {security: {tls: {root_ca_certificate: /no/ca.pem}}}}\n",
     "no such file '/no/ca.pem'"),
])
def test_fixed_hostile_scenarios_give_clear_errors_from_validate(tmp_path, body, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(body)
    res = subprocess.run([str(CLI), "validate", str(bad)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert str(bad) in res.stderr and message in res.stderr, res.stderr


def test_a_binary_scenario_is_named_by_validate(tmp_path):
    bad = tmp_path / "image.yaml"
    bad.write_bytes(bytes(range(256)) * 4)
    res = subprocess.run([str(CLI), "validate", str(bad)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and f"{bad}: not a text file" in res.stderr, res.stderr


def test_every_shipped_scenario_still_validates():
    for path in MISSIONS:
        _validate(yaml.safe_load(path.read_text()), str(path))
