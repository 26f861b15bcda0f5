"""A simple propulsion battery per boat, and ArduPilot's battery-monitor failsafe levels.

Electrical model (per boat i, stepped with the hull on arrays, no randomness):

- current I = I_idle + (I_max - I_idle) * |thr| (A), thr the hull's actual throttle in [-1, 1]
  (`FleetDynamics.throttle`); a disarmed boat draws I_idle;
- charge used: dQ/dt = I (`consumed_mah` += I dt / 3.6), energy dE/dt = V I (Wh);
- state of charge s = 1 - consumed_mah / capacity_mah, floored at 0;
- open-circuit (resting) voltage V_oc = V_full * (r_empty + (1 - r_empty) * s), linear in s;
- terminal voltage under load V = V_oc - I * R_int, so the voltage sags with throttle and
  recovers at rest.

The battery does not limit thrust: a flat battery is reported and acted on by the failsafe, the
hull keeps its performance (missions without battery failsafes behave as before).

`BatteryMonitor` is `AP_BattMonitor_Backend::update_failsafes` + `AP_BattMonitor::check_failsafes`
for one battery: critical if the voltage (raw or sag-compensated, `BATT_FS_VOLTSRC`) has been
below `BATT_CRT_VOLT` for `BATT_LOW_TIMER` seconds or the remaining capacity is below
`BATT_CRT_MAH`; low likewise with `BATT_LOW_*`; a threshold of 0 is off; the level only rises,
and is checked only while armed.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from bridge.jit import clamp, kernel, maximum

#: 3S lithium pack: 12.6 V full (ArduPilot SITL's SIM_BATT_VOLTAGE), 3.3 V/cell empty.
FULL_VOLTAGE_V = 12.6
EMPTY_RATIO = 9.9 / 12.6
IDLE_CURRENT_A = 0.5
MAX_CURRENT_A = 30.0
INTERNAL_RESISTANCE_OHM = 0.02
#: A BATT_CAPACITY at or below this means "unknown" to ArduPilot's battery monitor (mAh).
UNKNOWN_CAPACITY_MAH = 10.0


class FleetBattery:
    """Battery state of N boats as arrays (index = boat index)."""

    def __init__(self, n: int) -> None:
        self.capacity_mah = np.full(n, 3300.0)
        #: The monitor knows the pack's capacity (BATT_CAPACITY above `UNKNOWN_CAPACITY_MAH`):
        #: else it reports no remaining share and no capacity failsafe applies.
        self.capacity_known = np.ones(n, dtype=bool)
        self.full_voltage_v = np.full(n, FULL_VOLTAGE_V)
        self.max_current_a = np.full(n, MAX_CURRENT_A)
        self.resistance_ohm = np.full(n, INTERNAL_RESISTANCE_OHM)
        self.consumed_mah = np.zeros(n)
        self.consumed_wh = np.zeros(n)
        self.current_a = np.full(n, IDLE_CURRENT_A)
        self.resting_voltage_v = self.full_voltage_v.copy()
        self.voltage_v = self.resting_voltage_v - self.current_a * self.resistance_ohm

    def step(self, throttle, dt_s: float) -> None:
        """Draw the current of `throttle` (N,) for `dt_s` seconds."""
        self.current_a, self.resting_voltage_v, self.voltage_v = _drawn(
            throttle, dt_s, self.max_current_a, self.capacity_mah, self.full_voltage_v, self.resistance_ohm,
            self.consumed_mah, self.consumed_wh)

    def remaining_pct(self, i: int) -> int:
        """Remaining capacity of boat `i`, percent 0..100 (BATTERY_STATUS.battery_remaining);
        -1 when its capacity is unknown (`AP_BattMonitor_Backend::capacity_remaining_pct`)."""
        if not self.capacity_known[i]:
            return -1
        return int(round(100.0 * max(0.0, 1.0 - self.consumed_mah[i] / self.capacity_mah[i])))

    def remaining_mah(self, i: int | None = None):
        """Capacity left, mAh, of boat `i` (a float) or of every boat ((N,) array); infinite
        where the capacity is unknown (no mAh failsafe)."""
        if i is not None:
            return float(self.capacity_mah[i] - self.consumed_mah[i]) if self.capacity_known[i] else math.inf
        return np.where(self.capacity_known, self.capacity_mah - self.consumed_mah, np.inf)


@kernel
def _drawn(throttle, dt_s, max_current_a, capacity_mah, full_voltage_v, resistance_ohm, consumed_mah, consumed_wh):
    """The module's electrical model, boat by boat, in one pass: (current, resting voltage,
    terminal voltage), `consumed_mah` and `consumed_wh` added to in place."""
    n = len(throttle)
    current_a, resting_v, voltage_v = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        i = IDLE_CURRENT_A + (max_current_a[k] - IDLE_CURRENT_A) * np.abs(throttle[k])
        consumed_mah[k] += i * dt_s / 3.6
        soc = clamp(1.0 - consumed_mah[k] / capacity_mah[k], 0.0, 1.0)
        resting_v[k] = full_voltage_v[k] * (EMPTY_RATIO + (1.0 - EMPTY_RATIO) * soc)
        voltage_v[k] = maximum(resting_v[k] - i * resistance_ohm[k], 0.0)
        consumed_wh[k] += voltage_v[k] * i * dt_s / 3600.0
        current_a[k] = i
    return current_a, resting_v, voltage_v


class BatteryFailsafe(IntEnum):
    """`AP_BattMonitor::Failsafe` levels."""

    NONE = 0
    LOW = 1
    CRITICAL = 2


class BatteryMonitor:
    """One boat's failsafe level from its battery and `BATT_*` thresholds."""

    def __init__(self) -> None:
        self.level = BatteryFailsafe.NONE
        #: When the voltage went below each threshold ("low", "critical"), while it stays below.
        self._below_since_us: dict[str, int] = {}

    def check(self, now_us: int, armed: bool, voltage_v: float, remaining_mah: float,
              params) -> BatteryFailsafe | None:
        """The new, higher level if one is reached now, else None. `params` gives BATT_*."""
        timer_us = params.get("BATT_LOW_TIMER") * 1e6
        crit_mah, low_mah = params.get("BATT_CRT_MAH"), params.get("BATT_LOW_MAH")
        crit = self._below(voltage_v, params.get("BATT_CRT_VOLT"), now_us, timer_us, "critical") \
            or (crit_mah > 0 and remaining_mah < crit_mah)
        low = self._below(voltage_v, params.get("BATT_LOW_VOLT"), now_us, timer_us, "low") \
            or (low_mah > 0 and remaining_mah < low_mah)
        new = BatteryFailsafe.CRITICAL if crit else BatteryFailsafe.LOW if low else BatteryFailsafe.NONE
        if not armed or new <= self.level:
            return None
        self.level = new
        return new

    @property
    def timing(self) -> bool:
        """Whether a voltage is being timed below its threshold (`check` acts on it later)."""
        return bool(self._below_since_us)

    def _below(self, voltage_v: float, threshold_v: float, now_us: int, timer_us: float,
               which: str) -> bool:
        """True once `voltage_v` has stayed below a positive `threshold_v` for `timer_us`."""
        if threshold_v <= 0 or voltage_v <= 0 or voltage_v > threshold_v:
            self._below_since_us.pop(which, None)
            return False
        start = self._below_since_us.setdefault(which, now_us)
        return now_us - start >= timer_us
