"""The ground-station end of MAVLink links: how a planner sees and commands boats.

`GcsLink` owns one MAVLink link (a boat's TCP port, a shared UDP port, an in-process pair).
It heartbeats as the GCS (sysid 255 by default: the id ArduPilot's `SYSID_MYGCS` failsafe
watches) and discovers vehicles from their heartbeats. Each `MavlinkVehicle` then:

- asks for `GLOBAL_POSITION_INT` at `position_rate_hz` (`MAV_CMD_SET_MESSAGE_INTERVAL`),
  retried until acknowledged;
- switches to GUIDED (`MAV_CMD_DO_SET_MODE`) and arms (`MAV_CMD_COMPONENT_ARM_DISARM`),
  retrying every `command_retry_s` on refusal and logging the reason (the ack result and the
  last STATUSTEXT, e.g. ardurover's "Flight mode change failed" before its position is ready);
- sends velocity-only `SET_POSITION_TARGET_LOCAL_NED` (type_mask 3527, `MAV_FRAME_LOCAL_NED`,
  m/s) whenever the planner commands and again every `setpoint_refresh_s`, well inside
  Rover's 3 s guided timeout; counts "target not received" STATUSTEXTs;
- is alive while heartbeats keep coming (`heartbeat_timeout_s`).

Positions come from `GLOBAL_POSITION_INT`, converted into the fleet's frame with the fleet
origin: each ArduPilot boat's `LOCAL_POSITION_NED` has its own origin (its EKF origin), so it
cannot place boats relative to each other.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.config import bounds
from bridge.geodesy import LocalTangentPlane
from bridge.mavlink_batch import decode_rows
from bridge.mavlink_codec import MavlinkEncoder, decode, frame_source
from bridge.mavlink_link import TABLE_MIN_CHUNKS, MavlinkLink, read_links

log = logging.getLogger("usv_swarm.gcs")

GUIDED = 15
VELOCITY_ONLY_MASK = 3527  # ignore position, acceleration, yaw, yaw rate
VEHICLE_TYPES = (M.MAV_TYPE_SURFACE_BOAT, M.MAV_TYPE_GROUND_ROVER)
HEARTBEAT_PERIOD_US = 1_000_000
NEVER_US = 2**62  # a send time that never comes
GLOBAL_POSITION_INT = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
#: What a vehicle reads; other frames (attitude, local position...) are left undecoded.
HANDLED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_COMMAND_ACK,
                     M.MAVLINK_MSG_ID_STATUSTEXT})


@dataclass(frozen=True)
class GcsConfig:
    """The planner's MAVLink identity and patience (the `planner.gcs` scenario section)."""

    sysid: int = field(default=255, metadata=bounds(ge=1, le=255))
    compid: int = field(default=190, metadata=bounds(ge=1, le=255))  # MAV_COMP_ID_MISSIONPLANNER
    heartbeat_timeout_s: float = field(default=3.0, metadata=bounds(gt=0))
    command_retry_s: float = field(default=1.0, metadata=bounds(gt=0))
    setpoint_refresh_s: float = field(default=0.5, metadata=bounds(gt=0, lt=3))
    position_rate_hz: float = field(default=10.0, metadata=bounds(gt=0, le=50))


DEFAULT_GCS = GcsConfig()


@dataclass
class VehicleCounters:
    setpoints_sent: int = 0
    commands_sent: int = 0
    commands_refused: int = 0
    target_not_received: int = 0
    statustexts: int = 0


class MavlinkVehicle:
    """One boat as the planner sees it: position (fleet frame), mode, armed, alive."""

    def __init__(self, gcs: GcsLink, sysid: int, compid: int) -> None:
        self.gcs = gcs
        self.sysid = sysid
        self.compid = compid
        self.counters = VehicleCounters()
        self.heading_rad = 0.0
        self.forget()

    def forget(self) -> None:
        """A restarted GCS knows nothing of the boat until its next heartbeat (then asks for
        streams, GUIDED and arming again) and has commanded nothing; counters are kept."""
        self.mode: int | None = None
        self.armed = False
        self.last_heartbeat_us = self.position_us = -1
        self.north_m = self.east_m = math.nan
        self.vn_mps = self.ve_mps = 0.0
        self.last_text = self.last_refusal = ""
        self._interval_acked = False
        self._next_try_us = self._next_setpoint_us = 0
        self._velocity: tuple[float, float] | None = None

    # ------------------------------------------------------------ what the planner reads

    def alive(self, now_us: int) -> bool:
        return self.last_heartbeat_us >= 0 and now_us < self.dead_at_us

    @property
    def dead_at_us(self) -> int:
        """When it is given up for dead if no heartbeat comes: `heartbeat_timeout_s` after the
        last one, the first microsecond past it."""
        return self.last_heartbeat_us + int(self.gcs.cfg.heartbeat_timeout_s * 1e6) + 1

    @property
    def has_position(self) -> bool:
        return self.position_us >= 0

    @property
    def ready(self) -> bool:
        """In GUIDED, armed and placed: setpoints will be obeyed."""
        return self.mode == GUIDED and self.armed and self.has_position

    # ------------------------------------------------------------ what the planner does

    def command_velocity(self, vn_mps: float, ve_mps: float, now_us: int) -> None:
        """Hold this velocity (m/s, north/east) until the next command; sent now if ready."""
        self._velocity = (float(vn_mps), float(ve_mps))
        self._next_setpoint_us = now_us
        self._maybe_setpoint(now_us)
        self.gcs.wake(self.due_us())

    # ------------------------------------------------------------ link side

    def position(self, lat_e7: int, lon_e7: int, vx_cms: int, vy_cms: int, hdg_cdeg: int, now_us: int) -> None:
        """A GLOBAL_POSITION_INT report (fields as sent), into the fleet's frame."""
        north_m, east_m = self.gcs.plane.latlon_e7_to_ned(lat_e7, lon_e7)
        self.place(north_m, east_m, vx_cms, vy_cms, hdg_cdeg, now_us)

    def place(self, north_m, east_m, vx_cms: int, vy_cms: int, hdg_cdeg: int, now_us: int) -> None:
        """A position report already in the fleet's frame (m), its velocity (cm/s) and
        heading (cdeg, 65535 unknown) as sent."""
        self.north_m, self.east_m = north_m, east_m
        self.vn_mps, self.ve_mps = vx_cms / 100.0, vy_cms / 100.0
        if hdg_cdeg != 65535:
            self.heading_rad = math.radians(hdg_cdeg / 100.0)
        self.position_us = now_us

    def handle(self, msg, now_us: int) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            if self.last_heartbeat_us < 0 or not self.alive(now_us):
                self._interval_acked = False  # new or back: ask for streams again
            self.last_heartbeat_us = now_us
            self.mode = msg.custom_mode
            self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "GLOBAL_POSITION_INT":
            self.position(msg.lat, msg.lon, msg.vx, msg.vy, msg.hdg, now_us)
        elif t == "COMMAND_ACK":
            self._on_ack(msg)
        elif t == "STATUSTEXT":
            self.counters.statustexts += 1
            self.last_text = msg.text
            if "target not received" in msg.text:
                self.counters.target_not_received += 1

    def _on_ack(self, msg) -> None:
        if msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and msg.result == M.MAV_RESULT_ACCEPTED:
            self._interval_acked = True
        elif msg.result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS):
            name = M.enums["MAV_CMD"][msg.command].name if msg.command in M.enums["MAV_CMD"] else msg.command
            result = M.enums["MAV_RESULT"][msg.result].name if msg.result in M.enums["MAV_RESULT"] else msg.result
            self.counters.commands_refused += 1
            refusal = f"{name}: {result}" + (f" ({self.last_text})" if self.last_text else "")
            if refusal != self.last_refusal:  # every refusal is counted, each new reason logged
                log.warning("%s boat sysid %d refused %s; retrying every %g s", self.gcs.name, self.sysid,
                            refusal, self.gcs.cfg.command_retry_s)
            self.last_refusal = refusal

    def step(self, now_us: int) -> None:
        """Retry what is not yet so (streams, GUIDED, armed), refresh the setpoint."""
        if not self.alive(now_us):
            return
        if now_us >= self._next_try_us:
            if not self._interval_acked:
                self._command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                              1e6 / self.gcs.cfg.position_rate_hz)
            if self.mode != GUIDED:
                self._command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
            elif not self.armed:
                self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self._next_try_us = now_us + int(self.gcs.cfg.command_retry_s * 1e6)
        self._maybe_setpoint(now_us)

    def due_us(self) -> int:
        """The earliest sim time at which `step` may do anything: its next retry, or its
        next setpoint refresh while it holds a velocity and is ready; never before its first
        heartbeat. Until then `step` does nothing, so its link need not call it."""
        if self.last_heartbeat_us < 0:
            return NEVER_US
        if self._velocity is not None and self._next_setpoint_us < self._next_try_us and self.ready:
            return self._next_setpoint_us
        return self._next_try_us

    def quiet_until_us(self, now_us: int) -> int:
        """The earliest sim time after `now_us` at which this vehicle may send, whatever it
        hears until then from a boat that stays as it is (heartbeats of the same mode and
        arming, positions, acks, texts; a boat that changes is the caller's to notice):
        - its next retry while a command is still owed (streams not acknowledged - on a
          lossy radio an ack can take many tries -, not GUIDED or not armed);
        - else its next retry or the next heartbeat its radio can bring, whichever is later:
          over a delayed radio, a heartbeat sent before the boat changed back can still
          say it left GUIDED, and a retry follows it;
        - its next setpoint refresh while it holds a velocity;
        - never past the moment it would be given up for dead (a heartbeat heard after that
          brings it back, and it asks for its streams at once).
        While it is dead, until its next heartbeat can come (`GcsLink.heartbeat_by_us`); the
        next microsecond while it holds a velocity it cannot yet send (hearing it ready
        sends one at once)."""
        heartbeat_us = self.gcs.heartbeat_by_us(self.sysid, now_us)  # None: heard the tick it is sent
        if not self.alive(now_us):
            return now_us + 1 if heartbeat_us is None else heartbeat_us
        if self._velocity is not None and not self.ready:
            return now_us + 1
        until = self.dead_at_us
        if not (self._interval_acked and self.mode == GUIDED and self.armed):
            until = min(until, max(now_us + 1, self._next_try_us))
        elif heartbeat_us is not None:
            until = min(until, max(self._next_try_us, heartbeat_us))
        if self._velocity is not None:
            until = min(until, max(now_us + 1, self._next_setpoint_us))
        return until

    def _command(self, command: int, p1: float = 0.0, p2: float = 0.0) -> None:
        self.counters.commands_sent += 1
        self.gcs.send(M.MAVLink_command_long_message(self.sysid, self.compid, command, 0, p1, p2, 0, 0, 0, 0, 0))

    def _maybe_setpoint(self, now_us: int) -> None:
        if self._velocity is None or not self.ready or now_us < self._next_setpoint_us:
            return
        vn, ve = self._velocity
        gcs = self.gcs
        gcs.link.send(velocity_setpoint_frame(gcs.encoder, (now_us // 1000) & 0xFFFFFFFF, self.sysid, self.compid,
                                              vn, ve))
        self.counters.setpoints_sent += 1
        self._next_setpoint_us = now_us + int(self.gcs.cfg.setpoint_refresh_s * 1e6)


_SETPOINT = M.MAVLink_set_position_target_local_ned_message


def velocity_setpoint_frame(encoder: MavlinkEncoder, time_boot_ms: int, target_system: int, target_component: int,
                            vn_mps: float, ve_mps: float) -> bytes:
    """The frame of a velocity-only SET_POSITION_TARGET_LOCAL_NED (`MAV_FRAME_LOCAL_NED`,
    type_mask 3527, m/s) from `encoder`, byte for byte what `encoder.encode` of its pymavlink
    message makes (the message's own struct, in wire order), without building the message:
    the planners stream one a boat every refresh."""
    return encoder.encode_payload(_SETPOINT.id, _SETPOINT.crc_extra, _SETPOINT.unpacker.pack(
        time_boot_ms, 0, 0, 0, vn_mps, ve_mps, 0, 0, 0, 0, 0, 0, VELOCITY_ONLY_MASK, target_system, target_component,
        M.MAV_FRAME_LOCAL_NED))


class GcsLink:
    """The planner's end of one MAVLink link; vehicles appear as they heartbeat."""

    def __init__(self, link: MavlinkLink, plane: LocalTangentPlane, cfg: GcsConfig = DEFAULT_GCS,
                 name: str = "") -> None:
        self.link = link
        self.plane = plane
        self.cfg = cfg
        self.name = name or link.name
        self.encoder = MavlinkEncoder(cfg.sysid, cfg.compid)
        self.vehicles: dict[int, MavlinkVehicle] = {}
        self.decode_errors = 0
        self._next_heartbeat_us = 0
        self._due_us = 0  # the earliest time `tick` may do anything (see `tick`)
        #: An in-process transport nobody else watches tells when input arrives on it
        #: (`on_input`): `step_links` then reads this link only after it did, or when
        #: something of it is due. Any other transport is read at every step.
        transport = link.transport
        self._told = getattr(transport, "on_input", False) is None
        self._input = True  # input may be waiting (what a link that is not told always is)
        if self._told:
            transport.on_input = self._heard

    def _heard(self) -> None:
        self._input = True

    def send(self, msg) -> None:
        self.link.send(self.encoder.encode(msg))

    def step(self, now_us: int) -> None:
        """Read the link, heartbeat at 1 Hz, let each vehicle retry and refresh."""
        step_links([self], now_us)

    def tick(self, now_us: int) -> None:
        """The rest of a step once the tick's frames are handled (`step_links`): heartbeat at
        1 Hz, let each vehicle retry and refresh. Only what is due is touched: the link
        keeps the earliest time anything of it is due (its heartbeat, its vehicles'
        `due_us`), brought forward by whatever can change that (frames heard, a command)."""
        if now_us < self._due_us:
            return
        if now_us >= self._next_heartbeat_us:
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  M.MAV_STATE_ACTIVE, 3))
            self._next_heartbeat_us = now_us + HEARTBEAT_PERIOD_US
        due = self._next_heartbeat_us
        for v in self.vehicles.values():
            t = v.due_us()
            if now_us >= t:
                v.step(now_us)
                t = v.due_us()
            if t < due:
                due = t
        self._due_us = due

    def wake(self, at_us: int) -> None:
        """Something of this link may be due at `at_us` (a vehicle was commanded)."""
        if at_us < self._due_us:
            self._due_us = at_us

    def quiet_until_us(self, now_us: int) -> int:
        """The earliest sim time after `now_us` at which this link may send (its heartbeat
        or a vehicle's; see `MavlinkVehicle.quiet_until_us`); the next microsecond while it
        knows no vehicle (a first heartbeat is answered at once)."""
        if not self.vehicles:
            return now_us + 1
        return min(self._next_heartbeat_us, *(v.quiet_until_us(now_us) for v in self.vehicles.values()))

    def heartbeat_by_us(self, sysid: int, now_us: int) -> int | None:
        """The earliest sim time after `now_us` at which a heartbeat from `sysid` can reach
        this link, when its transport can tell (an emulated radio,
        `EmulatedTransport.next_arrival_us`); None when a heartbeat is heard the tick it is
        sent (no emulated inbound radio)."""
        arrival = getattr(self.link.transport, "next_arrival_us", None)
        if arrival is None:
            return None

        def heartbeat(raw: bytes) -> bool:  # a whole frame (what an emulated link carries)
            source = frame_source(raw)
            return source is None or source == (sysid, M.MAVLINK_MSG_ID_HEARTBEAT)  # unreadable: assume the worst
        return arrival(now_us, heartbeat)

    def receive_frames(self, frames: list, reports, now_us: int) -> None:
        """What the link brought this tick (`step_links`), in arrival order: its position
        reports come decoded and placed from `reports` (an iterator, one per
        GLOBAL_POSITION_INT frame, in order), the rest decoded here as messages. What
        they say may make a vehicle due at once, so the link ticks this time."""
        self._due_us = now_us
        for frame in frames:
            if frame.msgid == GLOBAL_POSITION_INT:
                report = next(reports)
                v = self.vehicles.get(frame.sysid)
                if v is not None and frame.compid == v.compid:
                    v.place(*report, now_us)
                continue
            try:
                msg = decode(frame)
            except Exception:  # a checked frame pymavlink cannot build: count, drop
                self.decode_errors += 1
                continue
            v = self.vehicles.get(frame.sysid)
            if v is None:
                if msg.get_type() != "HEARTBEAT" or msg.type not in VEHICLE_TYPES:
                    continue
                v = self.vehicles[frame.sysid] = MavlinkVehicle(self, frame.sysid, frame.compid)
                log.info("%s: boat sysid %d joined", self.name, frame.sysid)
            if frame.compid == v.compid:
                v.handle(msg, now_us)

    def restart(self) -> None:
        """The GCS process started again: it heartbeats at once and re-learns every vehicle."""
        self._next_heartbeat_us = self._due_us = 0
        for v in self.vehicles.values():
            v.forget()

    def close(self) -> None:
        self.link.close()


def step_links(links: list[GcsLink], now_us: int, table_min_chunks: int = TABLE_MIN_CHUNKS) -> None:
    """Step the links of one planner at `now_us`, each as `GcsLink.step` would, with what
    they all received this tick read first (`read_links`: many links split in one frame
    table): the position reports (most of the traffic) of every link decoded in one batch
    and placed in the fleet frame in one call per plane, then each link's frames handled in
    arrival order, its heartbeat and its vehicles stepped. A link with nothing to read and
    nothing due (told of input by its transport, `GcsLink._told`) is left out: stepping it
    would read nothing and tick nothing."""
    links = [link for link in links if link._input or now_us >= link._due_us]
    if not links:
        return
    reads = read_links([link.link for link in links], table_min_chunks)  # many links: one frame table
    for link in links:  # what came is read (a link holding frames back past its cap stays to be read)
        if link._told and link.link.admit_frames is None:
            link._input = False
    received = [[f for _peer, f in reads.frames(k) if f.msgid in HANDLED] for k in range(len(links))]
    positions = [(k, f) for k, frames in enumerate(received) for f in frames if f.msgid == GLOBAL_POSITION_INT]
    reports: list = []
    if positions:
        cols = decode_rows([f for _, f in positions])
        north = np.empty(len(positions))
        east = np.empty(len(positions))
        owner = np.fromiter((k for k, _ in positions), dtype=np.intp, count=len(positions))
        planes: dict[int, LocalTangentPlane] = {}
        for link in links:
            planes.setdefault(id(link.plane), link.plane)
        for key, plane in planes.items():
            rows = slice(None) if len(planes) == 1 else np.isin(
                owner, [k for k, link in enumerate(links) if id(link.plane) == key])
            north[rows], east[rows] = plane.latlon_e7_to_ned(cols["lat"][rows], cols["lon"][rows])
        reports = list(zip(north, east, cols["vx"].tolist(), cols["vy"].tolist(), cols["hdg"].tolist()))
    taken = iter(reports)
    for link, frames in zip(links, received):
        if frames:
            link.receive_frames(frames, taken, now_us)
        link.tick(now_us)
