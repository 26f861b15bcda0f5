"""The boat-model conformance suite: every registered model through the same checks (units
and frames, determinism, stopping, turning, speed limits, the GUIDED responses against its
ardurover frame), and the registry, mixed fleets and frame parameters around them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.boat_models import BOAT_MODELS, model_class
from autopilot_sim.boat_models.base import THROTTLE_LEFT, THROTTLE_RIGHT
from autopilot_sim.dynamics import FleetDynamics
from autopilot_sim.hull import HULL_PRESETS
from autopilot_sim.response import REFERENCE, figures, fly_script
from autopilot_sim.scenario import BoatConfig, FleetConfig
from bridge.config import ConfigError, from_dict
from tests.autopilot_sim.conftest import make_host
from tests.mavclient import MavClient, run_until

MODELS = sorted(BOAT_MODELS)
DT_S = 0.02


def _fleet(model: str, n: int = 1, yaw_deg: float = 0.0) -> FleetDynamics:
    return FleetDynamics([model] * n, [HULL_PRESETS[model]] * n, np.zeros(n), np.zeros(n),
                         np.full(n, math.radians(yaw_deg)))


def _run(dyn: FleetDynamics, seconds: float, throttle, yaw_rate_rps=0.0) -> None:
    for _ in range(int(seconds / DT_S)):
        dyn.demand.throttle = np.broadcast_to(np.asarray(throttle, dtype=float), (dyn.n,)).copy()
        dyn.demand.yaw_rate_rps = np.broadcast_to(np.asarray(yaw_rate_rps, dtype=float), (dyn.n,)).copy()
        dyn.step(DT_S)


@pytest.mark.parametrize("model", MODELS)
def test_velocity_is_surge_along_the_heading_in_ned_and_position_integrates_it(model):
    dyn = _fleet(model, yaw_deg=30.0)
    _run(dyn, 5.0, 0.5)
    u, yaw = float(dyn.surge_mps[0]), float(dyn.yaw_rad[0])
    assert u > 0.5 and abs(math.degrees(yaw) - 30.0) < 1e-9
    assert dyn.vn_mps[0] == pytest.approx(u * math.cos(yaw)) and dyn.ve_mps[0] == pytest.approx(u * math.sin(yaw))
    assert math.degrees(math.atan2(dyn.east_m[0], dyn.north_m[0])) == pytest.approx(30.0)
    north0 = float(dyn.north_m[0])
    _run(dyn, DT_S, 0.5)
    assert dyn.north_m[0] - north0 == pytest.approx(dyn.vn_mps[0] * DT_S)


@pytest.mark.parametrize("model", MODELS)
def test_same_inputs_same_trajectory(model):
    a, b = _fleet(model, 3), _fleet(model, 3)
    for dyn in (a, b):
        _run(dyn, 4.0, [1.0, 0.3, -0.5], [0.5, -0.2, 0.0])
    for name in ("north_m", "east_m", "yaw_rad", "surge_mps", "yaw_rate_rps", "throttle"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("model", MODELS)
def test_full_throttle_settles_at_the_hull_speed_and_never_beyond(model):
    dyn = _fleet(model)
    speeds = []
    for _ in range(60):
        _run(dyn, 0.5, 1.0)
        speeds.append(float(dyn.surge_mps[0]))
    top = HULL_PRESETS[model].max_speed_mps
    assert max(speeds) <= top + 1e-9 and speeds[-1] == pytest.approx(top, rel=0.02)


@pytest.mark.parametrize("model", MODELS)
def test_a_boat_without_thrust_coasts_down_and_never_reverses(model):
    dyn = _fleet(model)
    _run(dyn, 6.0, 1.0)
    speeds = []
    for _ in range(60):
        _run(dyn, 0.5, 0.0)
        speeds.append(float(dyn.surge_mps[0]))
    # quadratic drag alone: u(t) = 1 / (1/u0 + k t), so it halves and keeps falling, never below 0
    assert all(b <= a for a, b in zip(speeds, speeds[1:])) and 0.0 <= speeds[-1] < 0.5 * speeds[0]


@pytest.mark.parametrize("model", MODELS)
def test_a_positive_turn_demand_turns_clockwise_within_the_rate_limit(model):
    dyn = _fleet(model)
    _run(dyn, 4.0, 0.5)
    yaw0 = float(dyn.yaw_rad[0])
    _run(dyn, 0.5, 0.5, 1.0)
    assert dyn.yaw_rad[0] > yaw0 and 0 < dyn.yaw_rate_rps[0] <= math.radians(HULL_PRESETS[model].max_turn_rate_dps)
    _run(dyn, 2.0, 0.5, -1.0)
    assert dyn.yaw_rate_rps[0] < 0


def test_a_skid_boat_pivots_at_rest_and_a_rudder_boat_barely_does():
    rates = {}
    for model in MODELS:
        dyn = _fleet(model)
        _run(dyn, 2.0, 0.0, 2.0)
        rates[model] = float(dyn.yaw_rate_rps[0])
    assert rates["motorboat-skid"] > math.radians(60) and rates["motorboat"] < math.radians(45)
    dyn = _fleet("motorboat-skid")
    _run(dyn, 2.0, 0.0, 2.0)
    out = dyn.outputs(0)
    assert out[THROTTLE_LEFT] > 0.9 and out[THROTTLE_RIGHT] < -0.9  # two throttles, opposite


@pytest.mark.parametrize("model", MODELS)
def test_guided_responses_are_within_ten_percent_of_ardurover(model):
    got = figures(fly_script(BoatConfig(model=model)))
    for key, ref in REFERENCE[model].items():
        assert abs(got[key] / ref - 1) <= 0.10, (key, got[key], ref)
    assert got["overshoot_deg"] <= 5.0


def test_a_mixed_fleet_steps_each_boat_as_its_own_model_alone():
    models = ["motorboat", "motorboat-skid", "motorboat", "motorboat-skid"]
    mixed = FleetDynamics(models, [HULL_PRESETS[m] for m in models], np.zeros(4), np.zeros(4), np.zeros(4))
    alone = {m: _fleet(m, 2) for m in set(models)}
    demand = [0.8, 0.6, 0.4, 0.9], [0.3, -0.6, 0.0, 0.9]
    _run(mixed, 5.0, *demand)
    _run(alone["motorboat"], 5.0, [0.8, 0.4], [0.3, 0.0])
    _run(alone["motorboat-skid"], 5.0, [0.6, 0.9], [-0.6, 0.9])
    assert np.array_equal(mixed.north_m[[0, 2]], alone["motorboat"].north_m)
    assert np.array_equal(mixed.yaw_rad[[1, 3]], alone["motorboat-skid"].yaw_rad)


def test_an_unknown_model_is_refused_naming_the_choices(tmp_path):
    with pytest.raises(ValueError, match=r"unknown boat model 'canoe' \(known: motorboat, motorboat-skid\)"):
        model_class("canoe")
    with pytest.raises(ConfigError, match=r"fleet: boats\[0\]: unknown boat model 'canoe'"):
        from_dict(FleetConfig, {"boats": [{"model": "canoe"}]}, source="fleet")


def test_a_skid_boat_has_the_parameters_a_gcs_expects_over_mavlink():
    host = make_host(boats=[BoatConfig(model="motorboat-skid"), BoatConfig()])
    clients = [MavClient.tcp(int(url.rsplit(":", 1)[1])) for _, url in host.endpoints]
    try:
        want = {"SERVO1_FUNCTION": (73, 26), "SERVO3_FUNCTION": (74, 70), "CRUISE_SPEED": (3.0, 2.0),
                "CRUISE_THROTTLE": (75, 50)}
        for c, sysid in zip(clients, (1, 2)):
            for name in want:
                c.send(c.mav.param_request_read_encode(sysid, 1, name.encode(), -1))
        got = lambda c: {m.param_id: m.param_value for m in c.of_type("PARAM_VALUE")}  # noqa: E731
        assert run_until(host, clients, lambda: all(len(got(c)) == len(want) for c in clients), 2.0)
        for k, (skid, rudder) in want.items():
            assert (got(clients[0])[k], got(clients[1])[k]) == (skid, rudder), k
        assert host.fleet.dyn.model_of(0).name == "motorboat-skid"
    finally:
        for c in clients:
            c.close()
        host.close()


def test_servo_output_raw_shows_a_skid_boats_two_throttles_over_mavlink():
    """A skid boat pivoting at rest: SERVO1 (throttle left, 73) above trim, SERVO3 (throttle
    right, 74) below; the rudder boat's SERVO1 is its steering, SERVO3 its throttle."""
    host = make_host(boats=[BoatConfig(model="motorboat-skid"), BoatConfig(east_m=20)])
    clients = [MavClient.tcp(int(url.rsplit(":", 1)[1])) for _, url in host.endpoints]
    try:
        for c, sysid in zip(clients, (1, 2)):
            for cmd, p1, p2 in ((M.MAV_CMD_DO_SET_MODE, 1, 15), (M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0),
                                (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 100_000)):
                c.send(c.mav.command_long_encode(sysid, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0))
        run_until(host, clients, lambda: False, 0.5)
        for c, sysid in zip(clients, (1, 2)):  # turn onto east from rest: a hard turn demand
            c.send(c.mav.set_position_target_local_ned_encode(0, sysid, 1, M.MAV_FRAME_LOCAL_NED, 2503, 0, 0, 0,
                                                              0.0, 0, 0, 0, 0, 0, math.pi / 2, 0))
        for c in clients:
            c.clear()
        run_until(host, clients, lambda: False, 0.8)
        skid, rudder = (c.of_type("SERVO_OUTPUT_RAW")[-1] for c in clients)
        assert skid.servo1_raw > 1600 and skid.servo3_raw < 1400
        assert rudder.servo1_raw > 1550 and abs(rudder.servo3_raw - 1500) <= 20
    finally:
        for c in clients:
            c.close()
        host.close()


@pytest.mark.parametrize("model", MODELS)
def test_a_boat_at_rest_drifts_with_the_current_and_its_share_of_the_wind_as_set_now(model):
    dyn = _fleet(model, 2)
    current, wind = (0.3, -0.2), (2.0, 1.0)

    def drift() -> np.ndarray:
        dyn.demand.throttle, dyn.demand.yaw_rate_rps = np.zeros(2), np.zeros(2)
        dyn.step(DT_S, current, wind)
        return np.column_stack([dyn.vn_mps, dyn.ve_mps])

    ratio = HULL_PRESETS[model].wind_drift_ratio
    assert drift() == pytest.approx(np.array([[0.3 + ratio * 2.0, -0.2 + ratio * 1.0]] * 2))
    dyn.set_param(1, "SIM_WIND_DRIFT", 0.5)  # one boat's share of the wind, changed mid-run
    assert drift() == pytest.approx(np.array([[0.3 + ratio * 2.0, -0.2 + ratio * 1.0], [1.3, 0.3]]))
    current = (0.0, 0.0)  # the water stops: only the wind is left
    assert drift() == pytest.approx(np.array([[ratio * 2.0, ratio * 1.0], [1.0, 0.5]]))
    current, wind = np.array([0.1, 0.0]), np.array(wind)  # as arrays, as any sequence of two
    assert drift() == pytest.approx(np.array([[0.1 + ratio * 2.0, ratio * 1.0], [1.1, 0.5]]))
