"""Simulation clocks. Every time-dependent object takes one of these instead of reading time.

Sim time is an integer count of microseconds since the simulation started, as in ArduPilot's
SITL (`time_now_us`), so lock-step runs are exact and reproducible. Only `WallClock` reads
the host's monotonic clock to drive sim time; `Stopwatch` and `poll_until` read it to report
and to wait for other processes, never to drive sim time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

US_PER_S = 1_000_000


class Clock(Protocol):
    """Source of simulated time in integer microseconds."""

    def now_us(self) -> int:
        """Current sim time, microseconds since start (>= 0, never decreasing)."""
        ...


class LockstepClock:
    """Sim time that moves only when the scheduler advances it: deterministic runs."""

    def __init__(self, start_us: int = 0) -> None:
        if start_us < 0:
            raise ValueError(f"LockstepClock: start_us must be >= 0, got {start_us}")
        self._now_us = start_us

    def now_us(self) -> int:
        return self._now_us

    def advance_us(self, delta_us: int) -> int:
        """Move sim time forward by `delta_us` (>= 0) and return the new time."""
        if delta_us < 0:
            raise ValueError(f"LockstepClock: cannot go back in time by {delta_us} us")
        self._now_us += delta_us
        return self._now_us


class WallClock:
    """Sim time paced to the host's monotonic clock times a speedup factor.

    `now_us()` = (monotonic - start) * speedup. With speedup 1 this is real time, as with
    ArduPilot SITL's `-S 1`.
    """

    def __init__(self, speedup: float = 1.0, monotonic_s=time.monotonic) -> None:
        if not speedup > 0:
            raise ValueError(f"WallClock: speedup must be > 0, got {speedup}")
        self.speedup = speedup
        self._monotonic_s = monotonic_s
        self._start_s = monotonic_s()
        #: Unix time at sim time 0, for SYSTEM_TIME and signing timestamps.
        self.unix_start_s = time.time()

    def now_us(self) -> int:
        return int((self._monotonic_s() - self._start_s) * self.speedup * US_PER_S)

    def wall_seconds_until(self, sim_us: int) -> float:
        """Wall-clock seconds until sim time reaches `sim_us` (<= 0 if already past)."""
        return (sim_us - self.now_us()) / (self.speedup * US_PER_S)

    def sleep_until(self, sim_us: int, should_stop: Callable[[], bool] | None = None,
                    nap_s: float = 0.05) -> bool:
        """Sleep until sim time reaches `sim_us`: the one pacing loop of every real-time
        participant (SITL host, paced missions, real boats). Naps at most `nap_s` so that
        `should_stop()` is checked that often; returns False if it stopped the wait."""
        while (wait_s := self.wall_seconds_until(sim_us)) > 0:
            if should_stop is not None and should_stop():
                return False
            time.sleep(min(wait_s, nap_s))
        return True


class Stopwatch:
    """Wall time elapsed since creation, for reporting how fast a run went (never to drive
    sim time)."""

    def __init__(self) -> None:
        self._start = time.monotonic()

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self._start


class CpuStopwatch:
    """CPU seconds (user and system) of every thread of this process since creation, for
    reporting what a run cost: where processes share cores, what their wall time cannot
    show (how much work the run took in all). It drifts with this VM's speed as wall time
    does. Apart from `Stopwatch`, which waits start by the thousand: reading the process's
    CPU clock is a system call."""

    def __init__(self) -> None:
        self._start = time.process_time()

    @property
    def elapsed_s(self) -> float:
        return time.process_time() - self._start


#: A wait not met at once polls again after sleeps of this long. On a 2-core machine shared by
#: a coordinator and planner processes, polling takes CPU from the process waited for: 20
#: quick polls then 0.5 ms sleeps cost a per-boat processes run 10-15 % more CPU than this,
#: and lost wall time.
IDLE_SLEEP_S = 0.001


#: With a `wake` to block on, `poll_until` polls again at least this often (for `between`).
WOKEN_CHECK_S = 0.05


def poll_until(cond: Callable[[], bool], timeout_s: float, between: Callable[[], None] = lambda: None,
               wake: Callable[[float], object] | None = None) -> bool:
    """Poll `cond()` until it holds (True) or `timeout_s` of wall time has passed (False),
    sleeping `IDLE_SLEEP_S` between polls, so a waiting process leaves the CPU to the one it
    waits for. `between()` runs after each failed poll (it may raise). `wake(s)`, if given,
    blocks up to s seconds until what `cond` waits for may have come (a message queued):
    the poll then follows its arrival at once instead of a sleep later, and between
    arrivals takes no CPU."""
    watch = Stopwatch()
    while not cond():
        between()
        if watch.elapsed_s > timeout_s:
            return False
        if wake is None:
            time.sleep(IDLE_SLEEP_S)
        else:
            wake(WOKEN_CHECK_S)
    return True
