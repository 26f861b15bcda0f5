import threading

import numpy as np
import pytest

from bridge.clock import CpuStopwatch, LockstepClock, Stopwatch, WallClock
from bridge.rng import RngStreams


def test_lockstep_clock_moves_only_when_advanced():
    c = LockstepClock()
    assert c.now_us() == 0
    assert c.advance_us(20_000) == 20_000
    assert c.now_us() == 20_000
    with pytest.raises(ValueError):
        c.advance_us(-1)


def test_wall_clock_scales_by_speedup():
    t = [100.0]
    c = WallClock(speedup=10.0, monotonic_s=lambda: t[0])
    t[0] = 100.5
    assert c.now_us() == 5_000_000
    assert c.wall_seconds_until(6_000_000) == pytest.approx(0.1)
    with pytest.raises(ValueError):
        WallClock(speedup=0)


def test_streams_are_reproducible_and_independent_by_name():
    a, b = RngStreams(7), RngStreams(7)
    x = a.stream("boat/1/gps").normal(size=5)
    assert np.array_equal(x, b.stream("boat/1/gps").normal(size=5))
    assert not np.array_equal(x, a.stream("boat/2/gps").normal(size=5))
    assert not np.array_equal(x, RngStreams(8).stream("boat/1/gps").normal(size=5))


def test_adding_streams_leaves_others_unchanged():
    r = RngStreams(3)
    before = r.stream("boat/0/gps").random(3)
    for i in range(1, 50):
        r.stream(f"boat/{i}/gps").random(100)
    assert np.array_equal(before, RngStreams(3).stream("boat/0/gps").random(3))


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1"])
def test_bad_seed_is_rejected(bad):
    with pytest.raises(ValueError, match="seed"):
        RngStreams(bad)


def test_poll_until_with_a_wake_blocks_on_it_instead_of_sleeping(monkeypatch):
    """A wait given `wake` blocks in it between polls (bounded so `between` still runs) and
    never sleeps; one without sleeps `IDLE_SLEEP_S`; a deadline already passed ends it."""
    import bridge.clock as clock

    naps: list[float] = []
    monkeypatch.setattr(clock.time, "sleep", naps.append)
    woken: list[float] = []
    checks: list[int] = []
    polls = iter([False, False, False, True])
    assert clock.poll_until(lambda: next(polls), 60.0, lambda: checks.append(1), wake=woken.append)
    assert woken == [clock.WOKEN_CHECK_S] * 3 and len(checks) == 3 and naps == []
    polls = iter([False, True])
    assert clock.poll_until(lambda: next(polls), 60.0)
    assert naps == [clock.IDLE_SLEEP_S]
    assert not clock.poll_until(lambda: False, -1.0, wake=woken.append)
    assert len(woken) == 3


def test_a_cpu_stopwatch_counts_work_and_not_waits():
    """What a run reports as its CPU (summary.json wall.cpu_s): the process's work, where a
    blocked wait costs wall time only."""
    cpu = CpuStopwatch()
    n = 0
    while cpu.elapsed_s < 0.05:  # work
        n += 1
    assert n > 0
    worked, wall = cpu.elapsed_s, Stopwatch()
    threading.Event().wait(0.2)  # blocked: the wall clock moves, the CPU clock barely
    waited_s = wall.elapsed_s
    assert waited_s >= 0.2 and cpu.elapsed_s - worked < 0.5 * waited_s
