"""The set-up heap frozen for a loop: frozen inside, thawed after, garbage still collected."""

from __future__ import annotations

import gc
import weakref

import pytest

from bridge.heap import frozen_heap


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref:
    """A reference cycle nobody holds (only the cyclic collector can free it)."""
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


def test_what_exists_is_frozen_for_the_body_and_thawed_after():
    kept = [_Node() for _ in range(100)]
    assert gc.get_freeze_count() == 0
    with frozen_heap():
        assert gc.get_freeze_count() >= len(kept)
    assert gc.get_freeze_count() == 0


def test_garbage_from_before_is_collected_not_frozen_and_new_cycles_still_go():
    before = _cycle()
    with frozen_heap():
        assert before() is None  # collected at entry: frozen garbage would stay until the thaw
        during = _cycle()
        gc.collect()
        assert during() is None  # what the loop allocates is collected as usual


def test_nested_loops_thaw_only_at_the_outermost_end_and_an_error_thaws_too():
    with pytest.raises(RuntimeError), frozen_heap():
        inner = [_Node() for _ in range(100)]
        outer_frozen = gc.get_freeze_count()
        with frozen_heap():
            assert gc.get_freeze_count() > outer_frozen  # what the inner loop's set-up built is frozen too
        assert gc.get_freeze_count() > 0  # the inner loop's end leaves the outer's heap frozen
        del inner
        raise RuntimeError("the loop failed")
    assert gc.get_freeze_count() == 0
    with frozen_heap():  # the failed loop left nothing behind: the next one freezes and thaws
        assert gc.get_freeze_count() > 0
    assert gc.get_freeze_count() == 0
