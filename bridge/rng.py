"""Named random streams derived from one scenario seed.

Each component asks for a stream by a stable name ("boat/3/gps"); the stream's seed is the
scenario seed combined with a hash of the name, so adding a boat or a target leaves every other
stream's draws unchanged. Nothing in usv-swarm uses global random state.
"""

from __future__ import annotations

import hashlib

import numpy as np


class RngStreams:
    """Factory of independent `numpy.random.Generator`s keyed by name."""

    def __init__(self, seed: int) -> None:
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"RngStreams: seed must be a non-negative int, got {seed!r}")
        self.seed = seed

    def stream(self, name: str) -> np.random.Generator:
        """A fresh generator for `name`; the same (seed, name) always gives the same draws."""
        if not name:
            raise ValueError("RngStreams: stream name must not be empty")
        digest = hashlib.sha256(name.encode("utf-8")).digest()
        words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, *words])))
