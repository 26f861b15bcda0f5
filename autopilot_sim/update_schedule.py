"""Which boats' 10 Hz loop (`RoverAutopilot.update`) has anything to do, for the whole fleet.

Most ticks of a swarm's 10 Hz loop find nothing to do: the GUIDED setpoints are fresh, the GCS
is heard, the fix is good and the battery is far from its thresholds. Rather than ask every
boat, the fleet keeps, per boat:

- `due_us`: the earliest sim time its loop may act on its own (`RoverAutopilot.quiet_until_us`:
  the GUIDED timeout, the GCS loss timeout, an upload's retry; at once while a failsafe or an
  upload is under way), brought forward to "now" by anything that reaches the boat (a message,
  a mode change, arming) and to the GUIDED timeout by each attitude setpoint;
- the battery thresholds it watches (`BatteryFailsafeHandler.watch`).

`due` then names, in a few array operations, the boats whose loop runs: those due, and those
whose fleet state may make it act (a waypoint reached, a fix lost while armed, a battery at a
watched voltage or capacity). Waking a boat early is harmless - its loop finds nothing and
names its next time - so every bound errs early.
"""

from __future__ import annotations

import numpy as np

from autopilot_sim.control import TargetKind

#: A time no run reaches: nothing is due.
NEVER_US = 1 << 62
_WAYPOINT = int(TargetKind.WAYPOINT)


class UpdateSchedule:
    """Per boat: when its 10 Hz loop is next due, and what of the fleet's state it watches."""

    def __init__(self, n: int) -> None:
        self.due_us = np.zeros(n, dtype=np.int64)  # every loop runs at the first tick
        #: GUID_TIMEOUT (us) as the boat's last loop read it: an attitude setpoint makes the
        #: loop due by then (a changed parameter came by a message, which woke the boat).
        self.guided_timeout_us = np.zeros(n, dtype=np.int64)
        #: The battery voltage (V) and remaining capacity (mAh) at or below which the loop
        #: must look at the battery (-inf: none), and which voltage it reads (resting or sagged).
        self.battery_volts_v = np.full(n, -np.inf)
        self.battery_mah = np.full(n, -np.inf)
        self.battery_resting = np.zeros(n, dtype=bool)

    def wake(self, i: int) -> None:
        """Boat `i`'s loop runs at the next 10 Hz tick."""
        self.due_us[i] = 0

    def guided(self, i: int, now_us: int) -> None:
        """Boat `i` took an attitude setpoint at `now_us`: its loop is due by its timeout."""
        by = now_us + int(self.guided_timeout_us[i])
        if by < self.due_us[i]:
            self.due_us[i] = by

    def guided_many(self, idx: np.ndarray, now_us: int) -> None:
        """`guided` for every boat of `idx` (distinct indices) at once."""
        self.due_us[idx] = np.minimum(self.due_us[idx], now_us + self.guided_timeout_us[idx])

    def plan(self, i: int, due_us: int, guided_timeout_us: int, battery: tuple[float, float, bool]) -> None:
        """What boat `i`'s loop has just said of itself: when it is next due, its GUIDED
        timeout and its battery watch (`BatteryFailsafeHandler.watch`)."""
        self.due_us[i] = due_us
        self.guided_timeout_us[i] = guided_timeout_us
        self.battery_volts_v[i], self.battery_mah[i], self.battery_resting[i] = battery

    def due(self, now_us: int, fleet) -> np.ndarray:
        """(N,) bool: the boats whose loop runs at `now_us`."""
        ctl, bat = fleet.ctl, fleet.battery
        volts = np.where(self.battery_resting, bat.resting_voltage_v, bat.voltage_v)
        return ((self.due_us <= now_us)
                | ((ctl.kind == _WAYPOINT) & ctl.arrived)
                | (fleet.armed & ~fleet.gps_ok)
                | (volts <= self.battery_volts_v)
                | (bat.remaining_mah() < self.battery_mah))
