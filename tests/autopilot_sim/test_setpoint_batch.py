"""The fleet's batched setpoint path gives every boat exactly what message-by-message handling
gives: targets, timers, counters and every byte sent back, whatever mix of setpoints (of any
mask, frame, address and value) and other messages arrives, on one link or two, in any mode,
with or without a position fix, its links read by their parsers or split in one frame table."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.sitl_host import SitlHost, sysid_of
from bridge.clock import LockstepClock
from bridge.mavlink_codec import MavlinkEncoder
from bridge.transport import InProcessTransport
from tests.autopilot_sim.helpers import POS_ONLY, VEL_ONLY, VEL_YAW, VEL_YAW_RATE

N_BOATS = 4


class MessageByMessage(SitlHost):
    """The reference: every frame through `RoverAutopilot.receive`, none batched."""

    @staticmethod
    def _take_setpoints(heard, reads, now_us):
        return heard


def _rig(host_cls, second_link: bool, table: bool = False):
    boats = tuple(BoatConfig(north_m=20.0 * i, east_m=0.0) for i in range(N_BOATS))
    host = host_cls(FleetConfig(boats=boats), seed=3, clock=LockstepClock(), base_port=None)
    if table:  # every tick's links split in one frame table, however few
        host.table_min_chunks = 0
    ends = []
    for i in range(N_BOATS):
        for channel in range(2 if second_link and i == 1 else 1):
            boat_end, client_end = InProcessTransport.pair()
            host.attach(i, boat_end, channel)
            ends.append(client_end)
    return host, ends


_values = st.one_of(st.floats(-8, 8), st.sampled_from([0.0, -0.0, math.nan, math.inf]))
_setpoint = st.tuples(st.just("sp"), st.sampled_from([VEL_ONLY, VEL_ONLY, VEL_YAW, VEL_YAW_RATE, POS_ONLY, 0x0DC0, 0x0FFF]),
                      st.sampled_from([M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED,
                                       M.MAV_FRAME_BODY_NED, M.MAV_FRAME_GLOBAL_INT]),
                      st.sampled_from([0, 0, 1, 2, 9]), st.sampled_from([1, 1, 0, 7]), _values, _values)
_plain = st.tuples(st.just("sp"), st.just(VEL_ONLY), st.just(M.MAV_FRAME_LOCAL_NED), st.sampled_from([1, 0]),
                   st.sampled_from([1, 0]), st.floats(-8, 8), st.floats(-8, 8))  # what planners stream
_other = st.tuples(st.sampled_from(["guided", "hold", "arm", "disarm", "heartbeat", "gps_off", "gps_on"]))
_tick = st.lists(st.tuples(st.integers(0, N_BOATS), st.one_of(_plain, _plain, _plain, _setpoint, _other)), max_size=10)


def _message(item, sysid):
    if item[0] == "sp":
        _, mask, frame, target, comp, vx, vy = item
        target = sysid if target == 1 else target
        return M.MAVLink_set_position_target_local_ned_message(0, target, comp, frame, mask, 0, 0, 0, vx, vy, 0,
                                                                0, 0, 0, 0.5, 0.1)
    kind = item[0]
    if kind == "heartbeat":
        return M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    if kind in ("guided", "hold"):
        return M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15 if kind == "guided" else 4,
                                              0, 0, 0, 0, 0)
    return M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, kind == "arm", 0,
                                          0, 0, 0, 0, 0)


def _state(host, ends):
    f = host.fleet
    boats = [(b.mode, b.guided_attitude_target, b.guided_last_us, b.now_us, vars(b.counters).copy())
             for b in host.boats]
    arrays = [getattr(f.ctl, name).copy() for name in ("kind", "heading_rad", "speed_mps", "turn_rate_rps",
                                                        "point_n_m", "point_e_m")]
    return boats, arrays, f.dyn.yaw_rad.copy(), f.dyn.surge_mps.copy(), [b"".join(d for _, d in e.poll()) for e in ends]


@settings(max_examples=30, deadline=None)
@given(st.lists(_tick, min_size=1, max_size=12), st.booleans(), st.booleans())
def test_batched_setpoints_leave_every_boat_as_message_by_message_handling(ticks, second_link, table):
    rigs = [_rig(SitlHost, second_link, table), _rig(MessageByMessage, second_link)]
    encoders = [[MavlinkEncoder(255, 190) for _ in rig[1]] for rig in rigs]
    for host, ends in rigs:  # every boat in GUIDED and armed, but one boat (index 3) left in HOLD
        for k, e in enumerate(ends):
            boat = min(k, N_BOATS - 1) if not second_link else (k if k < 2 else k - 1)
            for item in ([("guided",), ("arm",)] if boat != 3 else [("hold",)]):
                e.send(MavlinkEncoder(255, 191).encode(_message(item, sysid_of(boat))))
        for _ in range(200):  # past the boot's wait for a position estimate
            host.step()
    assert [b.position_ready() for b in rigs[0][0].boats] == [True] * N_BOATS
    for tick in ticks:
        for (host, ends), encs in zip(rigs, encoders):
            for link, item in tick:
                link = min(link, len(ends) - 1)
                boat = link if not second_link else (link if link < 2 else link - 1)
                if item[0] in ("gps_off", "gps_on"):  # the fix lost or back, as fault injection does it
                    host.fleet.gps_ok[boat] = item[0] == "gps_on"
                else:
                    ends[link].send(encs[link].encode(_message(item, sysid_of(boat))))
            host.step()
        a, b = (_state(host, ends) for host, ends in rigs)
        assert a[0] == b[0]
        for x, y in zip(a[1] + [a[2], a[3]], b[1] + [b[2], b[3]]):
            assert np.array_equal(x, y, equal_nan=True)
        assert a[4] == b[4]
