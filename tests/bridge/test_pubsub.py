"""One conformance suite for the in-process bus and real Zenoh sessions via a router."""

from __future__ import annotations

import pytest

from bridge.pubsub import FanOut, InProcessBus, LivelinessEvent, QoS, Sample
from tests.pubsub_helpers import WAIT_S, collect


def test_wildcards_select_the_keys_zenoh_would(open_session):
    a, b = open_session(), open_session()
    one = b.subscribe("usv/f/*/state")
    deep = b.subscribe("usv/**")
    det = b.subscribe("usv/f/2/detections")
    pubs = {k: a.publisher(k) for k in ("usv/f/1/state", "usv/f/2/detections", "usv/g/sim/truth", "other/x")}
    for p in pubs.values():
        assert p.wait_matched(WAIT_S) or p is pubs["other/x"]
    for key, p in pubs.items():
        p.put(key.encode())
    got_deep = collect(deep, 3)
    assert sorted(s.key for s in got_deep) == ["usv/f/1/state", "usv/f/2/detections", "usv/g/sim/truth"]
    assert collect(one, 1) == [Sample("usv/f/1/state", b"usv/f/1/state")]
    assert collect(det, 1) == [Sample("usv/f/2/detections", b"usv/f/2/detections")]
    assert one.poll() == [] and deep.poll() == []


def test_a_session_receives_its_own_publications_in_order(open_session):
    a = open_session()
    sub = a.subscribe("usv/f/3/state")
    pub = a.publisher("usv/f/3/state", QoS(congestion="block"))
    assert pub.wait_matched(WAIT_S)
    for i in range(50):
        pub.put(bytes([i]))
    got = collect(sub, 50)
    assert [s.payload for s in got] == [bytes([i]) for i in range(50)]


def test_unmatched_publisher_reports_no_subscriber(open_session):
    a = open_session()
    assert not a.publisher("usv/nobody/1/state").wait_matched(0.2)


def test_closed_subscription_receives_nothing(open_session):
    a, b = open_session(), open_session()
    sub = b.subscribe("usv/f/*/state")
    keep = b.subscribe("usv/f/1/state")
    pub = a.publisher("usv/f/1/state", QoS(congestion="block"))
    assert pub.wait_matched(WAIT_S)
    sub.close()
    pub.put(b"x")
    assert collect(keep, 1) == [Sample("usv/f/1/state", b"x")]
    assert sub.poll() == []


def test_liveliness_reports_existing_new_and_closed_sessions(open_session):
    a, b, watcher = open_session(), open_session(), open_session()
    a.declare_token("usv/f/1/alive")
    live = watcher.subscribe_liveliness("usv/f/*/alive")
    assert collect(live, 1) == [LivelinessEvent("usv/f/1/alive", True)]
    b.declare_token("usv/f/2/alive")
    assert collect(live, 1) == [LivelinessEvent("usv/f/2/alive", True)]
    a.close()
    assert collect(live, 1) == [LivelinessEvent("usv/f/1/alive", False)]
    token = b.declare_token("usv/f/7/alive")
    assert collect(live, 1) == [LivelinessEvent("usv/f/7/alive", True)]
    token.undeclare()
    assert collect(live, 1) == [LivelinessEvent("usv/f/7/alive", False)]


@pytest.mark.parametrize("bad", ["usv//x", "usv/a*/x", "/usv", "usv/x/"])
def test_invalid_key_expressions_are_refused(open_session, bad):
    a = open_session()
    with pytest.raises(ValueError, match="invalid key expression"):
        a.subscribe(bad)
    with pytest.raises(ValueError, match="invalid key expression"):
        a.publisher(bad)


def test_a_waiting_subscription_wakes_on_a_push_from_another_thread_and_sleeps_when_drained():
    """`wait` (what lock-step waits on a Zenoh subscription use) returns at once when items
    are there, wakes within milliseconds when another thread pushes one, whether the push
    lands before or during the wait, and times out once a poll has drained the queue; a
    push with nobody waiting leaves the wake-up event alone."""
    import threading
    import time

    from bridge.pubsub import PulledQueue

    q = PulledQueue()
    q.push("a")
    assert not q._ready.is_set()  # nobody waits: no lock taken
    assert q.wait(5.0) and q.poll() == ["a"]
    t0 = time.monotonic()
    assert not q.wait(0.2) and time.monotonic() - t0 >= 0.19  # drained: it sleeps its time
    for delay_s in (0.0, 0.001, 0.05):  # pushes racing the wait's set-up, and one it sleeps through
        timer = threading.Timer(delay_s, q.push, args=("b",))
        t0 = time.monotonic()
        timer.start()
        assert q.wait(5.0)
        assert time.monotonic() - t0 < 2.0
        timer.join()
        assert q.poll() == ["b"]


def test_a_woken_subscription_keeps_order_wakes_its_waiter_and_stops_with_close(open_session):
    """`subscribe(..., woken=True)` (what a lock-step clock waits on): samples in order, a
    `wait` that wakes when one comes from another session while it waits and times out
    once drained, and, over Zenoh, a handing-over thread that ends with `close`, after
    which nothing more is delivered."""
    import threading

    a, b = open_session(), open_session()
    before = {t for t in threading.enumerate() if t.name.startswith("zenoh-woken")}
    sub = b.subscribe("usv/f/clock/go", woken=True)
    pub = a.publisher("usv/f/clock/go", QoS(congestion="block"))
    assert pub.wait_matched(WAIT_S)
    for i in range(50):
        pub.put(bytes([i]))
    assert [s.payload for s in collect(sub, 50)] == [bytes([i]) for i in range(50)]
    assert not sub.wait(0.05)
    timer = threading.Timer(0.05, pub.put, args=(b"late",))
    timer.start()
    assert sub.wait(WAIT_S)
    timer.join()
    assert sub.poll() == [Sample("usv/f/clock/go", b"late")]
    pumps = {t for t in threading.enumerate() if t.name.startswith("zenoh-woken")} - before
    assert len(pumps) == (0 if open_session.kind == "inprocess" else 1)
    sub.close()
    for t in pumps:
        t.join(WAIT_S)
        assert not t.is_alive()
    pub.put(b"after close")
    assert not sub.wait(0.05) and sub.poll() == []


_EXIT_WHILE_WOKEN = """
import sys, threading
from bridge.zenoh_pubsub import ZenohPubSub
ps = ZenohPubSub([], mode="peer")  # no endpoints: a session alone, its own puts come back
subs = [ps.subscribe("usv/f/clock/go", woken=True) for _ in range(4)]
pub = ps.publisher("usv/f/clock/go")
for i in range(200):
    pub.put(bytes([i % 256]))
assert subs[0].wait(5.0)
if sys.argv[1] == "close":
    ps.close()
"""


@pytest.mark.parametrize("how", ["close", "exit"])
def test_a_process_with_woken_subscriptions_exits_cleanly_closed_or_not(how):
    """A woken subscription's thread must have left Zenoh before the interpreter finalises:
    one still in Zenoh's call then is stopped by unwinding through it, which aborts the
    process (a run stopped by SIGTERM ended with SIGABRT instead of its exit status). Both
    a closed session and one left open at exit end with status 0, several times over."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for _ in range(3):
        done = subprocess.run([sys.executable, "-c", _EXIT_WHILE_WOKEN, how], cwd=root, capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0, done.stderr


def test_a_fan_out_gives_each_consumer_every_sample_after_it_joined_in_order(open_session):
    """One subscription read by many consumers of a process: each gets every sample that
    came after it joined, once and in order, whichever consumer polls; the subscription
    closes with its last consumer."""
    a, b = open_session(), open_session()
    raw = b.subscribe("usv/f/*/state")
    fan = FanOut(raw, capacity=1000)
    first = fan.consumer()
    pub = a.publisher("usv/f/1/state", QoS(congestion="block"))
    assert pub.wait_matched(WAIT_S)
    pub.put(b"early")
    assert fan.wait(WAIT_S)  # it has come, not yet drained: the next consumer is too late for it
    second = fan.consumer()
    for i in range(20):
        pub.put(bytes([i]))
    got_second = collect(second, 20)
    assert [s.payload for s in got_second] == [bytes([i]) for i in range(20)]
    assert [s.payload for s in collect(first, 21)] == [b"early"] + [bytes([i]) for i in range(20)]
    assert first.poll() == [] and second.poll() == []
    second.close()
    assert not raw.closed
    pub.put(b"late")
    assert [s.payload for s in collect(first, 1)] == [b"late"] and second.poll() == []
    first.close()
    assert raw.closed


def test_a_fan_out_consumer_that_does_not_poll_keeps_only_the_newest_samples():
    bus = InProcessBus()
    a, b = bus.session(), bus.session()
    fan = FanOut(b.subscribe("usv/f/*/state"), capacity=5)
    busy, idle = fan.consumer(), fan.consumer()
    pub = a.publisher("usv/f/1/state")
    for i in range(12):
        pub.put(bytes([i]))
        assert [s.payload for s in busy.poll()] == [bytes([i])]  # a busy consumer loses nothing
    assert [s.payload for s in idle.poll()] == [bytes([i]) for i in range(7, 12)]  # as a ring drops them
