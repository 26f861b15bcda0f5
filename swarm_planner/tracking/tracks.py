"""The track table: states and covariances of all tracks as arrays, with their lifecycle.

A track is tentative until M of its last N opportunities were hits (an opportunity is a scan
whose sensed disc held the track), then confirmed. Ids are handed out in order and never
reused, so a track keeps its id for life. `x` and `P` are each track's Gaussian estimate (for
an IMM, the models' mixture); `extra` holds whatever else the filter keeps per track (an
IMM's per-model states and model probabilities), one array per name with the track axis
first, kept and dropped with the tracks.

The integer lifecycle fields are columns of one array (`ids`, `history` ... are views of
it), so that adding and dropping tracks costs one array operation, not one per field: scans
of a few tracks are dominated by such fixed costs.
"""

from __future__ import annotations

import numpy as np

from bridge.jit import kernel

#: columns of the lifecycle array
_COLUMNS = ("ids", "history", "hit_count", "opportunities", "misses", "born_us", "confirmed_us")
_ID, _HISTORY, _HIT_COUNT, _OPPORTUNITIES, _MISSES, _BORN_US, _CONFIRMED_US = range(len(_COLUMNS))


class TrackTable:
    def __init__(self, dim: int, extra: dict[str, tuple[int, ...]] | None = None) -> None:
        self.dim = dim
        self.next_id = 1
        self.life = np.zeros((0, len(_COLUMNS)), dtype=np.int64)
        self.x = np.zeros((0, dim))
        self.P = np.zeros((0, dim, dim))
        self.extra = {name: np.zeros((0, *shape)) for name, shape in (extra or {}).items()}
        self.confirmed = np.zeros(0, dtype=bool)

    # views of the lifecycle columns
    ids = property(lambda self: self.life[:, _ID])
    history = property(lambda self: self.life[:, _HISTORY], doc="bit i: hit i opportunities ago")
    hit_count = property(lambda self: self.life[:, _HIT_COUNT], doc="set bits of history")
    opportunities = property(lambda self: self.life[:, _OPPORTUNITIES])
    misses = property(lambda self: self.life[:, _MISSES], doc="consecutive misses in coverage")
    born_us = property(lambda self: self.life[:, _BORN_US])
    confirmed_us = property(lambda self: self.life[:, _CONFIRMED_US])

    def __len__(self) -> int:
        return len(self.life)

    def add(self, x: np.ndarray, P: np.ndarray, now_us: int, extra: dict[str, np.ndarray] | None = None) -> None:
        """Append tentative tracks (one hit each), their ids from `next_id` on."""
        first = self.next_id
        self.next_id += len(x)
        self.life, self.x, self.P, self.confirmed = _appended(self.life, self.x, self.P, self.confirmed, x, P,
                                                              first, now_us)
        for name, values in (extra or {}).items():
            self.extra[name] = np.concatenate([self.extra[name], values])

    def record(self, rows: np.ndarray, hit: np.ndarray, window: int) -> None:
        """One opportunity for `rows` (ascending, distinct), a hit or a miss each, in a history
        of `window` bits."""
        _record(self.life, rows, hit, window)

    def hits(self) -> np.ndarray:
        """Hits among the last `window` opportunities."""
        return self.hit_count

    def keep(self, mask: np.ndarray) -> None:
        self.life, self.x, self.P, self.confirmed = _kept(self.life, self.x, self.P, self.confirmed, mask)
        if self.extra:
            rows = mask.nonzero()[0]  # then takes: a third of a boolean index's cost on a few rows
            self.extra = {name: values.take(rows, axis=0) for name, values in self.extra.items()}


@kernel
def _record(life, rows, hit, window):
    for k in range(len(rows)):
        r, bit = rows[k], np.int64(hit[k])
        h = life[r, _HISTORY]
        life[r, _HIT_COUNT] += bit - ((h >> (window - 1)) & 1)  # the oldest bit leaves
        life[r, _HISTORY] = ((h << 1) | bit) & ((1 << window) - 1)
        life[r, _OPPORTUNITIES] += 1
        life[r, _MISSES] = 0 if hit[k] else life[r, _MISSES] + 1


@kernel
def _appended(life, x, P, confirmed, new_x, new_P, first_id, now_us):
    """The table's arrays with tentative tracks new_x, new_P appended: one hit of one
    opportunity each, born now, ids from `first_id`."""
    n, k = len(life), len(new_x)
    grown_life = np.empty((n + k, life.shape[1]), np.int64)
    grown_x, grown_P = np.empty((n + k, x.shape[1])), np.empty((n + k, P.shape[1], P.shape[2]))
    grown_confirmed = np.zeros(n + k, np.bool_)
    grown_life[:n], grown_x[:n], grown_P[:n], grown_confirmed[:n] = life, x, P, confirmed
    grown_x[n:], grown_P[n:] = new_x, new_P
    for i in range(k):
        row = grown_life[n + i]
        row[_ID], row[_HISTORY], row[_HIT_COUNT], row[_OPPORTUNITIES] = first_id + i, 1, 1, 1
        row[_MISSES], row[_BORN_US], row[_CONFIRMED_US] = 0, now_us, -1
    return grown_life, grown_x, grown_P, grown_confirmed


@kernel
def _kept(life, x, P, confirmed, mask):
    """The table's arrays cut to the rows `mask` keeps, in one pass."""
    n = np.count_nonzero(mask)
    kept_life, kept_x = np.empty((n, life.shape[1]), np.int64), np.empty((n, x.shape[1]))
    kept_P, kept_confirmed = np.empty((n, P.shape[1], P.shape[2])), np.empty(n, np.bool_)
    k = 0
    for r in range(len(mask)):
        if mask[r]:
            kept_life[k], kept_x[k], kept_P[k], kept_confirmed[k] = life[r], x[r], P[r], confirmed[r]
            k += 1
    return kept_life, kept_x, kept_P, kept_confirmed
