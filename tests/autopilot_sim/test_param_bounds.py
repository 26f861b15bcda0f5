"""Parameter bounds and failure containment, over real MAVLink bytes on real TCP sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim import telemetry
from autopilot_sim.autopilot import RoverAutopilot
from autopilot_sim.params import PARAM_BOUNDS, REAL32
from tests.autopilot_sim.conftest import Rig, make_host
from tests.autopilot_sim.helpers import fly, guided_armed, texts
from tests.mavclient import MavClient, run_until


def _f32(value: float) -> float:
    return float(np.float32(value))


def _outside(bound: float, direction: float, mav_type: int) -> float:
    """The nearest value beyond `bound` a PARAM_SET can carry: the next float32 for REAL32,
    the next integer for integer types."""
    if mav_type == REAL32:
        return float(np.nextafter(np.float32(bound), np.float32(direction)))
    return bound + math.copysign(1.0, direction)


def _param_values(client: MavClient, name: str) -> list[float]:
    return [m.param_value for m in client.of_type("PARAM_VALUE") if m.param_id == name]


def test_param_set_at_every_parameters_extremes_is_accepted_inside_refused_outside(tcp_rig):
    """For each parameter: min and max are stored and echoed; just outside, NaN, +-inf and
    a huge value are refused with 'Param write denied' and the unchanged value re-sent."""
    rig, c = tcp_rig, tcp_rig.client
    refused_total = 0
    for name, (b, _alias) in PARAM_BOUNDS.items():
        lo, hi = b.min_value, b.max_value
        sets = [(lo, lo), (_outside(lo, -math.inf, b.mav_type), lo), (hi, hi),
                (_outside(hi, math.inf, b.mav_type), hi), (math.nan, hi), (math.inf, hi),
                (-math.inf, hi), (3e38, hi), (-3e38, hi)]
        c.clear()
        for value, _echo in sets:
            c.send(c.mav.param_set_encode(0, 1, name.encode(), value, b.mav_type))  # any sysid
        n = len(sets)
        assert run_until(rig.host, [c], lambda name=name, n=n: len(_param_values(c, name)) >= n, 2.0), name
        assert _param_values(c, name) == [_f32(echo) for _value, echo in sets], name
        denied = [t for t in texts(rig) if t.startswith(f"Param write denied ({name})")]
        assert len(denied) == 7, (name, denied)
        refused_total += len(denied)
        assert rig.host.boats[0].params.get(name) == pytest.approx(_f32(hi))
    assert rig.host.failures == {}
    assert refused_total == 7 * len(PARAM_BOUNDS)


def test_a_boat_runs_with_every_sim_parameter_at_its_extremes(tcp_rig):
    """The hull at its stiffest (max thrust, min top speed, min time constants) and its
    softest stays finite while driven: no NaN speeds, no crash."""
    rig, c = tcp_rig, tcp_rig.client
    sim = {n: b for n, (b, _a) in PARAM_BOUNDS.items() if n.startswith("SIM_")}
    guided_armed(rig)
    for pick in ("min", "max", "stiff"):
        for name, b in sim.items():
            value = {"min": b.min_value, "max": b.max_value}.get(pick, b.min_value)
            if pick == "stiff" and name == "SIM_HULL_ACCEL":
                value = b.max_value
            c.send(c.mav.param_set_encode(1, 1, name.encode(), value, b.mav_type))
        fly(rig, 3.0, 5.0, 5.0)
        dyn = rig.host.fleet.dyn
        assert np.isfinite([dyn.surge_mps[0], dyn.north_m[0], dyn.east_m[0]]).all(), pick
        # The semi-implicit drag step may overshoot u_max by at most one tick of thrust.
        p = rig.host.boats[0].params
        dt_s = rig.host.dt_us / 1e6
        assert abs(dyn.surge_mps[0]) <= p.get("SIM_HULL_SPD_MAX") + p.get("SIM_HULL_ACCEL") * dt_s
    assert rig.host.failures == {}
    assert c.of_type("GLOBAL_POSITION_INT")


class _FailingAutopilot(RoverAutopilot):
    """A boat with a fault planted at one place: PARAM_SET, its update or building its
    SYSTEM_TIME (a batch of every boat's: the others' still go out), once `armed_fault`
    names it."""

    armed_fault = ""

    def receive(self, port, peer, frame, msg, now_us):
        if self.armed_fault == "receive" and msg.get_type() == "PARAM_SET":
            raise ZeroDivisionError("planted fault")
        super().receive(port, peer, frame, msg, now_us)

    def update(self, now_us):
        if self.armed_fault == "update":
            raise ZeroDivisionError("planted fault")
        super().update(now_us)

    @property
    def epoch_unix_s(self):  # read by SYSTEM_TIME's builder alone (signing is off)
        if self.armed_fault == "telemetry":
            raise ZeroDivisionError("planted fault")
        return self.__dict__["epoch_unix_s"]

    @epoch_unix_s.setter
    def epoch_unix_s(self, value):
        self.__dict__["epoch_unix_s"] = value


@pytest.mark.parametrize("where, doing", [("receive", "handling PARAM_SET"),
                                          ("update", "in its update"),
                                          ("telemetry", f"building message {M.MAVLINK_MSG_ID_SYSTEM_TIME}")])
def test_a_failing_boat_reports_critical_and_stops_while_the_others_go_on(where, doing):
    host = make_host(count=3)
    clients = [MavClient.tcp(int(ep.rsplit(":", 1)[1])) for _sysid, ep in host.endpoints]
    try:
        bad = host.boats[1]
        bad.__class__ = _FailingAutopilot
        run_until(host, clients, lambda: all(c.of_type("HEARTBEAT") for c in clients), 3.0)
        bad.armed_fault = where
        clients[1].send(clients[1].mav.param_set_encode(2, 1, b"CRUISE_SPEED", 3.0, REAL32))
        assert run_until(host, clients, lambda: 1 in host.failures, 2.0)
        assert host.failures[1].startswith(f"{doing}: ZeroDivisionError: planted fault")
        crit = [m for m in clients[1].of_type("STATUSTEXT") if m.severity == M.MAV_SEVERITY_CRITICAL]
        assert crit and crit[0].text.startswith("Internal Error: ZeroDivisionError")
        if where == "telemetry":  # the tick's messages after the one it could not build stay home,
            run_until(host, clients, lambda: False, 0.1)  # those built before it follow its text
            after = clients[1].received[clients[1].received.index(crit[0]) + 1:]
            later = set(telemetry.STREAMED[telemetry.STREAMED.index(M.MAVLINK_MSG_ID_SYSTEM_TIME):])
            assert not [m.get_type() for m in after if m.get_srcSystem() == 2 and m.get_msgId() in later]
            assert [m for m in after if m.get_srcSystem() == 2 and m.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT]
        for c in clients:
            c.clear()
        frames_in = host.links()[1].snapshot().frames_in
        for i in (0, 1, 2):  # the others still answer a PARAM_SET; the stopped boat does not
            clients[i].send(clients[i].mav.param_set_encode(i + 1, 1, b"CRUISE_SPEED", 4.0, REAL32))
        run_until(host, clients, lambda: False, 3.0)
        assert clients[1].of_type("HEARTBEAT") == [] and clients[1].of_type("PARAM_VALUE") == []
        assert host.links()[1].snapshot().frames_in == frames_in + 1  # its input is drained
        for i in (0, 2):
            assert len(clients[i].of_type("HEARTBEAT")) >= 2
            assert [m.param_value for m in clients[i].of_type("PARAM_VALUE")] == [4.0]
        assert list(host.failures) == [1]
    finally:
        for c in clients:
            c.close()
        host.close()


def test_a_refused_set_answers_the_sender_and_an_accepted_one_every_client():
    """A refused set changes nothing, so only the sender gets the unchanged value back
    (ArduPilot answers the sender); an accepted one is broadcast to every client."""
    host = make_host()
    port = int(host.endpoints[0][1].rsplit(":", 1)[1])
    a, b = MavClient.tcp(port), MavClient.tcp(port, sysid=254)
    try:
        rig = Rig(host, a)
        run_until(host, [a, b], lambda: a.of_type("HEARTBEAT") and b.of_type("HEARTBEAT"), 3.0)
        a.send(a.mav.param_set_encode(1, 1, b"SIM_GPS_NOISE", 1e7, REAL32))
        a.send(a.mav.param_set_encode(1, 1, b"SIM_GPS_NOISE", 2.0, REAL32))
        run_until(host, [a, b], lambda: len(_param_values(a, "SIM_GPS_NOISE")) >= 2
                  and _param_values(b, "SIM_GPS_NOISE"), 2.0)
        assert _param_values(a, "SIM_GPS_NOISE") == [0.0, 2.0]
        assert _param_values(b, "SIM_GPS_NOISE") == [2.0]
        assert "Param write denied (SIM_GPS_NOISE): 10000000 outside 0..100" in texts(rig)
    finally:
        a.close()
        b.close()
        host.close()


def test_request_data_stream_is_held_to_the_stream_rate_range(tcp_rig):
    rig, c = tcp_rig, tcp_rig.client
    c.send(c.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 1000, 1))
    rig.host.run_for(0.1)
    assert rig.host.boats[0].params.get("SR0_EXTRA1") == PARAM_BOUNDS["SR0_EXTRA1"][0].max_value == 50
