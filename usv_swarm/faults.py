"""Faults on purpose: the `faults:` section of a scenario, timed events in sim time.

Each event acts on the side it belongs to, at the same ticks in both deployments: boat faults
on the boats side (`BoatFaults`, after the tick that reaches them: the autopilot's power,
its GPS and its radio), planner faults and the data plane's radios on the planner side
(`PlannerFaults`, at the end of the planner step that reaches them). Nothing is read from
the wall clock and nothing draws from an RNG stream that a run without faults would use, so
the same seed gives the same run in process and across processes.

- `planner_crash`: a planner stops (per-boat mode: the listed boats' planners; central mode:
  the station, `boats` empty). It sends nothing - no heartbeat, no setpoint, no state - and
  what reaches it is lost. With `duration_s` it restarts after that long with nothing in
  memory: no tracks, no neighbours, a fresh swarm state, and its GCS links ask for streams,
  GUIDED and arming again. The boats react as ArduPilot does: the GUIDED timeout stops them
  (GUID_TIMEOUT, 3 s) and, with FS_GCS_ENABLE, the GCS failsafe fires FS_GCS_TIMEOUT +
  FS_TIMEOUT after the last heartbeat.
- `boat_reboot`: the autopilot loses power (motors stop; it sends and hears nothing) and
  boots `duration_s` later (default `BOOT_S`) with its parameters kept: MANUAL, disarmed,
  default stream rates, position ready `position_ready_s` after boot. The GCS brings it back.
- `gps_loss`: the boat's GPS has no fix; its estimate holds, its position is not usable, its
  detections cannot be placed and are not sent; armed, the EKF failsafe (1 s) switches it
  to HOLD.
- `radio_outage`: the boat's radio neither sends nor hears: its MAVLink link to the station
  and its detections in central mode, its state and shared tracks in per-boat mode.
- `silent`: the boat's radio stops sending (it still hears): as `radio_outage`, one way.

`duration_s` omitted: to the end of the run (for `boat_reboot`: `BOOT_S`).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Literal

from autopilot_sim.modes import RoverMode
from bridge.config import bounds

FaultKind = Literal["planner_crash", "boat_reboot", "gps_loss", "radio_outage", "silent"]
BOOT_S = 5.0
#: A boat has stopped below this speed, and is under way again above `MOVING_MPS`.
STOPPED_MPS = 0.2
MOVING_MPS = 0.5
CENTRAL = None  # the central planner, as a planner_crash's target


@dataclass(frozen=True)
class FaultEvent:
    """One fault: what, when (s of sim time), for how long, and to which boats (sysids)."""

    kind: FaultKind
    at_s: float = field(metadata=bounds(ge=0))
    duration_s: float | None = field(default=None, metadata=bounds(gt=0))
    boats: tuple[int, ...] = ()

    def window_us(self, end_us: int) -> tuple[int, int]:
        """[start, stop) in sim µs; stop is past the run's end when the fault lasts to it."""
        length = self.duration_s if self.duration_s is not None else (BOOT_S if self.kind == "boat_reboot" else None)
        start = int(round(self.at_s * 1e6))
        if length is None or length * 1e6 > end_us - start:  # to the end (a length of 1e308 s too)
            return start, end_us + 1
        return start, start + int(round(length * 1e6))


def check_faults(events: tuple[FaultEvent, ...], mode: str, sysids: list[int], duration_s: float,
                 external: bool) -> None:
    """Refuse events that cannot happen in this mission, naming `faults[i]` and why."""
    known = set(sysids)
    for i, ev in enumerate(events):
        where = f"faults[{i}] ({ev.kind})"
        if ev.at_s >= duration_s:
            raise ValueError(f"{where}: at_s {ev.at_s:g} is not within the run (duration_s {duration_s:g})")
        unknown = [s for s in ev.boats if s not in known]
        if unknown:
            raise ValueError(f"{where}: boats {unknown} are not in the fleet (sysids {min(known)}..{max(known)})")
        if len(set(ev.boats)) != len(ev.boats):
            raise ValueError(f"{where}: boats lists a sysid twice")
        if ev.kind == "planner_crash":
            if mode == "central" and ev.boats:
                raise ValueError(f"{where}: in central mode the planner is the station: leave boats empty")
            if mode == "per_boat" and not ev.boats:
                raise ValueError(f"{where}: in per-boat mode, name the boats whose planners crash")
        elif not ev.boats:
            raise ValueError(f"{where}: name the boats it happens to")
        elif external:
            raise ValueError(f"{where}: real boats cannot be faulted from here (external endpoints take planner_crash only)")


class FaultSchedule:
    """Which targets each kind of fault holds at a time; `changed(now)` tells when that may
    have changed (an event started or ended since the last call)."""

    def __init__(self, events: tuple[FaultEvent, ...], end_us: int) -> None:
        self.windows = [(ev, *ev.window_us(end_us)) for ev in events]
        self._edges = sorted({t for _, start, stop in self.windows for t in (start, stop)})
        self._passed = 0

    def changed(self, now_us: int) -> bool:
        n = bisect.bisect_right(self._edges, now_us)
        if n == self._passed:
            return False
        self._passed = n
        return True

    def active(self, kind: str, now_us: int) -> set[int | None]:
        """Sysids held by a fault of `kind` at `now_us` (CENTRAL for a central planner crash)."""
        out: set[int | None] = set()
        for ev, start, stop in self.windows:
            if ev.kind == kind and start <= now_us < stop:
                out.update(ev.boats or (CENTRAL,))
        return out


class BoatFaults:
    """The boat faults, applied to a simulated fleet after each tick: power (reboot), GPS fix,
    and the radio of what crosses it (central mode: the MAVLink link and the detections)."""

    def __init__(self, schedule: FaultSchedule, host, publisher, sysids: list[int], central: bool) -> None:
        self.schedule = schedule
        self.host = host
        self.publisher = publisher
        self.sysids = sysids
        self.central = central

    def apply(self, now_us: int) -> None:
        sch = self.schedule
        if not sch.changed(now_us):
            return
        off, no_fix = sch.active("boat_reboot", now_us), sch.active("gps_loss", now_us)
        out, quiet = sch.active("radio_outage", now_us), sch.active("silent", now_us)
        for i, s in enumerate(self.sysids):
            boat = self.host.boats[i]
            if s in off and boat.powered:
                boat.power_off()
            elif s not in off and not boat.powered:
                boat.boot(now_us)
            self.host.fleet.gps_ok[i] = s not in no_fix
            if self.central:  # the station's MAVLink link and the detections cross the radio
                boat.radio_tx = s not in out and s not in quiet
                boat.radio_rx = s not in out
                self.publisher.detection_pubs[s].muted = not boat.radio_tx
        self.publisher.unplaced = no_fix


class PlannerFaults:
    """The planner faults and the data plane's radios, applied at the end of a planner step:
    which planners are down (`down`), restarting those that come back (`restart(key)`), and
    muting or deafening the data-plane ends that cross the radio."""

    def __init__(self, schedule: FaultSchedule, side) -> None:
        self.schedule = schedule
        self.side = side
        self.down: set[int | None] = set()

    def apply(self, now_us: int) -> None:
        sch = self.schedule
        if not sch.changed(now_us):
            return
        down = sch.active("planner_crash", now_us)
        out, quiet = sch.active("radio_outage", now_us), sch.active("silent", now_us)
        ends_of = self.side.radio_ends()  # the planners this side runs
        for key in sorted((self.down - down) & ends_of.keys(), key=lambda k: -1 if k is None else k):
            self.side.restart(key, now_us)
        self.down = down
        for key, ends in ends_of.items():
            dead = key in down
            ends.set(tx=not dead and key not in out and key not in quiet, rx=not dead and key not in out,
                     alive=not dead)


@dataclass
class RadioEnds:
    """One planner's data-plane ends: what it sends and hears over the radio, and what it
    hears on board (its own detections, per-boat mode), which only a crash takes away."""

    publishers: list
    radio_subscriptions: list
    onboard_subscriptions: list

    def set(self, tx: bool, rx: bool, alive: bool) -> None:
        for p in self.publishers:
            p.muted = not tx
        for s in self.radio_subscriptions:
            s.deaf = not rx
        for s in self.onboard_subscriptions:
            s.deaf = not alive


class FaultMonitor:
    """The fleet's reaction to each fault, from the boats side (the same in both deployments):
    per event and boat, seconds from its start until the autopilot's GUIDED timeout stopped
    it following, until a failsafe fired (GCS or EKF), until it had stopped (speed below
    STOPPED_MPS), and from the fault's end until it was under way in GUIDED again (armed,
    above MOVING_MPS). Sampled at `SAMPLE_US` (Rover's 10 Hz loop); None: not seen."""

    SAMPLE_US = 100_000

    def __init__(self, schedule: FaultSchedule, end_us: int, host, sysids: list[int]) -> None:
        self.windows = schedule.windows
        self.end_us = end_us
        self.boats = host.boats
        self.dyn = host.fleet.dyn
        self.index = {s: i for i, s in enumerate(sysids)}
        self.rows = [{s: {"guided_timeout_after_s": None, "failsafe_after_s": None, "stopped_after_s": None,
                          "resumed_after_s": None} for s in (ev.boats or sysids)} for ev, _, _ in self.windows]
        self._timeouts = [{s: None for s in row} for row in self.rows]  # GUIDED timeouts at the start
        self._next_us = 0

    def sample(self, now_us: int) -> None:
        if now_us < self._next_us:
            return
        self._next_us = now_us + self.SAMPLE_US
        dyn = self.dyn
        for (_ev, start, stop), row, timeouts in zip(self.windows, self.rows, self._timeouts):
            if now_us < start:
                continue
            for s, r in row.items():
                i = self.index[s]
                boat, speed_mps = self.boats[i], math.hypot(dyn.vn_mps[i], dyn.ve_mps[i])
                after = (now_us - start) / 1e6
                if timeouts[s] is None:
                    timeouts[s] = boat.counters.guided_timeouts
                if r["guided_timeout_after_s"] is None and boat.counters.guided_timeouts > timeouts[s]:
                    r["guided_timeout_after_s"] = round(after, 3)
                if r["stopped_after_s"] is None and speed_mps < STOPPED_MPS:
                    r["stopped_after_s"] = round(after, 3)
                if r["failsafe_after_s"] is None and (boat.gcs_failsafe.triggered or boat.ekf_failsafe.active):
                    r["failsafe_after_s"] = round(after, 3)
                if (r["resumed_after_s"] is None and stop <= now_us and boat.mode == RoverMode.GUIDED
                        and boat.armed and speed_mps > MOVING_MPS):
                    r["resumed_after_s"] = round((now_us - stop) / 1e6, 3)

    def report(self) -> list[dict]:
        """summary.json `faults`: each event as configured, and each boat's reaction."""
        out = []
        for (ev, _start, stop), row in zip(self.windows, self.rows):
            out.append({"kind": ev.kind, "at_s": ev.at_s, "until_s": None if stop > self.end_us else stop / 1e6,
                        "boats": list(ev.boats) or "station",
                        "reactions": {str(s): r for s, r in row.items()}})
        return out

