"""A boat's presence on one link: the encoder of its frames there and that channel's
telemetry schedule."""

from __future__ import annotations

from bridge.mavlink_codec import MavlinkEncoder
from bridge.mavlink_link import MavlinkLink


class Port:
    """A boat on one link: its encoder (sequence numbers, signing) and the telemetry
    schedule of that channel (`SRn_*` rates plus per-message overrides, kept by
    `services.stream_config`; the host's `StreamEngine` sends from it)."""

    def __init__(self, link: MavlinkLink, channel: int, encoder: MavlinkEncoder) -> None:
        self.link = link
        self.channel = channel
        self.encoder = encoder
        self.overrides_us: dict[int, int] = {}
        self.schedule: list[tuple[int, int]] = []
        self.next_due_us: dict[int, int] = {}
        self._next_any_us = 0
        self._engine = None
        self.slot = -1

    @property
    def next_any_us(self) -> int:
        """The soonest time any streamed message is due here (kept by the host's
        `StreamEngine` once the port is registered with it)."""
        return int(self._engine.next_any_us[self.slot]) if self._engine is not None else self._next_any_us

    @next_any_us.setter
    def next_any_us(self, t_us: int) -> None:
        if self._engine is not None:
            self._engine.next_any_us[self.slot] = t_us
        else:
            self._next_any_us = t_us

    def attach_schedule(self, engine, slot: int) -> None:
        self._engine, self.slot = engine, slot

    def detach_schedule(self) -> None:
        self._next_any_us = 1 << 62
        self._engine = None
