"""One simulated ArduPilot Rover (boat frame) autopilot: its modes, arming, navigation
targets (GUIDED, AUTO missions, RTL) and links, composed with its MAVLink microservices.

Each microservice (commands, GUIDED setpoints, parameters, missions, stream rates, signing,
FTP, failsafes) is a class of `autopilot_sim.services` that sees this boat through the narrow
`services.vehicle.Vehicle` interface; `receive` routes each message id to the service that
handles it. Behaviour follows Rover's sources (`Rover/GCS_MAVLink_Rover.cpp`, `mode.cpp`,
`mode_guided.cpp`, `mode_auto.cpp`); `docs/autopilot.md` lists what is matched and what is not.
The boat's physics live in the shared `Fleet` arrays at `index`; this class only decides the
navigation target and talks MAVLink.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim import telemetry
from autopilot_sim.battery import UNKNOWN_CAPACITY_MAH
from autopilot_sim.control import TargetKind
from autopilot_sim.fleet import Fleet
from autopilot_sim.mission import Mission
from autopilot_sim.modes import AUTOPILOT_MODES, POSITION_MODES, SUPPORTED_MODES, RoverMode
from autopilot_sim.params import SIM_HULL_PARAMS, ParamTable, build_specs
from autopilot_sim.port import Port
from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.services.commands import CommandService
from autopilot_sim.services.failsafes import BatteryFailsafeHandler, EkfFailsafe, GcsFailsafe
from autopilot_sim.services.file_transfer import FileTransfer
from autopilot_sim.services.guided import GuidedSetpoints, plain_velocity_rows, velocity_courses
from autopilot_sim.services.mission_protocol import MissionProtocol
from autopilot_sim.services.parameters import ParamProtocol
from autopilot_sim.services.signing import Signing
from autopilot_sim.services.stream_config import StreamConfig
from autopilot_sim.services.timesync import TimeSync
from autopilot_sim.services.vehicle import BoatCounters, Service
from autopilot_sim.servo import SERVO_OUTPUTS, SETTABLE_FUNCTIONS, RepeatServo
from bridge.geodesy import LocalTangentPlane
from bridge.mavlink_codec import Frame, MavlinkEncoder
from bridge.mavlink_link import MavlinkLink
from bridge.transport import PeerId

AUTOPILOT_COMPID = M.MAV_COMP_ID_AUTOPILOT1
#: `AR_WPNAV_SPEED_MIN`: `AR_WPNav::set_speed_max` refuses slower speeds (m/s).
WPNAV_SPEED_MIN_MPS = 0.05
#: The services of a boat that serve messages or commands: the boat's attribute holding
#: each, and its class.
_ROUTED: tuple[tuple[str, type[Service]], ...] = (
    ("signing", Signing), ("stream_config", StreamConfig), ("param_protocol", ParamProtocol),
    ("mission_protocol", MissionProtocol), ("commands", CommandService),
    ("setpoints", GuidedSetpoints), ("file_transfer", FileTransfer), ("gcs_failsafe", GcsFailsafe),
    ("timesync", TimeSync))


def _routes(tables: Iterable[tuple[str, dict[int, Callable]]]) -> dict[int, tuple[str, Callable]]:
    """Id -> (the attribute of the service that serves it, its function), from each routed
    service's (attribute, table); an id two services claim is an error."""
    routes: dict[int, tuple[str, Callable]] = {}
    for name, table in tables:
        for key, function in table.items():
            if key in routes:
                raise ValueError(f"id {key} is served by both {routes[key][0]} and {name}")
            routes[key] = (name, function)
    return routes


#: Message id -> its service and handler, and command id -> its service and function: one
#: table each for every boat, built once.
_ROUTES = _routes((name, cls.HANDLERS) for name, cls in _ROUTED)
_COMMAND_ROUTES = _routes((name, cls.COMMANDS) for name, cls in _ROUTED)


class RoverAutopilot:
    """Boat `index` of `fleet`, system id `sysid`: the `Vehicle` its services see."""

    def __init__(self, index: int, sysid: int, fleet: Fleet, plane: LocalTangentPlane,
                 boat: BoatConfig, fleet_cfg: FleetConfig) -> None:
        self.index = index
        self.sysid = sysid
        self.fleet = fleet
        self.plane = plane
        self.epoch_unix_s = fleet_cfg.epoch_unix_s
        #: The GPS velocity noise (per axis, m/s): GPS_RAW_INT's speed accuracy.
        self.gps_velocity_sigma_mps = fleet_cfg.gps.velocity_sigma_mps
        hull = boat.hull_params()
        self.params = ParamTable(
            build_specs(sysid, {a: getattr(hull, a) for a in SIM_HULL_PARAMS.values()},
                        fleet_cfg.gps.noise_sigma_m, fleet_cfg.gps.rate_hz,
                        fleet.dyn.model_of(index).param_defaults),
            fleet_cfg.param_spelling)
        for name, value in {**fleet_cfg.params, **boat.params}.items():  # bounded by the configs
            self.params.set_default(name, value)
        self.sysid = int(self.params.get("SYSID_THISMAV"))
        self.position_ready_us = int(boat.position_ready_s * 1e6)
        self.origin_n_m = self.home_n_m = float(fleet.dyn.north_m[index])
        self.origin_e_m = self.home_e_m = float(fleet.dyn.east_m[index])
        self.home_alt_mm = int(round(plane.origin_alt_m * 1000))
        self.position_ready_delay_us = self.position_ready_us
        self.mission = Mission()
        self.counters = BoatCounters()
        #: A boat whose autopilot failed (`SitlHost._contain`) streams nothing.
        self.silent = False
        #: Fault injection (`usv_swarm.faults`): with its power off the boat runs nothing;
        #: with its radio's transmitter down it sends nothing, with its receiver down it hears
        #: nothing (its input is drained and dropped).
        self.powered = True
        self.radio_tx = True
        self.radio_rx = True
        self.ports: list[Port] = []
        self.now_us = 0
        self.signing = Signing(self)
        self.stream_config = StreamConfig(self)
        self.param_protocol = ParamProtocol(self)
        self.mission_protocol = MissionProtocol(self)
        self.commands = CommandService(self)
        self.setpoints = GuidedSetpoints(self)
        self.file_transfer = FileTransfer(self, self.param_protocol.ftp_rows, self.mission_protocol.ftp_mission)
        self.gcs_failsafe = GcsFailsafe(self)
        self.timesync = TimeSync(self)
        self.ekf_failsafe = EkfFailsafe(self)
        self.battery_failsafe = BatteryFailsafeHandler(self, fleet.battery, index)
        if boat.signing_key_hex:
            self.signing.set_key(bytes.fromhex(boat.signing_key_hex), 0)
        self._text_id = 0
        self._start()

    def _start(self) -> None:
        """The state the vehicle starts with: MANUAL, disarmed, motors off. Parameters and
        the mission live in storage and are not touched."""
        self.mode = RoverMode.MANUAL
        self.armed = False
        self.fleet.armed[self.index] = False
        # GUIDED heading/turn-rate target freshness.
        self.guided_attitude_target = False
        self.guided_last_us = 0
        self.nav_speed_mps: float | None = None
        #: Outputs DO_SET_SERVO set (output 1..16 -> PWM us); a boot clears them.
        self.servo_pwm: dict[int, int] = {}
        #: DO_REPEAT_SERVO in progress (one at a time, as `AP_ServoRelayEvents`), or None.
        self.servo_repeat: RepeatServo | None = None
        self._auto_done = False
        # Start of the current waypoint leg (NAV_CONTROLLER_OUTPUT's crosstrack error).
        self.leg_origin_n_m, self.leg_origin_e_m = self.origin_n_m, self.origin_e_m
        self.set_reversed(False)
        self.apply_params()
        self._set_target(TargetKind.MOTORS_OFF)

    # ---------------------------------------------------------------- power (fault injection)

    @property
    def transmitting(self) -> bool:
        """Whether anything the boat sends goes out (powered, radio transmitting, not failed)."""
        return self.powered and self.radio_tx and not self.silent

    def power_off(self) -> None:
        """The autopilot loses power (the first half of a reboot): the motors stop, and it
        runs, sends and hears nothing until `boot`."""
        self.disarm(announce=False)
        self._set_target(TargetKind.MOTORS_OFF)
        self.powered = False

    def boot(self, now_us: int) -> None:
        """Power on again, as ArduPilot boots: parameters, mission and signing key kept (they
        are in storage), everything else as at start (`_start`): no FTP session, no upload,
        no GCS seen, no failsafe, stream rates back to their SRn_* defaults; and the EKF
        origin and home set where the boat is once its position is ready again,
        `position_ready_s` after boot."""
        self.now_us = now_us
        self.powered = True
        n, e = self.estimate_ne()
        self.origin_n_m = self.home_n_m = n
        self.origin_e_m = self.home_e_m = e
        self.position_ready_us = now_us + self.position_ready_delay_us
        self._start()
        for service in (self.file_transfer, self.mission_protocol, self.gcs_failsafe,
                        self.ekf_failsafe, self.battery_failsafe, self.stream_config):
            service.restart()

    # ---------------------------------------------------------------- links and sending

    def add_port(self, link: MavlinkLink, channel: int) -> Port:
        """Serve MAVLink on `link` as stream channel `channel` (0..3, `SRn_*`)."""
        enc = MavlinkEncoder(self.sysid, AUTOPILOT_COMPID, self.signing.key, self.signing.clock)
        port = Port(link, channel, enc)
        self.ports.append(port)
        self.stream_config.reschedule(port)
        return port

    def send(self, port: Port, msg, peer: PeerId | None = None, droppable: bool = False) -> None:
        """Send `msg` on `port` (to `peer`, or all); `droppable` marks streamed telemetry,
        which a peer whose output is backed up does not get (`MavlinkLink.send`)."""
        if self.transmitting:
            port.link.send(port.encoder.encode(msg), peer, droppable)

    def broadcast(self, msg) -> None:
        for port in self.ports:
            self.send(port, msg)

    def _servo_free(self, output: int) -> bool:
        """An output DO_SET_SERVO / DO_REPEAT_SERVO may drive (else the text, as ArduPilot)."""
        if not 1 <= output <= SERVO_OUTPUTS:
            return False
        if int(self.params.get(f"SERVO{output}_FUNCTION")) not in SETTABLE_FUNCTIONS:
            self.send_text(M.MAV_SEVERITY_INFO, f"ServoRelayEvent: Channel {output} is already in use")
            return False
        return True

    def set_servo(self, output: int, pwm: int) -> bool:
        if not self._servo_free(output):
            return False
        if self.servo_repeat is not None and self.servo_repeat.output == output:
            self.servo_repeat = None  # a set cancels the repeat on its output
        self.servo_pwm[output] = pwm & 0xFFFF  # the handler's uint16_t
        return True

    def repeat_servo(self, output: int, pwm: int, cycles: float, cycle_s: float) -> bool:
        if not self._servo_free(output):
            return False
        count = ((int(cycles) + 0x8000) & 0xFFFF) - 0x8000  # the handler's int16_t
        cycle_ms = int(cycle_s * 1000) & 0xFFFF  # and its uint16_t milliseconds
        self.servo_repeat = RepeatServo(output, pwm & 0xFFFF, count * 2, cycle_ms // 2 * 1000)
        self._step_servo_repeat()
        return True

    def _step_servo_repeat(self) -> None:
        rep = self.servo_repeat
        if rep is None:
            return
        value = rep.step(self.now_us, int(self.params.get(f"SERVO{rep.output}_TRIM")))
        if value is not None:
            self.servo_pwm[rep.output] = value
        if rep.due_us() is None:
            self.servo_repeat = None

    def send_banner(self, port: Port) -> None:
        for text in telemetry.banner(self.sysid):
            self.send(port, M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, text.encode()))

    def send_text(self, severity: int, text: str) -> None:
        """STATUSTEXT to every link, as ArduPilot's `GCS_SEND_TEXT`. Texts longer than 50
        bytes go as MAVLink 2 chunks (same non-zero `id`, `chunk_seq` 0, 1, ...)."""
        raw = text.encode()
        if len(raw) <= 50:
            self.broadcast(M.MAVLink_statustext_message(severity, raw))
            return
        self._text_id = self._text_id % 65535 + 1
        for seq, start in enumerate(range(0, len(raw), 50)):
            self.broadcast(M.MAVLink_statustext_message(severity, raw[start:start + 50],
                                                        self._text_id, seq))

    def ack(self, port: Port, peer: PeerId, msg, command: int, result: int) -> None:
        self.send(port, M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()), peer)

    def message(self, msgid: int):
        """Telemetry message `msgid` as it stands now (None when the boat would send nothing);
        KeyError for a message it cannot build."""
        return telemetry.BUILDERS[msgid](self, self.now_us)

    # ---------------------------------------------------------------- state helpers

    def position_ready(self, now_us: int | None = None) -> bool:
        """The position estimate is usable: the boot's wait is over and the GPS has a fix."""
        return (self.now_us if now_us is None else now_us) >= self.position_ready_us \
            and bool(self.fleet.gps_ok[self.index])

    def _set_target(self, kind: TargetKind, **values: float) -> None:
        ctl, i = self.fleet.ctl, self.index
        if kind == TargetKind.WAYPOINT:
            self.leg_origin_n_m, self.leg_origin_e_m = self.estimate_ne()
        ctl.kind[i] = kind
        for name, v in values.items():
            getattr(ctl, name)[i] = v

    def desired_location_ne(self) -> tuple[float, float] | None:
        """Where the mode is driving to (Rover's `get_desired_location`), fleet NE m; None
        without a destination (velocity or heading targets, MANUAL, HOLD)."""
        ctl, i = self.fleet.ctl, self.index
        if self.mode in (RoverMode.MANUAL, RoverMode.HOLD) or \
                int(ctl.kind[i]) not in (TargetKind.WAYPOINT, TargetKind.LOITER):
            return None
        return float(ctl.point_n_m[i]), float(ctl.point_e_m[i])

    def crosstrack_m(self) -> float:
        """Signed distance (m) of the estimate from the leg origin -> destination line,
        + when the boat is right of it; 0 on a leg too short to have a direction."""
        ctl, i = self.fleet.ctl, self.index
        tn, te = float(ctl.point_n_m[i]) - self.leg_origin_n_m, float(ctl.point_e_m[i]) - self.leg_origin_e_m
        length = math.hypot(tn, te)
        if length < 1e-3:
            return 0.0
        n, e = self.estimate_ne()
        return (tn * (e - self.leg_origin_e_m) - te * (n - self.leg_origin_n_m)) / length

    def estimate_ne(self) -> tuple[float, float]:
        """The position estimate (fleet NE m)."""
        return float(self.fleet.est_n_m[self.index]), float(self.fleet.est_e_m[self.index])

    @property
    def yaw_rad(self) -> float:
        """Heading, rad from north, clockwise."""
        return float(self.fleet.dyn.yaw_rad[self.index])

    @property
    def max_speed_mps(self) -> float:
        """The hull's top speed."""
        return float(self.fleet.dyn.max_speed_mps[self.index])

    def _loiter_here(self) -> None:
        """Boats stop by loitering at their stopping point (`Mode::stop_vehicle`)."""
        f, i = self.fleet, self.index
        n, e = self.estimate_ne()
        u = float(f.dyn.surge_mps[i])
        accel = max(float(f.ctl.accel_max_mps2[i]), 0.1)
        stop_m = u * abs(u) / (2 * accel)
        yaw = float(f.dyn.yaw_rad[i])
        self._set_target(TargetKind.LOITER, point_n_m=n + stop_m * math.cos(yaw),
                         point_e_m=e + stop_m * math.sin(yaw))

    def speed_default_mps(self) -> float:
        """WP_SPEED, or CRUISE_SPEED when WP_SPEED is 0: the speed GUIDED velocities are held to."""
        wp = self.params.get("WP_SPEED")
        return wp if wp > 0 else self.params.get("CRUISE_SPEED")

    def apply_params(self) -> None:
        """Mirror parameters into the controllers and hull at once (a set takes effect now)."""
        p, f, i = self.params, self.fleet, self.index
        ctl, dyn = f.ctl, f.dyn
        ctl.speed_max_mps[i] = self.speed_default_mps() if self.nav_speed_mps is None else self.nav_speed_mps
        ctl.accel_max_mps2[i] = max(p.get("ATC_ACCEL_MAX"), 0.05)
        ctl.heading_p[i] = p.get("ATC_STR_ANG_P")
        ctl.turn_rate_max_rps[i] = math.radians(max(p.get("ATC_STR_RAT_MAX"), 1.0))
        ctl.turn_accel_max_rps2[i] = math.radians(max(p.get("ATC_STR_ACC_MAX"), 0.0))
        ctl.speed_p[i] = p.get("ATC_SPEED_P")
        ctl.speed_i[i] = p.get("ATC_SPEED_I")
        ctl.wp_radius_m[i] = max(p.get("WP_RADIUS"), 0.1)
        ctl.loiter_radius_m[i] = max(p.get("LOIT_RADIUS"), 0.1)
        for name in SIM_HULL_PARAMS:
            dyn.set_param(i, name, p.get(name))
        f.set_gps(i, sigma_m=p.get("SIM_GPS_NOISE"), rate_hz=p.get("SIM_GPS_HZ"))
        bat = f.battery
        capacity = p.get("BATT_CAPACITY")
        bat.capacity_known[i] = capacity > UNKNOWN_CAPACITY_MAH
        if bat.capacity_known[i]:  # an unknown capacity leaves the simulated pack as it is
            bat.capacity_mah[i] = capacity
        bat.full_voltage_v[i] = max(p.get("SIM_BATT_VOLTAGE"), 0.1)
        bat.max_current_a[i] = max(p.get("SIM_BATT_AMP_MAX"), 0.0)
        bat.resistance_ohm[i] = max(p.get("SIM_BATT_RES"), 0.0)
        new_sysid = int(p.get("SYSID_THISMAV"))
        if 1 <= new_sysid <= 255:
            self.sysid = new_sysid
            for port in self.ports:
                port.encoder.sysid = new_sysid
        for port in self.ports:
            self.stream_config.reschedule(port)

    # ---------------------------------------------------------------- modes, arming, targets

    def set_mode(self, mode_number: int) -> bool:
        """Change mode as Rover's `set_mode` does; False (with STATUSTEXT) if refused."""
        try:
            mode = RoverMode(mode_number)
        except ValueError:
            self.send_text(M.MAV_SEVERITY_WARNING, f"No such mode {mode_number}")
            return False
        if mode == self.mode:
            return True
        if mode not in SUPPORTED_MODES:
            self.send_text(M.MAV_SEVERITY_WARNING, f"Mode {mode.name} not supported by this boat")
            return False
        # Mode::enter skips its position check while disarmed (arming then needs it)
        if mode in POSITION_MODES and self.armed and not self.position_ready():
            self.send_text(M.MAV_SEVERITY_WARNING, "Flight mode change failed: requires position")
            return False
        if mode == RoverMode.AUTO and not self.mission.has_navigation():
            self.send_text(M.MAV_SEVERITY_WARNING, "Flight mode change failed: no mission")
            return False
        self.mode = mode
        self.guided_attitude_target = False
        self.nav_speed_mps = None
        if mode in AUTOPILOT_MODES and mode != RoverMode.AUTO:  # `Mode::init_reversed_flag`: AUTO resumes its
            self.set_reversed(False)                          # mission (MIS_RESTART 0) and keeps it
        self.apply_params()
        if mode in (RoverMode.MANUAL, RoverMode.HOLD):
            self._set_target(TargetKind.MOTORS_OFF)
        elif mode in (RoverMode.LOITER, RoverMode.GUIDED):
            self._loiter_here()
        elif mode == RoverMode.RTL:
            speed = self.params.get("RTL_SPEED")
            if speed > 0:
                self.fleet.ctl.speed_max_mps[self.index] = speed
            self._set_target(TargetKind.WAYPOINT, point_n_m=self.home_n_m, point_e_m=self.home_e_m)
        elif mode == RoverMode.AUTO:
            if self.mission.current_seq < 1 or self.mission.current_seq >= len(self.mission.items):
                self.mission.current_seq = 1
            self._auto_done = False
            self._auto_start_item()
        self.broadcast(self.message(M.MAVLINK_MSG_ID_HEARTBEAT))
        return True

    def arm(self, force: bool) -> tuple[bool, str]:
        """Arm, announced "Throttle armed" as `AP_Arming::arm` does; (False, why) if a
        pre-arm check fails (none when `force`d)."""
        if self.armed:
            return True, ""
        why = None if force else self.prearm_failure()
        if why is not None:
            return False, why
        self.armed = True
        self.fleet.armed[self.index] = True
        self.fleet.updates.wake(self.index)  # armed before the estimate is ready: the EKF check counts
        self.send_text(M.MAV_SEVERITY_INFO, "Throttle armed")
        return True, ""

    def prearm_failure(self) -> str | None:
        """The first pre-arm check that fails (its "PreArm: ..." text), None if all pass
        (none run with `ARMING_CHECK` 0)."""
        if self.params.get("ARMING_CHECK") != 0 and not self.position_ready():
            return "PreArm: AHRS: waiting for home"
        return None

    def disarm(self, announce: bool = True) -> None:
        """Disarm; "Throttle disarmed" as `AP_Arming::disarm` says, unless the boat is losing
        power or stopping on an internal error (`announce` False)."""
        if self.armed and announce:
            self.send_text(M.MAV_SEVERITY_INFO, "Throttle disarmed")
        self.armed = False
        self.fleet.armed[self.index] = False

    def takes_speed(self, speed_mps: float) -> bool:
        if speed_mps < WPNAV_SPEED_MIN_MPS:
            return False
        kind = int(self.fleet.ctl.kind[self.index])
        return self.mode == RoverMode.RTL or (self.mode == RoverMode.AUTO and kind != TargetKind.LOITER) \
            or (self.mode == RoverMode.GUIDED and kind == TargetKind.WAYPOINT)

    def set_nav_speed(self, speed_mps: float) -> None:
        """Drive at `speed_mps` until the next mode change (DO_CHANGE_SPEED)."""
        self.nav_speed_mps = speed_mps
        self.fleet.ctl.speed_max_mps[self.index] = speed_mps

    def set_reversed(self, reversed_: bool) -> None:
        """`Mode::set_reversed`: waypoint navigation (`AR_WPNav`) backs up, stern first, or
        drives ahead again. A setting of the navigator: entering an autopilot mode clears it
        (`Mode::init_reversed_flag`), but for AUTO, which resumes its mission and keeps it;
        MANUAL and HOLD keep it; a boot clears it. Velocity, heading and loiter targets are
        not waypoint navigation and do not change."""
        self.fleet.ctl.reversed[self.index] = reversed_

    # GUIDED targets from the GCS, as `ModeGuided::set_desired_*`: a heading or turn rate with
    # a speed must be refreshed within GUID_TIMEOUT (`update`), a location need not.

    def guide_to_location(self, north_m: float, east_m: float) -> None:
        self.guided_attitude_target = False
        self._set_target(TargetKind.WAYPOINT, point_n_m=north_m, point_e_m=east_m)

    def guide_heading_and_speed(self, heading_rad: float, speed_mps: float) -> None:
        self._set_target(TargetKind.HEADING_SPEED, heading_rad=heading_rad, speed_mps=speed_mps)
        self.guided_attitude_target = True
        self.guided_last_us = self.now_us
        self.fleet.updates.guided(self.index, self.now_us)

    def guide_turn_rate_and_speed(self, turn_rate_rps: float, speed_mps: float) -> None:
        self._set_target(TargetKind.TURN_RATE_SPEED, turn_rate_rps=turn_rate_rps, speed_mps=speed_mps)
        self.guided_attitude_target = True
        self.guided_last_us = self.now_us
        self.fleet.updates.guided(self.index, self.now_us)

    # ---------------------------------------------------------------- AUTO

    def restart_mission_item(self) -> None:
        """The current mission item was moved: AUTO starts it afresh (other modes start it
        when AUTO is entered)."""
        if self.mode == RoverMode.AUTO:
            self._auto_done = False
            self._auto_start_item()

    def _auto_start_item(self) -> None:
        """Begin the current item, running non-navigation items at once."""
        items = self.mission.items
        while self.mission.current_seq < len(items):
            it = items[self.mission.current_seq]
            if it.command == M.MAV_CMD_NAV_WAYPOINT:
                n, e = self.plane.latlon_e7_to_ned(it.x, it.y)
                self._set_target(TargetKind.WAYPOINT, point_n_m=float(n), point_e_m=float(e))
                return
            if it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._set_target(TargetKind.WAYPOINT, point_n_m=self.home_n_m, point_e_m=self.home_e_m)
                return
            if it.command == M.MAV_CMD_NAV_LOITER_UNLIM:
                n, e = self.plane.latlon_e7_to_ned(it.x, it.y)
                self._set_target(TargetKind.LOITER, point_n_m=float(n), point_e_m=float(e))
                return
            if it.command == M.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                self.set_nav_speed(it.param2)
            elif it.command == M.MAV_CMD_DO_SET_SERVO:
                self.set_servo(int(it.param1), int(it.param2))
            elif it.command == M.MAV_CMD_DO_REPEAT_SERVO:
                self.repeat_servo(int(it.param1), int(it.param2), it.param3, it.param4)
            elif it.command == M.MAV_CMD_DO_SET_REVERSE:  # `ModeAuto::do_set_reverse`
                self.set_reversed(it.param1 == 1)
            self.mission.current_seq += 1
        self._mission_complete()

    def _mission_complete(self) -> None:
        self._auto_done = True
        self.send_text(M.MAV_SEVERITY_INFO, "Mission Complete")
        behave = int(self.params.get("MIS_DONE_BEHAVE"))
        self.set_mode(RoverMode.LOITER if behave == 1 else
                      RoverMode.MANUAL if behave == 3 else RoverMode.HOLD)

    # ---------------------------------------------------------------- receiving

    def receive(self, port: Port, peer: PeerId, frame: Frame, msg, now_us: int) -> None:
        """Handle one decoded message that arrived on `port` from `peer`. Whatever it changes,
        the 10 Hz loop looks at the boat again at its next tick."""
        self.now_us = now_us
        self.fleet.updates.wake(self.index)
        signing = self.signing
        if signing.verifier is not None and not signing.accepts(port, frame):
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.counters.foreign_target += 1
            return
        tcomp = getattr(msg, "target_component", None)
        if tcomp is not None and tcomp not in (0, AUTOPILOT_COMPID):
            self.counters.foreign_target += 1
            return
        route = _ROUTES.get(frame.msgid)
        if route is not None:
            service, handle = route
            handle(getattr(self, service), port, peer, msg)

    def run_command(self, port: Port, peer: PeerId, msg) -> int:
        """Run COMMAND_LONG / COMMAND_INT `msg` by the service that serves its command id:
        MAV_RESULT (UNSUPPORTED if none does)."""
        route = _COMMAND_ROUTES.get(msg.command)
        if route is None:
            return M.MAV_RESULT_UNSUPPORTED
        service, run = route
        return run(getattr(self, service), port, peer, msg)

    # ---------------------------------------------------------------- the 10 Hz loop

    def update(self, now_us: int) -> None:
        """Rover's slower loops (10 Hz here): guided timeout, arrivals, failsafe, uploads."""
        self.now_us = now_us
        ctl, i = self.fleet.ctl, self.index
        if self.mode == RoverMode.GUIDED:
            if self.guided_attitude_target:
                timeout_s = self.params.get("GUID_TIMEOUT")
                if now_us - self.guided_last_us > timeout_s * 1e6:
                    self.guided_attitude_target = False
                    self.counters.guided_timeouts += 1
                    self.send_text(M.MAV_SEVERITY_WARNING,
                                   f"target not received last {timeout_s:g}secs, stopping")
                    self._loiter_here()
            elif ctl.kind[i] == TargetKind.WAYPOINT and ctl.arrived[i]:
                self._loiter_here()
        elif self.mode == RoverMode.RTL and ctl.kind[i] == TargetKind.WAYPOINT and ctl.arrived[i]:
            self._set_target(TargetKind.LOITER, point_n_m=self.home_n_m, point_e_m=self.home_e_m)
        elif self.mode == RoverMode.AUTO and not self._auto_done and ctl.arrived[i] \
                and ctl.kind[i] == TargetKind.WAYPOINT:
            seq = self.mission.current_seq
            n, e = self.estimate_ne()
            dist = math.hypot(float(ctl.point_n_m[i]) - n, float(ctl.point_e_m[i]) - e)
            self.broadcast(M.MAVLink_mission_item_reached_message(seq))
            self.send_text(M.MAV_SEVERITY_INFO, f"Reached waypoint #{seq} dist {int(round(dist))}m")
            self.mission.current_seq += 1
            self._auto_start_item()
            self.broadcast(self.message(M.MAVLINK_MSG_ID_MISSION_CURRENT))
        self._step_servo_repeat()
        self.gcs_failsafe.check(now_us)
        self.ekf_failsafe.check(now_us)
        self.battery_failsafe.check(now_us)
        self.mission_protocol.check_upload(now_us)
        guided_timeout_us = int(self.params.get("GUID_TIMEOUT") * 1e6)
        self.fleet.updates.plan(i, self.quiet_until_us(now_us, guided_timeout_us), guided_timeout_us,
                                self.battery_failsafe.watch())

    def quiet_until_us(self, now_us: int, guided_timeout_us: int) -> int:
        """The earliest sim time at which `update` may act on its own if no message comes and
        no fleet watch fires (`UpdateSchedule.due`): a GUIDED attitude target going stale, or
        what the failsafes and the mission upload say (`now_us` while one is under way). Never
        late: early only makes the loop look once more."""
        until = min(self.gcs_failsafe.quiet_until_us(now_us), self.ekf_failsafe.quiet_until_us(now_us),
                    self.battery_failsafe.quiet_until_us(now_us), self.mission_protocol.quiet_until_us())
        if self.mode == RoverMode.GUIDED and self.guided_attitude_target:
            until = min(until, self.guided_last_us + guided_timeout_us)
        if self.servo_repeat is not None:
            until = min(until, self.servo_repeat.due_us())
        return until


SETPOINT_MSGID = M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED


def receive_setpoints(boats: list[RoverAutopilot], columns: dict[str, np.ndarray], counts: list[int],
                      now_us: int) -> list[bool]:
    """The fleet's path for what planners stream every tick: boats whose frames of this tick
    (`counts[k]` rows of the decoded `columns` for `boats[k]`, in order, every one
    SET_POSITION_TARGET_LOCAL_NED) are all plain
    velocity setpoints for them (`guided.plain_velocity_rows`, addressed to the boat or to all,
    to the autopilot or to all), while in GUIDED with a position estimate and without
    signing, take them here: decoded in one batch, and each boat given the target its
    last one makes (`guided.velocity_courses`), on the fleet's arrays at once. Each setpoint
    would replace the one before it with a target of the same kind at the same time and
    change nothing else, so the last one is what `receive` of them all, in order, leaves,
    and no other boat can tell the order. Returns which boats were taken; the rest go
    message by message."""
    if not sum(counts):
        return [False] * len(boats)
    owner = np.repeat(np.arange(len(boats)), counts)
    sysid = np.array([b.sysid for b in boats])[owner]
    plain = (plain_velocity_rows(columns)
             & ((columns["target_system"] == 0) | (columns["target_system"] == sysid))
             & ((columns["target_component"] == 0) | (columns["target_component"] == AUTOPILOT_COMPID)))
    every = np.bincount(owner, ~plain, len(boats)) == 0
    taken = [bool(ok) and b.mode == RoverMode.GUIDED and b.signing.verifier is None and b.position_ready(now_us)
             for b, ok in zip(boats, every.tolist())]
    took = [k for k, ok in enumerate(taken) if ok]
    if not took:
        return taken
    last = (np.cumsum(counts) - 1)[took]  # each taken boat's last setpoint
    chosen = [boats[k] for k in took]
    speeds, headings = velocity_courses(chosen, columns["vx"][last].tolist(), columns["vy"][last].tolist())
    idx = np.fromiter((b.index for b in chosen), dtype=np.intp, count=len(chosen))
    ctl = chosen[0].fleet.ctl
    ctl.kind[idx] = TargetKind.HEADING_SPEED
    ctl.heading_rad[idx] = headings
    ctl.speed_mps[idx] = speeds
    chosen[0].fleet.updates.guided_many(idx, now_us)
    for b in chosen:  # as `guide_heading_and_speed` leaves each boat
        b.now_us = b.guided_last_us = now_us
        b.guided_attitude_target = True
    return taken
