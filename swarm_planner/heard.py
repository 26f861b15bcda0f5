"""What a boat last heard from each neighbour, forgotten a timeout after it was heard."""

from __future__ import annotations

from typing import Generic, TypeVar

T = TypeVar("T")
_NOBODY_US = 1 << 62  # the bound while nobody is heard


class Heard(dict[int, tuple[T, int]], Generic[T]):
    """sysid -> (latest message, sim time it was heard, us), in first-heard order; entries go
    in by `hear`.

    `forget_old` is asked every tick but looks at the entries only when the oldest could have
    timed out: it keeps a lower bound on when each entry was heard (exact after each look,
    lowered by each `hear`)."""

    def __init__(self, timeout_us: int) -> None:
        super().__init__()
        self.timeout_us = timeout_us
        self._oldest_us = _NOBODY_US

    def hear(self, sysid: int, msg: T, now_us: int) -> None:
        self[sysid] = (msg, now_us)
        if now_us < self._oldest_us:
            self._oldest_us = now_us

    def forget_old(self, now_us: int) -> None:
        """Drop the neighbours last heard more than `timeout_us` before `now_us`."""
        if now_us - self._oldest_us <= self.timeout_us:
            return
        for sysid in [k for k, (_, t) in self.items() if now_us - t > self.timeout_us]:
            del self[sysid]
        self._oldest_us = min((t for _, t in self.values()), default=_NOBODY_US)
