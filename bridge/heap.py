"""The heap built at set-up, kept out of Python's cyclic collector for the run.

A fleet of thousands of boats is millions of long-lived objects (boats, links, parsers,
telemetry rows). Python's collector walks every one of them at each full collection, a few
times a minute, so a tick that triggers one takes many times its usual cost: at 10,000
boats the collector took a fifth to a third of the fleet benchmark's time. What exists when
the loop starts lives until it ends, so it is frozen (`gc.freeze`) for the loop: the
collector then walks only what the loop itself allocates (a link emulator opened on a first
sample, the growing records). Reference counting still frees everything as usual; only cycles among the frozen
objects wait for the thaw at the end (for `usv-swarm sitl`, its exit).
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

#: Loops running inside one another (one process, one thread): each entry freezes what it
#: built, and only the outermost end thaws, so an inner loop's end leaves the outer's frozen.
_depth = 0


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Collect once, freeze what is left for the body, thaw after it (even on error)."""
    global _depth
    _depth += 1
    try:
        gc.collect()
        gc.freeze()
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            gc.unfreeze()
