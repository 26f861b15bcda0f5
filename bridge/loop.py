"""Running a ticked loop for a stretch of sim time: the one pattern every stepped
participant (the SITL host, a fleet of real boats) shares."""

from __future__ import annotations

from collections.abc import Callable


class TickLoop:
    """Mixin for objects with `now_us` (int, sim time) and `step()` (one tick)."""

    now_us: int
    step: Callable[[], None]

    def run_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Step until `done()` or `timeout_s` of sim time passed; True if done."""
        end = self.now_us + int(timeout_s * 1e6)
        while self.now_us < end:
            if done():
                return True
            self.step()
        return done()

    def run_for(self, duration_s: float) -> None:
        end = self.now_us + int(duration_s * 1e6)
        while self.now_us < end:
            self.step()
