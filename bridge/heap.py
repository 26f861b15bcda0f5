"""The heap built at set-up, kept out of Python's cyclic collector for the run.

A fleet of thousands of boats is millions of long-lived objects (boats, links, parsers,
telemetry rows). Python's collector walks every one of them at each full collection, a few
times a minute, so a tick that triggers one takes many times its usual cost: at 10,000 boats
the collector was a third of the fleet benchmark's time. What exists when the loop starts
lives until it ends, so it is frozen (`gc.freeze`) for the loop: the collector then walks only
what the loop itself allocates. Reference counting still frees everything as usual; only cycles
among the frozen objects wait for the thaw at the end.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

_depth = 0  # nested loops (a mission inside a sweep worker's): the outermost freezes and thaws


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Collect once, freeze what is left for the body, thaw after it (even on error)."""
    global _depth
    if _depth == 0:
        gc.collect()
        gc.freeze()
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            gc.unfreeze()
