"""The fleet's update schedule runs a boat's 10 Hz loop only when it has something to do, and
leaves every boat exactly as running every loop at every tick does: modes, failsafes, timers,
counters and every byte sent, whatever mix of setpoints, mode changes, arming, parameter sets,
GCS heartbeats, silences, lost fixes, reboots, stalled uploads and drained batteries comes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.sitl_host import SitlHost, sysid_of
from bridge.clock import LockstepClock
from bridge.mavlink_codec import MavlinkEncoder
from bridge.transport import InProcessTransport
from tests.autopilot_sim.helpers import POS_ONLY, VEL_ONLY

N_BOATS = 3
MODES = {"guided": 15, "hold": 4, "rtl": 11}
PARAMS = {
    "GUID_TIMEOUT": [0.3, 1.0, 3.0],
    "FS_GCS_ENABLE": [0, 1, 2],
    "FS_GCS_TIMEOUT": [2.0, 3.5],
    "FS_ACTION": [1, 2],
    "FS_EKF_THRESH": [0.0, 0.8],
    "BATT_MONITOR": [0, 4],
    "BATT_LOW_VOLT": [0.0, 10.5, 12.3],
    "BATT_CRT_VOLT": [0.0, 10.0, 11.6],
    "BATT_LOW_MAH": [0.0, 2000.0],
    "BATT_CRT_MAH": [0.0, 500.0],
    "BATT_LOW_TIMER": [0, 1],
    "BATT_FS_VOLTSRC": [0, 1],
    "BATT_FS_LOW_ACT": [0, 1, 2],
}


class EveryLoop(SitlHost):
    """The reference: every boat's 10 Hz loop runs at every 10 Hz tick."""

    def _updates_due(self, now_us):
        return [True] * len(self.boats)


def _rig(host_cls):
    boats = tuple(BoatConfig(north_m=30.0 * i, east_m=0.0, position_ready_s=2.0) for i in range(N_BOATS))
    host = host_cls(FleetConfig(boats=boats), seed=5, clock=LockstepClock(), base_port=None)
    ends = []
    for i in range(N_BOATS):
        boat_end, client_end = InProcessTransport.pair()
        host.attach(i, boat_end, 0)
        ends.append(client_end)
    return host, ends


_param = st.sampled_from(sorted(PARAMS)).flatmap(lambda name: st.tuples(st.just("param"), st.just(name),
                                                                         st.sampled_from(PARAMS[name])))
_setpoint = st.tuples(st.just("sp"), st.floats(-3, 3), st.floats(-3, 3))
_event = st.one_of(
    _setpoint, _setpoint, _setpoint,  # what planners send most
    st.tuples(st.just("to"), st.floats(-8, 8), st.floats(-8, 8)),  # a point a few metres off: arrival
    st.tuples(st.sampled_from(sorted(MODES))),
    st.tuples(st.sampled_from(["arm", "disarm", "heartbeat", "heartbeat", "gps_off", "gps_on", "drain"])),
    st.tuples(st.just("direct"), st.sampled_from(sorted(MODES) + ["arm", "arm_force", "disarm"])),  # a script's calls
    st.tuples(st.just("reboot")),  # power off and on, as fault injection does: the estimate not ready for a while
    st.tuples(st.just("upload")),  # a mission upload that stalls: the boat asks again, then gives up
    _param, _param,
)
#: each boat's failsafe and timeout parameters at the start
_config = st.fixed_dictionaries({name: st.sampled_from(values) for name, values in PARAMS.items()})
# a step: some events, then this many 20 ms ticks (silences long enough for timeouts to fire)
_step = st.tuples(st.lists(st.tuples(st.integers(0, N_BOATS - 1), _event), max_size=4),
                  st.sampled_from([1, 3, 7, 26, 60, 130]))


def _message(event, sysid, boat):
    kind = event[0]
    if kind == "sp":
        return M.MAVLink_set_position_target_local_ned_message(0, sysid, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0,
                                                                event[1], event[2], 0, 0, 0, 0, 0, 0)
    if kind == "to":
        n, e = boat.estimate_ne()
        return M.MAVLink_set_position_target_local_ned_message(0, sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                                n + event[1], e + event[2], 0, 0, 0, 0, 0, 0, 0, 0, 0)
    if kind == "upload":
        return M.MAVLink_mission_count_message(sysid, 1, 3, 0)
    if kind == "heartbeat":
        return M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    if kind in MODES:
        return M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, MODES[kind], 0, 0, 0, 0, 0)
    if kind == "param":
        return M.MAVLink_param_set_message(sysid, 1, event[1].encode(), float(event[2]), M.MAV_PARAM_TYPE_REAL32)
    return M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, kind == "arm", 0,
                                          0, 0, 0, 0, 0)


def _state(host):
    boats = []
    for b in host.boats:
        g, e, bat = b.gcs_failsafe, b.ekf_failsafe, b.battery_failsafe
        boats.append((b.mode, b.armed, b.guided_attitude_target, b.guided_last_us, b.now_us, vars(b.counters).copy(),
                      g.bits, g.triggered, g.start_us, e.fail_count, e.active, bat.monitor.level, bat.priority))
    ctl = host.fleet.ctl
    return boats, [getattr(ctl, name).copy() for name in ("kind", "heading_rad", "speed_mps", "point_n_m", "point_e_m")]


def _run_both(configs, steps):
    """Both hosts from the same start (each boat's `configs`, heard, GUIDED, armed, streaming)
    through `steps`, compared after each; returns the scheduled host."""
    rigs = [_rig(SitlHost), _rig(EveryLoop)]
    encoders = [[MavlinkEncoder(255, 190) for _ in ends] for _, ends in rigs]
    for (host, ends), encs in zip(rigs, encoders):
        params = [[("param", *kv) for kv in config.items()] for config in configs]
        flying = [[("heartbeat",), ("guided",), ("arm",), ("sp", 1.0, 0.5)]] * N_BOATS
        for per_boat in (params, flying):  # the parameters, then (the estimate ready) GUIDED and armed
            for i, end in enumerate(ends):
                for event in per_boat[i]:
                    end.send(encs[i].encode(_message(event, sysid_of(i), host.boats[i])))
            for _ in range(120):
                host.step()
    for events, ticks in steps:
        for (host, ends), encs in zip(rigs, encoders):
            for i, event in events:
                _apply(host, ends[i], encs[i], i, event)
            for _ in range(ticks):
                host.step()
        (a, a_arrays), (b, b_arrays) = (_state(host) for host, _ in rigs)
        assert a == b
        for x, y in zip(a_arrays, b_arrays):
            assert np.array_equal(x, y, equal_nan=True)
        assert [e.poll() for e in rigs[0][1]] == [e.poll() for e in rigs[1][1]]
    return rigs[0][0]


def _apply(host, end, enc, i, event):
    boat = host.boats[i]
    if event[0] in ("gps_off", "gps_on"):  # the fix lost or back, as fault injection does it
        host.fleet.gps_ok[i] = event[0] == "gps_on"
    elif event[0] == "drain":  # hard running: half the pack gone
        host.fleet.battery.consumed_mah[i] += 1700.0
    elif event[0] == "reboot":
        boat.power_off()
        boat.boot(host.now_us)
    elif event[0] == "direct":
        if event[1] in MODES:
            boat.set_mode(MODES[event[1]])
        elif event[1].startswith("arm"):
            boat.arm(force=event[1] == "arm_force")
        else:
            boat.disarm()
    else:
        end.send(enc.encode(_message(event, sysid_of(i), boat)))


@settings(max_examples=30, deadline=None)
@given(st.lists(_config, min_size=N_BOATS, max_size=N_BOATS), st.lists(_step, min_size=1, max_size=12))
def test_the_update_schedule_leaves_every_boat_as_running_every_loop(configs, steps):
    _run_both(configs, steps)


DEFAULTS = {name: values[0] for name, values in PARAMS.items()} | {"GUID_TIMEOUT": 3.0, "BATT_MONITOR": 4}


def test_a_battery_low_by_capacity_alone_is_acted_on_at_the_same_tick():
    """No voltage threshold: only the capacity watch wakes the loop."""
    config = DEFAULTS | {"BATT_LOW_MAH": 2000.0, "BATT_FS_LOW_ACT": 2}
    host = _run_both([config] * N_BOATS, [([(0, ("drain",))], 26), ([], 3)])
    assert host.boats[0].mode == MODES["hold"] and host.boats[1].mode == MODES["guided"]


def test_a_boat_armed_by_force_before_its_estimate_is_ready_counts_ekf_checks():
    """After a reboot the estimate takes a while: a forced arm in that time must wake the loop."""
    config = DEFAULTS | {"FS_EKF_THRESH": 0.8}
    host = _run_both([config] * N_BOATS, [([(1, ("reboot",)), (1, ("direct", "arm_force"))], 60)])
    assert host.boats[1].armed and host.boats[1].ekf_failsafe.active


def test_a_streaming_swarm_runs_few_loops():
    """GUIDED boats fed setpoints at 10 Hz and GCS heartbeats at 1 Hz: a loop runs when a
    heartbeat has come (the failsafe's timer moves), not at every tick."""
    host, ends = _rig(SitlHost)
    encs = [MavlinkEncoder(255, 190) for _ in ends]
    ran = []
    real = host._updates_due

    def counting(now_us):
        due = real(now_us)
        ran.append(sum(due))
        return due
    host._updates_due = counting
    for k in range(1500):  # 30 s
        for i, end in enumerate(ends):
            events = [("sp", 1.0, 0.5)] if k % 5 == 0 else []
            if k % 50 == 0:
                events.append(("heartbeat",))
            if k == 110:  # the estimate ready
                events += [("guided",), ("arm",)]
            for event in events:
                end.send(encs[i].encode(_message(event, sysid_of(i), host.boats[i])))
        host.step()
    assert [b.mode for b in host.boats] == [MODES["guided"]] * N_BOATS and all(b.armed for b in host.boats)
    assert sum(b.counters.guided_timeouts for b in host.boats) == 0
    loops = ran[25:]  # flying
    assert sum(loops) <= 1.5 * N_BOATS * len(loops) / 10  # about one loop in ten: after each heartbeat
