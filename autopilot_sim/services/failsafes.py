"""The failsafes of one boat, checked in its 10 Hz loop: the GCS failsafe (fed by the GCS's
HEARTBEATs), the EKF failsafe and the battery failsafe, as Rover's `failsafe.cpp`,
`ekf_check.cpp` and `handle_battery_failsafe`.

Each keeps its own state, which a boot clears (`restart`), and acts through the vehicle's
modes. docs/autopilot.md lists what is matched.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.battery import BatteryFailsafe, BatteryMonitor, FleetBattery
from autopilot_sim.modes import POSITION_MODES, RoverMode
from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service, Vehicle
from autopilot_sim.update_schedule import NEVER_US
from bridge.transport import PeerId

FAILSAFE_GCS = 1 << 2
#: `Rover::ekf_check`: 10 checks at 10 Hz (1 s) of a bad estimate is the EKF failsafe, and its
#: "EKF variance" text goes out at most every 30 s.
EKF_CHECK_ITERATIONS = 10
EKF_WARNING_US = 30_000_000
#: Battery failsafe actions (Rover's FailsafeAction) as the modes tried in turn.
_BATTERY_ACTIONS = {
    1: (RoverMode.RTL, RoverMode.HOLD),
    2: (RoverMode.HOLD,),
    3: (RoverMode.SMART_RTL, RoverMode.RTL, RoverMode.HOLD),
    4: (RoverMode.SMART_RTL, RoverMode.HOLD),
    6: (RoverMode.LOITER, RoverMode.HOLD),
}
#: Rover's `_failsafe_priorities`, highest first; an action not listed ranks below them all.
_BATTERY_PRIORITIES = (5, 2, 1, 4, 3, 0)


class GcsFailsafe(Service):
    """`Rover::gcs_failsafe_check` + `failsafe_trigger`: the GCS is lost after
    FS_GCS_TIMEOUT without its heartbeat; the action runs once the loss has lasted
    FS_TIMEOUT more, unless in RTL (or HOLD without FS_OPTIONS bit 0)."""

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.restart()

    def restart(self) -> None:
        """No GCS seen yet, no failsafe."""
        #: When the GCS (SYSID_MYGCS) was last heard; None before its first heartbeat.
        self.last_seen_us: int | None = None
        #: Rover's `failsafe.bits` (FAILSAFE_GCS while the GCS is lost), the bits whose
        #: action was taken (`failsafe.triggered`) and when the loss began.
        self.bits = 0
        self.triggered = 0
        self.start_us = 0

    def _on_heartbeat(self, port: Port, peer: PeerId, msg: Any) -> None:
        v = self._vehicle
        if msg.get_srcSystem() == int(v.params.get("SYSID_MYGCS")):
            self.last_seen_us = v.now_us

    def check(self, now_us: int) -> None:
        v = self._vehicle
        p = v.params
        enabled = int(p.get("FS_GCS_ENABLE"))
        if enabled == 0 or self.last_seen_us is None:
            on = False
        else:
            on = now_us - self.last_seen_us >= p.get("FS_GCS_TIMEOUT") * 1e6
        old_bits = self.bits
        self.bits = (old_bits | FAILSAFE_GCS) if on else (old_bits & ~FAILSAFE_GCS)
        if old_bits == 0 and self.bits != 0:
            self.start_us = now_us
        if self.triggered and self.bits == 0:
            v.send_text(M.MAV_SEVERITY_INFO, "GCS Failsafe Cleared")
        self.triggered &= self.bits
        active_in_hold = int(p.get("FS_OPTIONS")) & 1
        if (self.triggered == 0 and self.bits != 0
                and now_us - self.start_us > p.get("FS_TIMEOUT") * 1e6
                and v.mode != RoverMode.RTL
                and (v.mode != RoverMode.HOLD or active_in_hold)):
            self.triggered = self.bits
            v.send_text(M.MAV_SEVERITY_WARNING, "GCS Failsafe")
            if v.mode == RoverMode.AUTO and enabled == 2:
                v.send_text(M.MAV_SEVERITY_WARNING, "Failsafe - Continuing Auto Mode")
                return
            action = int(p.get("FS_ACTION"))
            if action in (1, 3):
                if not v.set_mode(RoverMode.RTL):
                    v.set_mode(RoverMode.HOLD)
            elif action in (2, 4):
                v.set_mode(RoverMode.HOLD)

    def quiet_until_us(self, now_us: int) -> int:
        """When `check` may next act (`RoverAutopilot.quiet_until_us`): at once while the
        GCS is lost or its failsafe taken, else when the GCS goes stale, if it is watched."""
        if self.bits or self.triggered:
            return now_us
        p = self._vehicle.params
        if int(p.get("FS_GCS_ENABLE")) == 0 or self.last_seen_us is None:
            return NEVER_US
        return self.last_seen_us + int(p.get("FS_GCS_TIMEOUT") * 1e6)

    HANDLERS = {M.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat}


class EkfFailsafe(Service):
    """`Rover::ekf_check` (10 Hz): while armed, each check with an unusable position
    estimate counts up; the 10th (1 s) is the EKF failsafe ("EKF variance", at most every
    30 s, then "EKF failsafe!"), and with FS_EKF_ACTION 1 a mode that needs a position
    switches to HOLD. Good checks count back down, and at 0 it clears ("EKF failsafe
    cleared"); disarmed, or with FS_EKF_THRESH <= 0, it clears at once. The mode is not
    restored: the GCS asks again."""

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.restart()

    def restart(self) -> None:
        """No bad checks counted, no failsafe."""
        self.fail_count = 0
        self.active = False
        self._warned_us: int | None = None

    def check(self, now_us: int) -> None:
        v = self._vehicle
        if not v.armed or v.params.get("FS_EKF_THRESH") <= 0:
            self.fail_count = 0
            self._clear()
            return
        if not v.position_ready(now_us):
            if self.fail_count < EKF_CHECK_ITERATIONS:
                self.fail_count += 1
                if self.fail_count == EKF_CHECK_ITERATIONS:
                    if self._warned_us is None or now_us - self._warned_us > EKF_WARNING_US:
                        v.send_text(M.MAV_SEVERITY_CRITICAL, "EKF variance")
                        self._warned_us = now_us
                    self._trigger()
        elif self.fail_count > 0:
            self.fail_count -= 1
            if self.fail_count == 0:
                self._clear()

    def quiet_until_us(self, now_us: int) -> int:
        """When `check` may next act: at once while bad checks are counted (or the failsafe
        is on), or while armed and watched without a usable estimate; else never on its own
        (a fix lost while armed is the fleet's watch, `UpdateSchedule.due`)."""
        v = self._vehicle
        if self.fail_count or self.active:
            return now_us
        if v.armed and v.params.get("FS_EKF_THRESH") > 0 and not v.position_ready(now_us):
            return now_us
        return NEVER_US

    def _trigger(self) -> None:
        if self.active:
            return
        v = self._vehicle
        self.active = True
        v.send_text(M.MAV_SEVERITY_CRITICAL, "EKF failsafe!")
        if v.mode in POSITION_MODES and int(v.params.get("FS_EKF_ACTION")) != 0:
            v.set_mode(RoverMode.HOLD)

    def _clear(self) -> None:
        if self.active:
            self.active = False
            self._vehicle.send_text(M.MAV_SEVERITY_CRITICAL, "EKF failsafe cleared")


class BatteryFailsafeHandler(Service):
    """`AP_BattMonitor::check_failsafes` + `Rover::handle_battery_failsafe` for battery
    `index` of `battery`: on reaching the low or critical level, "Battery 1 is low|critical
    <V>V used <mAh> mAh", then the level's action (BATT_FS_LOW_ACT / BATT_FS_CRT_ACT: 0 none,
    1 RTL else HOLD, 2 HOLD, 3 SmartRTL else RTL else HOLD, 4 SmartRTL else HOLD, 5 disarm,
    6 LOITER else HOLD), taken only if it ranks at least as high as any battery action taken
    before (Rover's `_failsafe_priorities`: disarm, HOLD, RTL, SmartRTL/HOLD, SmartRTL, none)."""

    def __init__(self, vehicle: Vehicle, battery: FleetBattery, index: int) -> None:
        super().__init__(vehicle)
        self._battery = battery
        self._index = index
        self.restart()

    def restart(self) -> None:
        """The level back to none, no action taken."""
        self.monitor = BatteryMonitor()
        #: Rank (in `_BATTERY_PRIORITIES`) of the last battery action taken.
        self.priority = len(_BATTERY_PRIORITIES)

    def quiet_until_us(self, now_us: int) -> int:
        """When `check` may next act: at once while a voltage is timed below its threshold,
        else never on its own (reaching a threshold is the fleet's watch, `watch`)."""
        return now_us if self.monitor.timing and self._vehicle.params.get("BATT_MONITOR") != 0 else NEVER_US

    def watch(self) -> tuple[float, float, bool]:
        """What the fleet watches for `check` (`UpdateSchedule.due`): the voltage (V) and the
        remaining capacity (mAh) at or below which it may act (-inf: none, or no monitor),
        and whether that voltage is the resting one (BATT_FS_VOLTSRC 1) or the sagged one."""
        p = self._vehicle.params
        if p.get("BATT_MONITOR") == 0:
            return -math.inf, -math.inf, False
        volts = [t for t in (p.get("BATT_LOW_VOLT"), p.get("BATT_CRT_VOLT")) if t > 0]
        mah = [t for t in (p.get("BATT_LOW_MAH"), p.get("BATT_CRT_MAH")) if t > 0]
        return max(volts, default=-math.inf), max(mah, default=-math.inf), p.get("BATT_FS_VOLTSRC") != 0

    def check(self, now_us: int) -> None:
        v = self._vehicle
        p = v.params
        if p.get("BATT_MONITOR") == 0:
            return
        bat, i = self._battery, self._index
        sagged = p.get("BATT_FS_VOLTSRC") == 0
        voltage = float(bat.voltage_v[i] if sagged else bat.resting_voltage_v[i])
        remaining = bat.remaining_mah(i)
        level = self.monitor.check(now_us, v.armed, voltage, remaining, p)
        if level is None:
            return
        name = "critical" if level == BatteryFailsafe.CRITICAL else "low"
        v.send_text(M.MAV_SEVERITY_WARNING, f"Battery 1 is {name} {float(bat.voltage_v[i]):.2f}V "
                                            f"used {float(bat.consumed_mah[i]):.0f} mAh")
        action = int(p.get("BATT_FS_CRT_ACT" if level == BatteryFailsafe.CRITICAL else "BATT_FS_LOW_ACT"))
        priority = _BATTERY_PRIORITIES.index(action) if action in _BATTERY_PRIORITIES else len(_BATTERY_PRIORITIES)
        if priority > self.priority:
            return
        self.priority = priority
        chain = _BATTERY_ACTIONS.get(action)
        if chain is None:
            if action == 5:
                v.disarm()
            return
        for mode in chain:
            if v.set_mode(mode):
                return
