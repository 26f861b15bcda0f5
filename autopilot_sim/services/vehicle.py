"""What a boat's MAVLink microservices may use of it (`Vehicle`), what they serve (`Service`:
the messages and commands each handles), and the counters they keep on the boat.

A service sends through the vehicle, reads and changes the boat through these members alone,
and never reaches into another service: `RoverAutopilot` implements `Vehicle`, composes the
services and routes each message and command id to the one that handles it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from autopilot_sim.mission import Mission
from autopilot_sim.modes import RoverMode
from autopilot_sim.params import ParamTable
from autopilot_sim.port import Port
from bridge.geodesy import LocalTangentPlane
from bridge.transport import PeerId

#: Handles one received message: (the service, the port it came on, the peer that sent it,
#: the message).
Handler = Callable[[Any, Port, PeerId, Any], None]
#: Runs one COMMAND_LONG / COMMAND_INT: (the service, port, peer, the command) -> MAV_RESULT.
CommandHandler = Callable[[Any, Port, PeerId, Any], int]


@dataclass
class BoatCounters:
    """Inputs this boat refused, by reason; and the GUIDED timeouts it took."""

    foreign_target: int = 0
    bad_setpoints: int = 0
    unsigned_rejected: int = 0
    signature_failures: int = 0
    setpoints_ignored: int = 0
    commands: int = 0
    guided_timeouts: int = 0


class Vehicle(Protocol):
    """The boat as its services see it. Positions are fleet NE metres (`plane` converts),
    times sim microseconds."""

    params: ParamTable
    #: The stored mission (items, current item) that AUTO flies.
    mission: Mission
    counters: BoatCounters
    #: Its links, in the order they were added.
    ports: list[Port]
    plane: LocalTangentPlane
    sysid: int
    #: Sim time of the message or loop step being handled.
    now_us: int
    #: Unix time (s) at sim time 0: the signing clock and SYSTEM_TIME count from it.
    epoch_unix_s: float
    mode: RoverMode
    armed: bool
    home_n_m: float
    home_e_m: float
    #: Home altitude AMSL (mm).
    home_alt_mm: int
    #: The EKF origin: LOCAL_NED setpoints and reports are relative to it.
    origin_n_m: float
    origin_e_m: float

    def send(self, port: Port, msg: Any, peer: PeerId | None = None, droppable: bool = False) -> None: ...

    def broadcast(self, msg: Any) -> None:
        """`msg` on every link."""

    def send_text(self, severity: int, text: str) -> None: ...

    def takes_speed(self, speed_mps: float) -> bool:
        """Whether the mode has a speed to set to `speed_mps` (`Mode::set_desired_speed`):
        RTL, AUTO but while loitering, and GUIDED driving to a point, each through
        `AR_WPNav::set_speed_max`, which refuses less than 0.05 m/s; a loitering boat, a
        velocity or heading target, MANUAL, HOLD and LOITER have none."""

    def set_servo(self, output: int, pwm: int) -> bool:
        """`AP_ServoRelayEvents::do_set_servo`: output 1..16 to `pwm` (us) if its function
        leaves it free (`servo.SETTABLE_FUNCTIONS`); False for an output in use (with
        "ServoRelayEvent: Channel N is already in use") or one the boat does not have."""

    def repeat_servo(self, output: int, pwm: int, cycles: float, cycle_s: float) -> bool:
        """`AP_ServoRelayEvents::do_repeat_servo`: toggle a free output between `pwm` and its
        trim, `cycles` times (an int16: negative for ever), every half of `cycle_s` (whole
        ms, a uint16, as the handler casts them); False as `set_servo`. One repeat at a
        time; a DO_SET_SERVO on its output cancels it."""

    def send_banner(self, port: Port) -> None:
        """The firmware banner (`telemetry.banner`) as INFO texts on `port` only, as
        `GCS_MAVLINK::send_banner` sends them on the asking channel."""

    def ack(self, port: Port, peer: PeerId, msg: Any, command: int, result: int) -> None:
        """COMMAND_ACK of `command` with `result` to the sender of `msg`."""

    def message(self, msgid: int) -> Any:
        """Telemetry message `msgid` as it stands now (None when the boat would send nothing);
        KeyError for a message it cannot build."""

    def position_ready(self, now_us: int | None = None) -> bool: ...

    def estimate_ne(self) -> tuple[float, float]:
        """The position estimate."""

    def desired_location_ne(self) -> tuple[float, float] | None:
        """Where the mode drives to (a waypoint or loiter point); None without one."""

    @property
    def yaw_rad(self) -> float:
        """Heading, rad from north, clockwise."""

    @property
    def max_speed_mps(self) -> float:
        """The hull's top speed."""

    def speed_default_mps(self) -> float: ...

    def set_mode(self, mode_number: int) -> bool:
        """Change mode; False (with STATUSTEXT) if refused."""

    def arm(self, force: bool) -> tuple[bool, str]:
        """Arm; (False, why) if a pre-arm check fails."""

    def prearm_failure(self) -> str | None:
        """The text of the first pre-arm check that fails; None if all pass."""

    def disarm(self, announce: bool = True) -> None: ...

    def apply_params(self) -> None:
        """Take the parameters' current values into the controllers, hull and schedules."""

    def set_nav_speed(self, speed_mps: float) -> None:
        """Drive at `speed_mps` until the next mode change (DO_CHANGE_SPEED)."""

    def set_reversed(self, reversed_: bool) -> None:
        """Waypoint navigation backs up (True) or drives ahead (DO_SET_REVERSE)."""

    def guide_to_location(self, north_m: float, east_m: float) -> None:
        """GUIDED drives to a point (`ModeGuided::set_desired_location`)."""

    def guide_heading_and_speed(self, heading_rad: float, speed_mps: float) -> None:
        """GUIDED holds a heading and speed, until not refreshed within GUID_TIMEOUT."""

    def guide_turn_rate_and_speed(self, turn_rate_rps: float, speed_mps: float) -> None:
        """GUIDED holds a turn rate and speed, until not refreshed within GUID_TIMEOUT."""

    def restart_mission_item(self) -> None:
        """The current mission item was moved: AUTO starts it afresh."""

    def run_command(self, port: Port, peer: PeerId, msg: Any) -> int:
        """Run COMMAND_LONG / COMMAND_INT `msg` by the service that serves its command id:
        MAV_RESULT (UNSUPPORTED if none does)."""


class Service:
    """A microservice of one boat. `HANDLERS` and `COMMANDS` are the message and command ids
    it serves, each with the function of its class that does (called with the service): one
    table per class, shared by every boat."""

    HANDLERS: ClassVar[dict[int, Handler]] = {}
    COMMANDS: ClassVar[dict[int, CommandHandler]] = {}

    def __init__(self, vehicle: Vehicle) -> None:
        self._vehicle = vehicle
