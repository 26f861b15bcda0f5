"""Saved parameters: set over MAVLink (pymavlink on real TCP), kept across host restarts,
wiped, corrupt files reported and ignored, writes atomic."""

from __future__ import annotations

import os

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.param_store import ParamStore, parse_param_file
from autopilot_sim.scenario import BoatConfig, FleetConfig, GpsConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock
from tests.mavclient import MavClient, run_until


class Boats:
    """A lock-step host on free TCP ports with a store in `state_dir`; the warnings it gave."""

    def __init__(self, state_dir, count: int = 1, **fleet) -> None:
        self.warnings: list[str] = []
        self.store = ParamStore(state_dir, self.warnings.append)
        cfg = FleetConfig(count=count, gps=GpsConfig(noise_sigma_m=0.0, velocity_sigma_mps=0.0), **fleet)
        self.host = SitlHost(cfg, 1, LockstepClock(), base_port=0, param_store=self.store)
        self.client = MavClient.tcp(int(self.host.endpoints[0][1].rsplit(":", 1)[1]))

    def set(self, name: str, value: float, mav_type=M.MAV_PARAM_TYPE_REAL32, sysid: int = 1) -> None:
        c = self.client
        before = len(c.of_type("PARAM_VALUE"))
        c.send(c.mav.param_set_encode(sysid, 1, name.encode(), value, mav_type))
        assert run_until(self.host, [c], lambda: len(c.of_type("PARAM_VALUE")) > before, 1.0)

    def get(self, name: str, sysid: int = 1) -> float:
        c = self.client
        c.clear()
        c.send(c.mav.param_request_read_encode(sysid, 1, name.encode(), -1))
        assert run_until(self.host, [c], lambda: c.of_type("PARAM_VALUE"), 1.0)
        return c.of_type("PARAM_VALUE")[-1].param_value

    def close(self) -> None:
        self.client.close()
        self.host.close()


@pytest.fixture
def state(tmp_path):
    return tmp_path / "state"


def test_a_parameter_set_over_mavlink_is_there_after_a_restart(state):
    a = Boats(state)
    a.set("WP_SPEED", 3.0)
    a.set("CRUISE_THROTTLE", 60, M.MAV_PARAM_TYPE_INT8)
    a.close()
    text = (state / "boat1" / "params.parm").read_text()
    assert parse_param_file(text, state) == {"CRUISE_THROTTLE": 60.0, "WP_SPEED": 3.0}
    b = Boats(state)
    try:
        assert b.get("WP_SPEED") == 3.0 and b.get("CRUISE_THROTTLE") == 60
        assert b.host.fleet.ctl.speed_max_mps[0] == 3.0  # applied to the controller, not just listed
        assert b.host.boats[0].params.default("WP_SPEED") == 5.0 and not b.warnings
        # back to its default: no longer saved
        b.set("WP_SPEED", 5.0)
        assert parse_param_file((state / "boat1" / "params.parm").read_text(), state) == {"CRUISE_THROTTLE": 60.0}
    finally:
        b.close()


def test_each_boat_keeps_its_own_file_and_a_saved_sysid_takes_effect(state):
    a = Boats(state, count=2)
    a.set("MAV_SYSID", 7, M.MAV_PARAM_TYPE_INT16)  # the 4.7 spelling, saved as the canonical name
    a.close()
    assert (state / "boat1" / "params.parm").read_text().splitlines()[1:] == ["SYSID_THISMAV,7"]
    assert not (state / "boat2").exists()
    b = Boats(state, count=2)
    try:
        assert [sysid for sysid, _ in b.host.endpoints] == [7, 2]
        assert b.get("SYSID_THISMAV", sysid=7) == 7
    finally:
        b.close()


def test_scenario_values_are_defaults_and_saved_values_override_them(state):
    a = Boats(state, boats=(BoatConfig(params={"WP_SPEED": 2.5}),))
    assert a.host.boats[0].params.default("WP_SPEED") == 2.5
    a.set("WP_SPEED", 2.5)  # the scenario's value: nothing to save
    assert parse_param_file((state / "boat1" / "params.parm").read_text(), state) == {}
    a.set("WP_SPEED", 4.0)
    a.close()
    b = Boats(state, boats=(BoatConfig(params={"WP_SPEED": 2.5}),))
    try:
        assert b.get("WP_SPEED") == 4.0
    finally:
        b.close()


def test_wipe_forgets_the_saved_parameters(state):
    a = Boats(state)
    a.set("WP_SPEED", 3.0)
    a.close()
    assert ParamStore(state, print).wipe(3) == 1
    b = Boats(state)
    try:
        assert b.get("WP_SPEED") == 5.0 and not (state / "boat1" / "params.parm").exists()
    finally:
        b.close()


@pytest.mark.parametrize("content", [
    b"WP_SPEED,3.0\nthis is not a parameter line\n",
    b"WP_SPEED,nan\n",
    b"WP_SPEED,\n",
    b"\xff\xfe\x00garbage",
    b"A_NAME_LONGER_THAN_16,1\n",
])
def test_a_corrupt_file_is_reported_by_name_and_the_defaults_are_used(state, content):
    path = state / "boat1" / "params.parm"
    path.parent.mkdir(parents=True)
    path.write_bytes(content)
    b = Boats(state)
    try:
        assert len(b.warnings) == 1 and str(path) in b.warnings[0] and "defaults" in b.warnings[0]
        assert b.get("WP_SPEED") == 5.0
        assert path.read_bytes() == content  # kept until the next change replaces it
        b.set("LOIT_RADIUS", 4.0)
        assert parse_param_file(path.read_text(), path) == {"LOIT_RADIUS": 4.0}
    finally:
        b.close()


def test_an_unknown_saved_name_is_reported_and_dropped(state):
    path = state / "boat1" / "params.parm"
    path.parent.mkdir(parents=True)
    path.write_text("# from another release\nNO_SUCH_PARAM,1\nWP_SPEED 3.5\n")
    b = Boats(state)
    try:
        assert b.warnings == [f"{path}: no such parameter NO_SUCH_PARAM; dropped"]
        assert b.get("WP_SPEED") == 3.5
        b.set("LOIT_RADIUS", 4.0)
        assert parse_param_file(path.read_text(), path) == {"LOIT_RADIUS": 4.0, "WP_SPEED": 3.5}
    finally:
        b.close()


def test_a_failed_write_leaves_the_old_file_whole_and_the_boat_running(state, monkeypatch):
    b = Boats(state)
    try:
        b.set("WP_SPEED", 3.0)
        path = state / "boat1" / "params.parm"
        before = path.read_bytes()

        def no_replace(src, dst):
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(os, "replace", no_replace)
        b.set("WP_SPEED", 4.0)
        assert path.read_bytes() == before
        assert any("cannot save parameters" in w and str(path) in w for w in b.warnings)
        assert b.get("WP_SPEED") == 4.0  # the set took effect; only saving it failed
    finally:
        b.close()


def test_without_a_store_a_host_is_stateless(state, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    host = SitlHost(FleetConfig(count=1), 1, LockstepClock(), base_port=0)
    c = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    try:
        c.send(c.mav.param_set_encode(1, 1, b"WP_SPEED", 3.0, M.MAV_PARAM_TYPE_REAL32))
        assert run_until(host, [c], lambda: c.of_type("PARAM_VALUE"), 1.0)
        assert host.boats[0].param_protocol.on_saved is None
        assert list(tmp_path.iterdir()) == []
    finally:
        c.close()
        host.close()
