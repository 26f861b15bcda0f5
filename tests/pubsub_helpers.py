"""Waiting for asynchronous data-plane deliveries, with a wall-clock deadline."""

from __future__ import annotations

import time

WAIT_S = 5.0


def collect(sub, count: int, timeout_s: float = WAIT_S) -> list:
    """Poll `sub` until `count` items arrived or `timeout_s` of wall time passed."""
    got = list(sub.poll())
    deadline = time.monotonic() + timeout_s
    while len(got) < count:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        sub.wait(remaining)
        got.extend(sub.poll())
    return got
