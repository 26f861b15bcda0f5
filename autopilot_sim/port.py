"""A boat's presence on one link: the encoder of its frames there and that channel's
telemetry schedule."""

from __future__ import annotations

import numpy as np

from autopilot_sim.telemetry import STREAMED
from bridge.mavlink_codec import MavlinkEncoder
from bridge.mavlink_link import MavlinkLink

#: Column of each streamed message in a schedule row (`telemetry.STREAMED` order).
COLUMN = {msgid: j for j, msgid in enumerate(STREAMED)}
#: A due time never set (or cleared by a reboot): a message switched on is due at once.
UNSET_US = -(1 << 62)
NEVER_US = 1 << 62


class Port:
    """A boat on one link: its encoder (sequence numbers, signing) and the telemetry
    schedule of that channel: `SRn_*` rates plus per-message overrides (`overrides_us`),
    turned into an interval and a next due time per streamed message by
    `services.stream_config`. The host's `StreamEngine` keeps every port's schedule as a row
    of its fleet arrays and advances it there; until the port joins an engine, the row is
    the port's own."""

    def __init__(self, link: MavlinkLink, channel: int, encoder: MavlinkEncoder) -> None:
        self.link = link
        self.channel = channel
        self.encoder = encoder
        self.overrides_us: dict[int, int] = {}
        self._due_us = np.full(len(STREAMED), UNSET_US, dtype=np.int64)
        self._interval_us = np.zeros(len(STREAMED), dtype=np.int64)
        self._engine = None
        self.slot = -1

    def _rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(due times, intervals) in `STREAMED` order: views of the engine's row once
        registered (taken afresh each time: the engine's arrays grow)."""
        e = self._engine
        return (e.due_us[self.slot], e.interval_us[self.slot]) if e is not None else (self._due_us, self._interval_us)

    @property
    def schedule(self) -> list[tuple[int, int]]:
        """(msgid, interval us) of every message streamed here, in `STREAMED` order."""
        _, interval = self._rows()
        return [(STREAMED[j], int(interval[j])) for j in np.flatnonzero(interval > 0).tolist()]

    def due_us(self, msgid: int) -> int | None:
        """When `msgid` is next due here (None: never set since boot)."""
        t = int(self._rows()[0][COLUMN[msgid]])
        return None if t == UNSET_US else t

    def set_due_us(self, msgid: int, t_us: int) -> None:
        self._rows()[0][COLUMN[msgid]] = t_us

    def clear_due(self) -> None:
        """A reboot: no message has a due time."""
        self._rows()[0][:] = UNSET_US

    def set_intervals(self, intervals_us: dict[int, int], now_us: int) -> None:
        """Stream exactly the messages of `intervals_us` (msgid -> interval, us), each due
        at its next due time or one interval from now, whichever is sooner (a faster rate
        starts now, not after the slower rate's next send)."""
        due, interval = self._rows()
        interval[:] = 0
        for msgid, iv in intervals_us.items():
            j = COLUMN[msgid]
            interval[j] = iv
            t = int(due[j])
            due[j] = now_us if t == UNSET_US else min(t, now_us + iv)
        if self._engine is not None:
            self._engine.refresh(self.slot)

    def next_any_us(self) -> int:
        """The soonest time any streamed message is due here."""
        due, interval = self._rows()
        on = interval > 0
        return int(due[on].min()) if on.any() else NEVER_US

    def attach_schedule(self, engine, slot: int) -> None:
        """From now on the schedule is row `slot` of `engine`'s arrays (copied there)."""
        engine.due_us[slot], engine.interval_us[slot] = self._due_us, self._interval_us
        self._engine, self.slot = engine, slot

    def detach_schedule(self) -> None:
        """The port's link closed: its schedule is its own again, and streams nothing."""
        due, _ = self._rows()
        self._due_us = due.copy()
        self._interval_us = np.zeros(len(STREAMED), dtype=np.int64)
        self._engine = None
