"""The planner's MAVLink side against simulated ArduPilot-Rover boats, in sim time."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.sitl_host import SERIAL0, SitlHost
from bridge.clock import LockstepClock
from bridge.geodesy import LocalTangentPlane
from bridge.mavlink_codec import FrameParser, MavlinkEncoder, decode
from bridge.mavlink_link import TABLE_MIN_CHUNKS, MavlinkLink
from bridge.mavlink_vehicle import (
    DEFAULT_GCS,
    GUIDED,
    VELOCITY_ONLY_MASK,
    GcsConfig,
    GcsLink,
    MavlinkVehicle,
    step_links,
    velocity_setpoint_frame,
)
from bridge.recording import RecordingLink, TlogWriter
from bridge.transport import InProcessTransport


class Tap:
    """A transport wrapper recording every frame the GCS sends (decoded by the codec)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.parser = FrameParser()
        self.sent = []

    def send(self, data, peer=None):
        self.sent.extend(decode(f) for f in self.parser.feed(data))
        self.inner.send(data, peer)

    def poll(self):
        return self.inner.poll()

    def peers(self):
        return self.inner.peers()

    def close(self):
        self.inner.close()


def _rig(boats=None, gcs=DEFAULT_GCS, count=1, radio=None):
    """A host of boats and a GCS link to each over in-process pairs; `radio(host, tap)`, if
    given, wraps the GCS end (an emulated link)."""
    cfg = FleetConfig(boats=tuple(boats)) if boats else FleetConfig(count=count)
    host = SitlHost(cfg, 1, LockstepClock(), base_port=None)
    links = []
    for i in range(len(host.boats)):
        boat_end, gcs_end = InProcessTransport.pair()
        host.attach(i, boat_end, SERIAL0)
        tap = Tap(gcs_end)
        links.append((GcsLink(MavlinkLink(radio(host, tap) if radio else tap), host.plane, gcs), tap))
    host.tick_hooks.extend(lambda now, g=g: g.step(now) for g, _ in links)
    return host, links


def test_vehicle_is_brought_to_guided_armed_with_streams_raised_and_placed_in_the_fleet_frame():
    host, [(gcs, tap)] = _rig([BoatConfig(north_m=30.0, east_m=-20.0)])
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=10)
    v = gcs.vehicles[1]
    assert v.mode == GUIDED and v.armed
    assert abs(v.north_m - 30.0) < 2.0 and abs(v.east_m + 20.0) < 2.0  # GLOBAL_POSITION_INT -> fleet frame
    intervals = [m for m in tap.sent if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert intervals and intervals[0].param1 == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and intervals[0].param2 == 100_000
    seen = []
    host.tick_hooks.append(lambda now: seen.append(v.position_us))
    host.run_for(2.0)
    assert len(set(seen)) >= 19  # about 10 Hz of fresh positions
    hbs = [m for m in tap.sent if m.get_type() == "HEARTBEAT"]
    assert hbs and all(m.type == M.MAV_TYPE_GCS for m in hbs)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in tap.sent} == {(255, 190)}


def test_setpoints_are_velocity_only_local_ned_and_refreshed_inside_the_guided_timeout():
    host, [(gcs, tap)] = _rig()
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=10)
    v = gcs.vehicles[1]
    v.command_velocity(1.5, -0.5, host.now_us)
    host.run_for(10.0)
    sp = [m for m in tap.sent if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert all(m.type_mask == VELOCITY_ONLY_MASK == 3527 and m.coordinate_frame == M.MAV_FRAME_LOCAL_NED for m in sp)
    assert all((m.vx, m.vy, m.vz) == (1.5, -0.5, 0.0) and m.target_system == 1 for m in sp)
    gaps = np.diff([m.time_boot_ms for m in sp])
    assert len(sp) >= 19 and gaps.max() <= 520
    dyn = host.fleet.dyn
    assert abs(dyn.vn_mps[0] - 1.5) < 0.2 and abs(dyn.ve_mps[0] + 0.5) < 0.2
    assert v.counters.target_not_received == 0


def test_refusals_are_retried_with_their_reason_logged(caplog):
    caplog.set_level(logging.WARNING, logger="usv_swarm.gcs")
    host, [(gcs, tap)] = _rig([BoatConfig(position_ready_s=5.0)])
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=20)
    assert host.now_us > 5_000_000  # not before the position estimate was ready
    v = gcs.vehicles[1]
    assert v.counters.commands_refused >= 3
    # GUIDED is taken while disarmed (Mode::enter skips the position check); arming waits for it
    assert "MAV_CMD_COMPONENT_ARM_DISARM" in caplog.text and "waiting for home" in caplog.text
    arms = [m for m in tap.sent if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(arms) >= 5 and all(m.param1 == 1 for m in arms)


def test_target_not_received_texts_are_counted():
    host, [(gcs, _)] = _rig([BoatConfig(params={"GUID_TIMEOUT": 1.0})], gcs=GcsConfig(setpoint_refresh_s=2.5))
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=10)
    v = gcs.vehicles[1]
    v.command_velocity(1.0, 0.0, host.now_us)
    host.run_for(6.0)
    assert v.counters.target_not_received >= 2


def test_gcs_sysid_is_configurable():
    host, [(gcs, tap)] = _rig(gcs=GcsConfig(sysid=200, compid=191))
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=10)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in tap.sent} == {(200, 191)}


def test_the_boat_failsafe_watches_the_planner_heartbeat_as_sysid_255():
    host, [(gcs, _)] = _rig([BoatConfig(params={"FS_GCS_ENABLE": 1})])
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=10)
    host.run_for(10.0)
    assert host.boats[0].mode.value == GUIDED and host.boats[0].gcs_failsafe.bits == 0
    host.tick_hooks.clear()  # the planner stops: no more heartbeats
    host.run_for(10.0)
    assert host.boats[0].gcs_failsafe.bits != 0 and host.boats[0].mode.value != GUIDED


def test_a_silent_boat_is_not_alive_and_rejoins_when_it_heartbeats_again():
    host, links = _rig(count=2)
    g1 = links[0][0]
    assert host.run_until(lambda: 1 in g1.vehicles and g1.vehicles[1].ready, timeout_s=10)
    v = g1.vehicles[1]
    boat = host.boats[0]
    boat.silent = True  # the autopilot's radio goes quiet
    host.run_for(4.0)
    assert not v.alive(host.now_us)
    before = v.counters.commands_sent
    boat.silent = False
    host.run_for(2.0)
    assert v.alive(host.now_us) and v.counters.commands_sent > before  # streams asked for again


def _delayed_radio(host, tap):
    from bridge.linkem import EmulatedTransport, LinkEmulator, LinkModel
    from bridge.mavlink_link import FrameSplitter
    from bridge.rng import RngStreams

    return EmulatedTransport(tap, None, LinkEmulator(LinkModel(delay_s=0.2), RngStreams(1).stream("down")),
                             lambda: host.now_us, split=FrameSplitter())


@pytest.mark.parametrize("radio", [None, _delayed_radio])
def test_a_vehicle_sends_nothing_before_its_lookahead_even_when_its_heartbeats_are_lost(radio):
    """`quiet_until_us` is a promise the processes deployment runs the boats ahead on. A
    settled vehicle with no velocity to refresh has nothing to send, but once its heartbeats
    stop coming (lost on a radio) it is given up for dead, and the next heartbeat makes it
    ask for its streams at once: its promise must end where it would die. Over a delayed
    radio, a dead vehicle's promise runs to when a heartbeat can next arrive, not the next
    microsecond."""
    host, [(gcs, _tap)] = _rig(radio=radio)
    assert host.run_until(lambda: 1 in gcs.vehicles and gcs.vehicles[1].ready, timeout_s=10)
    v, boat = gcs.vehicles[1], host.boats[0]
    promise = {"until_us": 0, "sends": 0, "checked": 0}

    def audit(now_us: int) -> None:
        sends = v.counters.commands_sent + v.counters.setpoints_sent
        if now_us < promise["until_us"]:
            assert sends == promise["sends"], (now_us, promise)
            promise["checked"] += 1
        else:
            promise.update(until_us=v.quiet_until_us(now_us), sends=sends)

    host.tick_hooks.append(audit)
    host.run_for(3.0)  # settled: streams acknowledged, GUIDED, armed
    boat.silent = True
    host.run_for(4.0)
    assert not v.alive(host.now_us)
    assert v.quiet_until_us(host.now_us) == (host.now_us + 1 if radio is None else host.now_us + 200_000)
    before = v.counters.commands_sent
    boat.silent = False
    host.run_for(2.0)
    assert v.counters.commands_sent > before and promise["checked"] > 200


def test_a_dead_boats_next_heartbeat_is_looked_for_in_what_its_radio_has_in_flight(tmp_path):
    """Over an emulated radio that keeps order, a heartbeat from a boat reaches the planner
    no earlier than one already in flight from it, or than the last frame in flight (all
    later ones come after it): when a dead boat can come back. Frames of other messages or
    boats do not count; MAVLink 1 frames are read too. A plain link can bring one at once."""
    from pymavlink.dialects.v10 import ardupilotmega as M1

    from bridge.linkem import EmulatedTransport, LinkEmulator, LinkModel
    from bridge.mavlink_link import FrameSplitter
    from bridge.rng import RngStreams

    a, b = InProcessTransport.pair()
    clock = {"us": 0}
    radio = LinkEmulator(LinkModel(delay_s=0.5), RngStreams(1).stream("l"))
    gcs = GcsLink(MavlinkLink(EmulatedTransport(b, None, radio, lambda: clock["us"], split=FrameSplitter())),
                  LocalTangentPlane(0.0, 0.0, 0.0))
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_SURFACE_BOAT, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3)
    v1 = M1.MAVLink(None, srcSystem=4, srcComponent=1)
    for at_us, frame in ((0, MavlinkEncoder(2, 1).encode(hb)),
                         (100_000, MavlinkEncoder(1, 1).encode(M.MAVLink_global_position_int_message(
                             0, 0, 0, 0, 0, 0, 0, 0, 65535))),
                         (200_000, MavlinkEncoder(1, 1).encode(hb)),
                         (250_000, v1.heartbeat_encode(M1.MAV_TYPE_SURFACE_BOAT, 3, 0, 0, 0).pack(v1)),
                         (300_000, MavlinkEncoder(1, 1).encode(M.MAVLink_global_position_int_message(
                             0, 0, 0, 0, 0, 0, 0, 0, 65535)))):
        clock["us"] = at_us
        a.send(frame)
        gcs.link.poll()
    assert gcs.heartbeat_by_us(1, 300_000) == 700_000
    assert gcs.heartbeat_by_us(2, 300_000) == 500_000
    assert gcs.heartbeat_by_us(4, 300_000) == 750_000  # MAVLink 1
    assert gcs.heartbeat_by_us(3, 300_000) == 800_000  # none in flight: after the last frame
    assert gcs.heartbeat_by_us(3, 900_000) == 1_400_000  # nothing in flight: a frame sent now, delayed 0.5 s
    recorded = GcsLink(RecordingLink(gcs.link, TlogWriter(tmp_path / "boat.tlog"), lambda: 0),
                       LocalTangentPlane(0.0, 0.0, 0.0))
    assert recorded.heartbeat_by_us(1, 300_000) == 700_000  # what the run directory's links are
    plain = GcsLink(MavlinkLink(InProcessTransport.pair()[1]), LocalTangentPlane(0.0, 0.0, 0.0))
    assert plain.heartbeat_by_us(1, 300_000) is None  # heard the tick it is sent


@pytest.mark.parametrize("table", [False, True])
def test_links_stepped_together_see_what_each_sees_stepped_alone(table):
    """`step_links` reads every link first and decodes all position reports in one batch
    (placed per plane): each vehicle ends each tick as it would with its link stepped alone,
    here with the third link in a frame of its own origin; with `table`, every tick's links
    are split in one frame table, however few."""
    other = LocalTangentPlane(-35.30, 149.20)

    def rig():
        host, links = _rig([BoatConfig(north_m=10.0 * i, east_m=-5.0 * i) for i in range(3)])
        host.tick_hooks.clear()
        gcs = [g for g, _ in links]
        gcs[2].plane = other
        return host, gcs

    alone_host, alone = rig()
    together_host, together = rig()
    alone_host.tick_hooks.append(lambda now: [g.step(now) for g in alone])
    together_host.tick_hooks.append(lambda now: step_links(together, now, 0 if table else TABLE_MIN_CHUNKS))

    def state(links):
        return [(s, v.north_m, v.east_m, v.vn_mps, v.ve_mps, v.heading_rad, v.position_us, v.mode, v.armed,
                 v.last_heartbeat_us) for g in links for s, v in sorted(g.vehicles.items())]

    placed, commanded = 0, set()
    for _ in range(500):
        alone_host.step()
        together_host.step()
        assert state(together) == state(alone)
        placed += sum(v.has_position for g in together for v in g.vehicles.values())
        for r, links in enumerate((alone, together)):  # boat 1 heads north, boat 2 east, once ready
            for k, (g, (vn, ve)) in enumerate(zip(links[:2], ((1.5, 0.0), (0.0, 1.5)))):
                v = next(iter(g.vehicles.values()), None)
                if v is not None and v.ready and (r, k) not in commanded:
                    v.command_velocity(vn, ve, alone_host.now_us)
                    commanded.add((r, k))
    assert placed > 0 and len(state(together)) == 3
    north, east = together[0].vehicles[1], together[1].vehicles[2]
    assert north.vn_mps > 1.0 and abs(north.ve_mps) < 0.3 and abs(north.heading_rad) < 0.3
    assert east.ve_mps > 1.0 and abs(east.vn_mps) < 0.3 and abs(east.heading_rad - np.pi / 2) < 0.3
    far = together[2].vehicles[3]
    assert abs(far.north_m) > 1000.0  # placed in its own plane, not the fleet's


def _command_now_and_then(gcs: list[GcsLink], k: int, now_us: int) -> None:
    """At tick `k`, every 173 ticks, a velocity command to every vehicle (a different one each
    link and time): commands at odd times, off any link's own schedule."""
    if k % 173 == 50:
        for i, g in enumerate(gcs):
            for v in g.vehicles.values():
                v.command_velocity(0.5 + 0.1 * i, 0.01 * k, now_us)


class EveryTick(GcsLink):
    """A link that heartbeats and steps every vehicle at every tick, due or not: what the
    due-driven `GcsLink.tick` must be indistinguishable from."""

    def tick(self, now_us: int) -> None:
        if now_us >= self._next_heartbeat_us:
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  M.MAV_STATE_ACTIVE, 3))
            self._next_heartbeat_us = now_us + 1_000_000
        for v in self.vehicles.values():
            v.step(now_us)


def test_links_tick_only_what_is_due_and_send_what_stepping_everything_sends(monkeypatch):
    """Refused commands (a late position fix), a boat switched out of GUIDED by someone
    else, a boat gone silent and back, a planner restart and velocity commands at odd
    times: every byte the planner sends is the same as with every vehicle stepped at every
    tick (`EveryTick`), and the link really skips the ticks where nothing is due. Positions
    come at 0.5 Hz, so frames heard seldom wake a link: its own schedule must."""
    gcs_cfg = GcsConfig(command_retry_s=0.9, setpoint_refresh_s=0.27, position_rate_hz=0.5)

    def rig(link_class):
        boats = [BoatConfig(north_m=10.0 * i, position_ready_s=3.0 if i == 1 else 0.0) for i in range(3)]
        host, links = _rig(boats, gcs=gcs_cfg)
        host.tick_hooks.clear()
        rewired = []
        for g, tap in links:
            g2 = link_class(g.link, host.plane, gcs_cfg)
            rewired.append((g2, tap))
        gcs = [g for g, _ in rewired]
        host.tick_hooks.append(lambda now: step_links(gcs, now))
        other_end, station = InProcessTransport.pair()  # another ground station on boat 3
        host.attach(2, other_end, 1)
        return host, gcs, [tap for _, tap in rewired], MavlinkLink(station)

    rigs = [rig(GcsLink), rig(EveryTick)]
    stepped = []
    step = MavlinkVehicle.step
    monkeypatch.setattr(MavlinkVehicle, "step", lambda v, now: (stepped.append(v.gcs), step(v, now))[1])
    for k in range(1500):
        for host, gcs, _taps, station in rigs:
            host.step()
            now = host.now_us
            if k == 400:  # the other station switches boat 3 to HOLD
                station.send(MavlinkEncoder(250, 1).encode(M.MAVLink_command_long_message(
                    3, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0, 0, 0, 0, 0)))
            if k == 600:
                host.boats[0].silent = True
            if k == 900:
                host.boats[0].silent = False
            if k == 1100:
                gcs[1].restart()
            _command_now_and_then(gcs, k, now)
    due_driven, every = rigs[0], rigs[1]
    for tap_a, tap_b in zip(due_driven[2], every[2]):
        assert [(m.get_seq(), m.to_dict()) for m in tap_a.sent] == [(m.get_seq(), m.to_dict()) for m in tap_b.sent]
    sent = [m.get_type() for tap in due_driven[2] for m in tap.sent]
    assert {"SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT", "COMMAND_LONG"} <= set(sent)
    modes = [m for m in due_driven[2][2].sent if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE]
    assert len(modes) >= 2  # boat 3 was brought back to GUIDED after the other station's HOLD
    assert due_driven[1][1].vehicles[2].counters.commands_refused >= 3  # the late fix was retried
    steps_due = sum(1 for g in stepped if g in due_driven[1])
    steps_every = sum(1 for g in stepped if g in every[1])
    assert 0 < steps_due < steps_every / 4  # refreshes every 0.27 s, retries every 0.9 s: not every tick


class Polls(MavlinkLink):
    """A link that counts its polls (what `step_links` reads of it)."""

    def __init__(self, transport) -> None:
        super().__init__(transport)
        self.polls = 0

    def poll(self):
        self.polls += 1
        return super().poll()


def test_a_link_told_of_its_input_is_read_only_when_input_came_or_it_is_due():
    """An in-process transport tells when input arrives (`on_input`): `step_links` reads a
    link over one only on the ticks where something came or something of it is due, and
    leaves nothing unread. The boats end exactly as with links read at every tick (behind a
    `Tap`, which tells nothing), velocity commands and a planner restart included."""
    ticks = 1500

    def run(told: bool):
        host = SitlHost(FleetConfig(count=3), 1, LockstepClock(), base_port=None)
        ends, gcs = [], []
        for i in range(3):
            boat_end, gcs_end = InProcessTransport.pair()
            host.attach(i, boat_end, SERIAL0)
            ends.append(gcs_end)
            gcs.append(GcsLink(Polls(gcs_end if told else Tap(gcs_end)), host.plane))
        for k in range(ticks):
            host.step()
            now = host.now_us
            if k == 900:
                gcs[1].restart()
            _command_now_and_then(gcs, k, now)
            step_links(gcs, now)
            assert all(end.idle() for end in ends)  # what came this tick was read this tick
        d = host.fleet.dyn
        return np.stack([d.north_m, d.east_m, d.yaw_rad]), [g.link.polls for g in gcs], gcs

    told_state, told_polls, told_gcs = run(True)
    every_state, every_polls, _ = run(False)
    np.testing.assert_array_equal(told_state, every_state)
    assert all(v.ready for g in told_gcs for v in g.vehicles.values()) and all(len(g.vehicles) == 1 for g in told_gcs)
    assert every_polls == [ticks] * 3
    assert all(0 < n < ticks / 3 for n in told_polls)  # telemetry at 10 Hz, setpoints refreshed: not every tick


_byte = st.integers(0, 255)


@given(_byte, _byte, _byte, _byte, _byte, st.integers(0, 2**32 - 1),
       st.floats(width=64), st.floats(width=64))
def test_a_velocity_setpoint_frame_is_the_bytes_of_its_pymavlink_message(sysid, compid, seq, target, target_comp,
                                                                         time_boot_ms, vn, ve):
    """The planner's setpoint frame against `MavlinkEncoder.encode` of the pymavlink message
    it stands for: the same bytes, sequence numbers going on alike, and the same refusal of
    a value no float32 holds."""
    ours, theirs = MavlinkEncoder(sysid, compid), MavlinkEncoder(sysid, compid)
    ours.seq = theirs.seq = seq
    msg = M.MAVLink_set_position_target_local_ned_message(time_boot_ms, target, target_comp, M.MAV_FRAME_LOCAL_NED,
                                                          VELOCITY_ONLY_MASK, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0)
    try:
        want = theirs.encode(msg)
    except OverflowError:
        with pytest.raises(OverflowError):
            velocity_setpoint_frame(ours, time_boot_ms, target, target_comp, vn, ve)
        return
    assert velocity_setpoint_frame(ours, time_boot_ms, target, target_comp, vn, ve) == want
    assert ours.seq == theirs.seq
    mav = M.MAVLink(None)
    got = mav.parse_char(bytearray(want))
    assert got is not None and got.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and got.type_mask == VELOCITY_ONLY_MASK
