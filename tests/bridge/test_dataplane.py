"""Typed streams over both PubSub implementations: accounting, drops, membership, config."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge import payload as codec
from bridge.clock import poll_until
from bridge.config import ConfigError, from_dict
from bridge.dataplane import PLANE_REASONS, DataPlane, DataPlaneConfig, DataPlaneFactory
from bridge.pubsub import InProcessBus
from tests.pubsub_helpers import WAIT_S, collect


def _state(sysid, t=0):
    return codec.NeighbourState(sysid, t, 1.0 * sysid, 2.0, 0.5, 0.25, 0.125, 3.0, 4.0, 5.0, 2, 6.0, 7.0)


def test_states_flow_between_boats_with_counters(open_session):
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "f")
    sub = b.subscribe("state")
    pubs = [a.publisher("state", s) for s in (1, 2)]
    assert all(p.wait_matched(WAIT_S) for p in pubs)
    for t in range(5):
        for i, p in enumerate(pubs):
            p.put(_state(i + 1, t))
    got = collect(sub, 10)
    assert sorted((m.sysid, m.time_us) for m in got) == sorted((s, t) for s in (1, 2) for t in range(5))
    assert a.snapshot()["state"]["published"] == 10
    snap = b.snapshot()["state"]
    assert (snap["received"], snap["lost"], snap["decode_errors"], snap["late"]) == (10, 0, 0, 0)


def test_loss_is_estimated_from_sequence_gaps_and_late_arrivals_counted(open_session):
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "f")
    sub = b.subscribe("state", 4)
    raw = a.pubsub.publisher("usv/f/4/state")
    assert raw.wait_matched(WAIT_S)
    for seq in (0, 1, 4, 5, 9, 3):
        raw.put(codec.encode(_state(4), seq))
    assert len(collect(sub, 6)) == 6
    snap = b.snapshot()["state"]
    assert snap["received"] == 6
    assert snap["lost"] == 10 - 6  # seqs 2, 6, 7, 8 never came; 3 came late
    assert snap["late"] == 1


def test_garbage_wrong_type_and_spoofed_sysid_are_counted_and_dropped(open_session):
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "f")
    sub = b.subscribe("state")
    raw = a.pubsub.publisher("usv/f/5/state")
    assert raw.wait_matched(WAIT_S)
    truth = codec.TruthBatch(0, np.zeros(1, np.uint16), np.zeros((1, 2)), np.zeros((1, 2)))
    raw.put(b"\x01garbage")
    raw.put(codec.encode(truth, 0))
    raw.put(codec.encode(_state(6), 0))  # claims to be boat 6 on boat 5's key
    raw.put(codec.encode(_state(5), 0))
    got = collect(sub, 1)
    assert got == [_state(5)]
    snap = b.snapshot()["state"]
    assert snap["decode_errors"] == 3 and snap["received"] == 1
    assert snap["rejected"] == {"truncated": 1, "wrong_type": 1, "key_mismatch": 1}


@pytest.mark.parametrize("key", ["usv/f/abc/state", "usv/f/05/state", "usv/f/0/state", "usv/f/5/tracks"])
def test_a_key_that_is_not_the_payloads_own_is_rejected(open_session, key):
    """`usv/f/abc/state` slipped past the sysid check before; so would a zero-padded or
    zero sysid, or a state payload on another stream's key."""
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "f")
    sub = b.subscribe("state") if key.endswith("state") else b.subscribe("tracks")
    raw, good = a.pubsub.publisher(key), a.pubsub.publisher("usv/f/5/state" if key.endswith("state") else "usv/f/5/tracks")
    assert raw.wait_matched(WAIT_S) and good.wait_matched(WAIT_S)
    raw.put(codec.encode(_state(5), 0))
    tracks = codec.TrackBatch(5, 0, np.zeros(0, np.uint32), np.zeros((0, 4)), np.zeros((0, 4, 4)))
    good.put(codec.encode(_state(5) if key.endswith("state") else tracks, 1))  # the real one, after it
    assert len(collect(sub, 1)) == 1
    snap = b.snapshot()[sub.stream]
    assert snap["received"] == 1 and sum(snap["rejected"].values()) == 1
    assert snap["rejected"] == ({"wrong_type": 1} if key.endswith("tracks") else {"key_mismatch": 1})


def test_a_forged_sequence_jump_is_a_restart_not_four_billion_losses(open_session):
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "f")
    sub = b.subscribe("state", 4)
    raw = a.pubsub.publisher("usv/f/4/state")
    assert raw.wait_matched(WAIT_S)
    for seq in (0, 1, 2, 2**32 - 1, 3, 4, 6):  # a forgery in the middle; 5 is really lost
        raw.put(codec.encode(_state(4), seq))
    assert len(collect(sub, 7)) == 7
    snap = b.snapshot()["state"]
    assert snap["lost"] == 1 and snap["restarts"] == 2 and snap["late"] == 0


def test_a_publisher_restarting_from_zero_is_counted_as_a_restart(open_session):
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "f")
    sub = b.subscribe("state", 4)
    raw = a.pubsub.publisher("usv/f/4/state")
    assert raw.wait_matched(WAIT_S)
    for seq in (100_000, 100_001, 100_003, 0, 1):
        raw.put(codec.encode(_state(4), seq))
    assert len(collect(sub, 5)) == 5
    snap = b.snapshot()["state"]
    assert (snap["lost"], snap["restarts"], snap["late"]) == (1, 1, 0)


def test_payloads_outside_the_configured_limits_are_rejected_by_reason():
    bus_cfg = from_dict(DataPlaneConfig, {"limits": {"position_m": 1000.0, "speed_mps": 10.0}})
    factory = DataPlaneFactory(bus_cfg)
    a, b = factory.open(), factory.open()
    sub = b.subscribe("state")
    pub = a.pubsub.publisher("usv/fleet/1/state")
    far = codec.NeighbourState(1, 0, 2000.0, 0.0, 0.0, 0.0, 0.0)
    fast = codec.NeighbourState(1, 0, 0.0, 0.0, 20.0, 0.0, 0.0)
    nan = codec.NeighbourState(1, 0, float("nan"), 0.0, 0.0, 0.0, 0.0)
    for seq, msg in enumerate((far, fast, nan, _state(1))):
        pub.put(codec.encode(msg, seq))
    assert sub.poll() == [_state(1)]
    assert b.snapshot()["state"]["rejected"] == {"out_of_bounds": 2, "not_finite": 1}
    factory.close()


@settings(max_examples=200, deadline=None)
@given(samples=st.lists(st.tuples(st.sampled_from(["usv/f/1/state", "usv/f/2/state", "usv/f/x/state",
                                                   "usv/f/1/tracks", "usv/f/sim/truth"]),
                                  st.one_of(st.binary(max_size=120),
                                            st.builds(lambda s, t, n, seq: codec.encode(_state(s, t), seq)[:n],
                                                      st.integers(1, 3), st.integers(-5, 5), st.integers(0, 100),
                                                      st.integers(0, 2**32 - 1)))),
                        max_size=40))
def test_every_garbage_sample_is_either_handed_out_or_counted_as_rejected(samples):
    bus = InProcessBus()
    a, b = DataPlane(bus.session(), "f"), DataPlane(bus.session(), "f")
    subs = {s: b.subscribe(s) for s in ("state", "tracks", "truth")}
    pubs = {}
    for key, data in samples:
        pubs.setdefault(key, a.pubsub.publisher(key)).put(data)
    got = {s: sub.poll() for s, sub in subs.items()}
    snap = b.snapshot()
    for stream in subs:
        heard = sum(1 for key, _ in samples if key.endswith("/" + stream))
        assert snap[stream]["received"] + sum(snap[stream]["rejected"].values()) == heard
        assert snap[stream]["rejected"].keys() <= set(codec.REASONS) | set(PLANE_REASONS)
        assert all(abs(m.north_m) <= 1e6 for m in got["state"])


def test_a_stream_refuses_the_wrong_message_type(open_session):
    a = DataPlane(open_session(), "f")
    with pytest.raises(TypeError, match="state stream carries NeighbourState"):
        a.publisher("state", 1).put(codec.TruthBatch(0, np.zeros(0, np.uint16), np.zeros((0, 2)), np.zeros((0, 2))))


def _members_until(members, want: set[int]) -> set[int]:
    deadline = time.monotonic() + WAIT_S
    while members.alive != want and time.monotonic() < deadline:
        members.wait(deadline - time.monotonic())
        members.poll()
    return members.alive


def test_membership_sees_boats_join_and_their_sessions_die(open_session):
    watcher = DataPlane(open_session(), "f")
    members = watcher.membership()
    boats = [DataPlane(open_session(), "f") for _ in range(3)]
    for i, boat in enumerate(boats):
        boat.announce(i + 1)
    assert _members_until(members, {1, 2, 3}) == {1, 2, 3}
    boats[1].close()
    assert _members_until(members, {1, 3}) == {1, 3}
    late = watcher.membership()
    assert _members_until(late, {1, 3}) == {1, 3}


def test_other_fleets_are_not_heard(open_session):
    a, b = DataPlane(open_session(), "f"), DataPlane(open_session(), "g")
    sub = b.subscribe("state")
    a.publisher("state", 1).put(_state(1))
    probe = b.publisher("state", 2)
    assert probe.wait_matched(WAIT_S)
    probe.put(_state(2))
    assert [m.sysid for m in collect(sub, 1)] == [2]
    assert sub.poll() == []


def test_the_boats_planes_of_a_factory_share_one_zenoh_subscription_a_key_and_count_alike():
    """Every boat's planner of a process hears every neighbour: their planes (and the
    station's) read through one subscription per key expression, each plane still its own
    subscriber with its own counts; the simulation's planes, which may read more, do not.
    A plane that closes leaves the others hearing; a key all of them left is subscribed anew."""
    from bridge.zenoh_security import SIM, STATION, boat_identity

    cfg = from_dict(DataPlaneConfig, {"transport": "zenoh", "fleet": "f"}, source="t")
    factory = DataPlaneFactory(cfg)
    try:
        planes = [factory.open(identity=boat_identity(s)) for s in (1, 2, 3)] + [factory.open(identity=STATION)]
        sim = factory.open(identity=SIM)
        tracks = [p.raw_subscription("usv/f/*/tracks") for p in planes]
        assert len({id(t.fan) for t in tracks}) == 1  # one subscription for the four planes
        assert not hasattr(sim.raw_subscription("usv/f/*/tracks"), "fan")
        subs = [p.subscribe("state") for p in (*planes, sim)]
        pubs = [planes[s - 1].publisher("state", s) for s in (1, 2, 3)]

        heard = [False] * len(subs)

        def heard_by_all() -> bool:  # warm-ups (stamped 1 us) until the router knows every subscription
            pubs[2].put(_state(3, t=1))
            for k, sub in enumerate(subs):
                heard[k] = heard[k] or any(m.time_us == 1 for m in sub.poll())
            return all(heard)
        assert poll_until(heard_by_all, WAIT_S)
        for pub, s in zip(pubs, (1, 2, 3)):
            pub.put(_state(s))
        planes[0].pubsub.publisher("usv/f/1/state").put(codec.encode(_state(2), 0))  # sysid 2 on boat 1's key

        def sysids(sub, n: int) -> list[int]:  # (three sessions: arrival order between them is the router's)
            got: list[int] = []
            poll_until(lambda: got.extend(m.sysid for m in sub.poll() if m.time_us == 0) or len(got) >= n, WAIT_S)
            return sorted(got)
        for sub in subs:
            assert sysids(sub, 3) == [1, 2, 3]

        def forgery_rejected_by_each() -> bool:
            for sub in subs:
                sub.poll()
            return all(p.counters["state"].rejected.get("key_mismatch") == 1 for p in (*planes, sim))
        assert poll_until(forgery_rejected_by_each, WAIT_S)
        planes[0].close()  # the first to subscribe: the others still hear
        pubs[1].put(_state(2))
        assert sysids(subs[1], 1) == [2] and sysids(subs[3], 1) == [2]
        for t in tracks[1:]:
            t.close()
        again = planes[1].raw_subscription("usv/f/*/tracks")
        assert again.fan is not tracks[0].fan and not again.fan.closed
    finally:
        factory.close()


def test_factory_starts_an_embedded_router_and_connects_participants():
    cfg = from_dict(DataPlaneConfig, {"transport": "zenoh", "fleet": "f"}, source="t")
    factory = DataPlaneFactory(cfg)
    try:
        a, b = factory.open(), factory.open()
        assert factory.router_endpoint.startswith("tcp/127.0.0.1:")
        sub = b.subscribe("detections")
        pub = a.publisher("detections", 9)
        assert pub.wait_matched(WAIT_S)
        batch = codec.DetectionBatch(9, 5, 1.0, 2.0, codec.MeasurementModel.RANGE_BEARING,
                                     np.array([[10.0, 0.5]]), np.diag([1.0, 0.01])[None])
        pub.put(batch)
        assert collect(sub, 1) == [batch]
        a.close()
        b.close()
    finally:
        factory.close()


@pytest.mark.parametrize("data, where", [
    ({"transport": "mqtt"}, "dataplane.transport"),
    ({"fleet": "a/b"}, "fleet name"),
    ({"zenoh": {"connect": ["127.0.0.1:7447"]}}, "tcp/127.0.0.1:7447"),
    ({"zenoh": {"mode": "router"}}, "dataplane.zenoh.mode"),
])
def test_bad_dataplane_config_names_the_field(data, where):
    with pytest.raises(ConfigError, match=where.replace(".", r"\.")):
        from_dict(DataPlaneConfig, data, source="s.yaml", path="dataplane")


def test_peers_reach_each_other_without_a_router():
    import socket

    from bridge.zenoh_pubsub import ZenohPubSub

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    a = DataPlane(ZenohPubSub([], mode="peer", listen=[f"tcp/127.0.0.1:{port}"]), "p")
    b = DataPlane(ZenohPubSub([f"tcp/127.0.0.1:{port}"], mode="peer"), "p")
    try:
        sub = a.subscribe("state")
        pub = b.publisher("state", 3)
        assert pub.wait_matched(WAIT_S)
        pub.put(_state(3))
        assert collect(sub, 1) == [_state(3)]
    finally:
        a.close()
        b.close()


def test_planes_of_one_factory_decode_a_fanned_out_sample_once_and_share_it_read_only(monkeypatch):
    """Receivers in one process share one decode of each payload; its arrays are read-only,
    and a payload that fails is rejected (and counted) by every receiver."""
    factory = DataPlaneFactory(DataPlaneConfig())
    try:
        sender = factory.open()
        receivers = [factory.open() for _ in range(3)]
        subs = [r.subscribe("tracks") for r in receivers]
        decodes = []
        real = codec.decode
        monkeypatch.setattr(codec, "decode", lambda data, limits: decodes.append(data) or real(data, limits))
        batch = codec.TrackBatch(4, 10, np.arange(2, dtype=np.uint32), np.ones((2, 4)), np.tile(np.eye(4), (2, 1, 1)))
        sender.publisher("tracks", 4).put(batch)
        got = [collect(s, 1)[0] for s in subs]
        assert len(decodes) == 1 and all(g is got[0] for g in got)
        assert np.array_equal(got[0].x, batch.x) and not got[0].x.flags.writeable
        with pytest.raises(ValueError):
            got[0].cov[0, 0, 0] = 5.0
        sender.pubsub.publisher("usv/fleet/4/tracks").put(b"\x01garbage")
        for r, s in zip(receivers, subs):
            s.poll()
            assert r.snapshot()["tracks"]["decode_errors"] == 1
    finally:
        factory.close()


def test_a_flood_past_its_admission_is_held_only_up_to_a_bound_and_then_counted():
    """Samples on a boat's key beyond what its publisher announced wait for admission, but
    a flood of them (a forger on the key space) is held only up to `MAX_WAITING`: the rest
    are taken, and rejected or counted as any sample, so memory stays bounded."""
    from bridge.dataplane import MAX_WAITING

    bus = InProcessBus()
    rx, tx = DataPlane(bus.session(), "f"), DataPlane(bus.session(), "f")
    sub = rx.subscribe("state")
    sub.admit_until({3: 1})
    pub = tx.publisher("state", 3)
    for t in range(MAX_WAITING + 50):
        pub.put(_state(3, t))
    got = sub.poll()
    assert [m.time_us for m in got] == list(range(51))  # the admitted one, then the oldest 50, in order
    assert sub.arrived_from[3] == MAX_WAITING + 50
    assert sub.poll() == []  # the rest still wait
    sub.admit_until({3: 51 + MAX_WAITING})
    assert [m.time_us for m in sub.poll()] == list(range(51, MAX_WAITING + 50))


def test_prefetched_and_held_back_samples_are_handed_out_by_later_polls():
    """What a poll hands out does not depend on whether the queue had anything new: samples
    prefetched, or held back by `before_us`, come out of later polls of an empty queue."""
    bus = InProcessBus()
    rx, tx = DataPlane(bus.session(), "f"), DataPlane(bus.session(), "f")
    sub = rx.subscribe("state")
    pub = tx.publisher("state", 3)
    assert sub.poll() == []
    pub.put(_state(3, 10))
    sub.prefetch()
    assert [m.time_us for m in sub.poll()] == [10]  # the queue is empty by now
    pub.put(_state(3, 20))
    pub.put(_state(3, 30))
    assert [m.time_us for m in sub.poll(before_us=25)] == [20]
    assert [m.time_us for m in sub.poll(before_us=35)] == [30]  # held back, the queue empty
    assert sub.poll() == [] and rx.snapshot()["state"]["received"] == 3
