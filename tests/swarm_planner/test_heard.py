"""`Heard`: the latest message per neighbour, forgotten a timeout after it was heard."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_planner.heard import Heard

events = st.lists(st.tuples(st.integers(1, 6), st.integers(0, 400_000)), max_size=60)


@settings(max_examples=300, deadline=None)
@given(events, st.integers(1, 300_000))
def test_forgetting_keeps_exactly_what_a_rebuild_every_tick_keeps(steps, timeout_us):
    """Heard at rising times, asked to forget every step: the same entries, in the same
    order, as rebuilding the dict of the fresh ones each time (what it replaces)."""
    heard: Heard[str] = Heard(timeout_us)
    naive: dict[int, tuple[str, int]] = {}
    now = 0
    for sysid, gap_us in steps:
        now += gap_us
        heard.hear(sysid, f"m{now}", now)
        naive[sysid] = (f"m{now}", now)
        heard.forget_old(now + gap_us // 2)
        naive = {k: v for k, v in naive.items() if now + gap_us // 2 - v[1] <= timeout_us}
        assert list(heard.items()) == list(naive.items())


def test_a_neighbour_is_forgotten_only_past_the_timeout():
    heard: Heard[str] = Heard(1_000)
    heard.hear(3, "a", 0)
    heard.hear(5, "b", 600)
    heard.forget_old(1_000)
    assert list(heard) == [3, 5]  # exactly at the timeout: kept
    heard.forget_old(1_001)
    assert list(heard) == [5]
    heard.hear(3, "c", 1_200)
    heard.forget_old(1_601)
    assert list(heard) == [3] and heard[3] == ("c", 1_200)
