"""The command protocol of one boat: COMMAND_LONG and COMMAND_INT, each answered by one
COMMAND_ACK, and SET_MODE, as ArduPilot's `GCS_MAVLINK::handle_command_*`.

A command with a non-finite param1..4 is DENIED (but for DO_REPOSITION, whose NaNs mean "as
it is") and one nobody runs UNSUPPORTED. This service
runs the vehicle's own commands (mode, arming, RTL, mission start, speed, home, messages sent
once on request); other services serve theirs (message intervals, the current mission item),
each command id routed by the vehicle to the service that serves it. docs/autopilot.md lists
the results.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim import telemetry
from autopilot_sim.modes import RoverMode
from autopilot_sim.port import Port
from autopilot_sim.services.guided import GLOBAL_FRAMES  # a command's location, as a setpoint's
from autopilot_sim.services.vehicle import Service
from bridge.geodesy import MAX_LAT_E7, MAX_LON_E7
from bridge.transport import PeerId

#: COMPONENT_ARM_DISARM param2 values that skip the pre-arm checks (`AP_Arming`: 21196, and
#: 2989 which runs only the mandatory ones; a boat here has none).
FORCE_ARM_MAGICS = frozenset({21196, 2989})
#: Commands whose NaN parameters have a meaning of their own (DO_REPOSITION: "unchanged").
NAN_MEANS_UNCHANGED = frozenset({M.MAV_CMD_DO_REPOSITION})
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
TERRAIN_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
#: The highest and lowest altitude a command's location may have (m; `Location` limit).
MAX_ALT_M = 83_000.0


def _location(lat_e7: float, lon_e7: float, alt_m: float) -> bool:
    """Whether a command's location is one (`location_from_command_t`): a latitude and
    longitude on the globe, a finite altitude within `MAX_ALT_M`."""
    return all(math.isfinite(x) for x in (lat_e7, lon_e7, alt_m)) and abs(lat_e7) <= MAX_LAT_E7 \
        and abs(lon_e7) <= MAX_LON_E7 and abs(alt_m) <= MAX_ALT_M


def _result(ok: bool) -> int:
    return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED


class CommandService(Service):
    """Answers every command; runs the vehicle's own. Holds no state."""

    def _on_set_mode(self, port: Port, peer: PeerId, msg: Any) -> None:
        result = self._set_mode(msg.base_mode, msg.custom_mode)
        # ArduPilot acks SET_MODE with the message id as the "command" (Mission Planner expects it).
        self._vehicle.ack(port, peer, msg, M.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_autopilot_version_request(self, port: Port, peer: PeerId, msg: Any) -> None:
        """The legacy AUTOPILOT_VERSION_REQUEST (ardupilotmega message 183), answered as
        REQUEST_AUTOPILOT_CAPABILITIES is."""
        self._send_once(port, peer, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _on_command(self, port: Port, peer: PeerId, msg: Any) -> None:
        v = self._vehicle
        v.counters.commands += 1
        if msg.command in NAN_MEANS_UNCHANGED or all(math.isfinite(p) for p in (msg.param1, msg.param2,
                                                                                 msg.param3, msg.param4)):
            result = v.run_command(port, peer, msg)
        else:
            result = M.MAV_RESULT_DENIED
        v.ack(port, peer, msg, msg.command, result)

    def _set_mode(self, base_mode: float, custom_mode: float) -> int:
        """A mode change asked with the custom-mode flag in `base_mode`; DENIED without
        (`_set_mode_common`)."""
        if int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return _result(self._vehicle.set_mode(int(custom_mode)))
        return M.MAV_RESULT_DENIED

    def _do_set_mode(self, port: Port, peer: PeerId, msg: Any) -> int:
        return self._set_mode(msg.param1, msg.param2)

    def _arm_disarm(self, port: Port, peer: PeerId, msg: Any) -> int:
        """param1 1 arms (param2 one of `FORCE_ARM_MAGICS` skips the checks), 0 disarms."""
        v = self._vehicle
        if msg.param1 == 1.0:
            ok, why = v.arm(force=int(msg.param2) in FORCE_ARM_MAGICS)
            if not ok:
                v.send_text(M.MAV_SEVERITY_CRITICAL, why)
            return _result(ok)
        if msg.param1 == 0.0:
            v.disarm()
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def _run_prearm_checks(self, port: Port, peer: PeerId, msg: Any) -> int:
        """`handle_command_run_prearm_checks`: a failing check says why (CRITICAL, as a
        refused arm does); TEMPORARILY_REJECTED while armed."""
        v = self._vehicle
        if v.armed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        why = v.prearm_failure()
        if why is not None:
            v.send_text(M.MAV_SEVERITY_CRITICAL, why)
        return M.MAV_RESULT_ACCEPTED

    def _return_to_launch(self, port: Port, peer: PeerId, msg: Any) -> int:
        return _result(self._vehicle.set_mode(RoverMode.RTL))

    def _mission_start(self, port: Port, peer: PeerId, msg: Any) -> int:
        """AUTO from the current item; a first/last item range (param1/2) is DENIED."""
        if msg.param1 != 0 or msg.param2 != 0:
            return M.MAV_RESULT_DENIED
        return _result(self._vehicle.set_mode(RoverMode.AUTO))

    def _change_speed(self, port: Port, peer: PeerId, msg: Any) -> int:
        """As Rover 4.7's handler: param1 the speed type (climb, descent and the enum's end
        DENIED; air speed is taken as ground speed, and so is any other value, which its
        switch lets through), param2 the speed in m/s, FAILED where the mode has no speed
        to set (`Vehicle.takes_speed`: MANUAL, HOLD, LOITER, a loitering boat, a velocity
        target, less than 0.05 m/s). Held to the hull's top speed."""
        if int(msg.param1) in (M.SPEED_TYPE_CLIMB_SPEED, M.SPEED_TYPE_DESCENT_SPEED, M.SPEED_TYPE_ENUM_END):
            return M.MAV_RESULT_DENIED
        v = self._vehicle
        if not v.takes_speed(msg.param2):
            return M.MAV_RESULT_FAILED
        v.set_nav_speed(min(msg.param2, v.max_speed_mps))
        return M.MAV_RESULT_ACCEPTED

    def _set_home(self, port: Port, peer: PeerId, msg: Any) -> int:
        """As `handle_command_do_set_home`: param1 1, or latitude and longitude both 0, put
        home where the boat is (FAILED without a position); param1 0 at the location given
        (COMMAND_LONG param5/6 in degrees and param7 AMSL, COMMAND_INT x/y in degrees * 1e7
        and z in its frame: AMSL, or above home; DENIED outside the GLOBAL frames or off the
        globe, FAILED above terrain, which a boat has no data of); any other param1 FAILED.
        HOME_POSITION follows on every link."""
        v = self._vehicle
        is_int = msg.get_type() == "COMMAND_INT"
        lat_e7 = msg.x if is_int else msg.param5 * 1e7
        lon_e7 = msg.y if is_int else msg.param6 * 1e7
        if msg.param1 == 1.0 or (lat_e7 == 0 and lon_e7 == 0):
            if not v.position_ready():
                return M.MAV_RESULT_FAILED
            v.home_n_m, v.home_e_m = v.estimate_ne()
            v.home_alt_mm = int(round(v.plane.origin_alt_m * 1000))  # the boat is on the water
        elif msg.param1 != 0.0:
            return M.MAV_RESULT_FAILED
        else:
            frame = msg.frame if is_int else M.MAV_FRAME_GLOBAL
            alt_m = msg.z if is_int else msg.param7
            if frame not in GLOBAL_FRAMES or not _location(lat_e7, lon_e7, alt_m):
                return M.MAV_RESULT_DENIED
            if frame in TERRAIN_FRAMES:
                return M.MAV_RESULT_FAILED
            alt_mm = int(round(alt_m * 1000)) + (v.home_alt_mm if frame in RELATIVE_FRAMES else 0)
            if abs(alt_mm) > MAX_ALT_M * 1000:  # relative sets piled up past what a Location holds
                return M.MAV_RESULT_DENIED
            n, e = v.plane.latlon_e7_to_ned(lat_e7, lon_e7)
            v.home_n_m, v.home_e_m, v.home_alt_mm = float(n), float(e), alt_mm
        v.broadcast(v.message(M.MAVLINK_MSG_ID_HOME_POSITION))
        return M.MAV_RESULT_ACCEPTED

    def _reposition(self, port: Port, peer: PeerId, msg: Any) -> int:
        """`handle_command_int_do_reposition` (QGroundControl's "go to location"): drive to
        x/y (degrees * 1e7) in GUIDED, switching to it when param2 has
        MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (DENIED outside GUIDED without), at ground speed
        param1 when positive (FAILED where GUIDED has no speed to set: a heading, turn-rate
        or stop target); yaw (param4) is not Rover's to hold. COMMAND_LONG carries no frame:
        COMMAND_INT_ONLY."""
        if msg.get_type() != "COMMAND_INT":
            return M.MAV_RESULT_COMMAND_INT_ONLY
        v = self._vehicle
        change_mode = math.isfinite(msg.param2) and int(msg.param2) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        guided = v.mode == RoverMode.GUIDED
        if not guided and not change_mode:
            return M.MAV_RESULT_DENIED
        if (msg.x == 0 and msg.y == 0) or msg.frame not in GLOBAL_FRAMES or not _location(msg.x, msg.y, msg.z):
            return M.MAV_RESULT_DENIED
        if not guided and not v.set_mode(RoverMode.GUIDED):
            return M.MAV_RESULT_FAILED
        if math.isfinite(msg.param1) and msg.param1 > 0:
            if not v.takes_speed(msg.param1):  # set before the point: a loitering boat has none
                return M.MAV_RESULT_FAILED
            v.set_nav_speed(min(msg.param1, v.max_speed_mps))
        if not v.position_ready():
            return M.MAV_RESULT_FAILED
        v.guide_to_location(*(float(c) for c in v.plane.latlon_e7_to_ned(msg.x, msg.y)))
        return M.MAV_RESULT_ACCEPTED

    def _set_reverse(self, port: Port, peer: PeerId, msg: Any) -> int:
        """DO_SET_REVERSE (`handle_command_int_packet`): param1 1 backs up, anything else
        drives ahead; ACCEPTED in every mode."""
        self._vehicle.set_reversed(msg.param1 == 1.0)
        return M.MAV_RESULT_ACCEPTED

    def _request_message(self, port: Port, peer: PeerId, msg: Any) -> int:
        """REQUEST_MESSAGE: the message id in param1, sent once to the sender."""
        return self._send_once(port, peer, int(msg.param1))

    def _set_servo(self, port: Port, peer: PeerId, msg: Any) -> int:
        """DO_SET_SERVO: output param1 to PWM param2 (`Vehicle.set_servo`)."""
        return _result(self._vehicle.set_servo(int(msg.param1), int(msg.param2)))

    def _repeat_servo(self, port: Port, peer: PeerId, msg: Any) -> int:
        """DO_REPEAT_SERVO: output param1, PWM param2, param3 cycles, param4 the cycle time
        in s (`Vehicle.repeat_servo`)."""
        return _result(self._vehicle.repeat_servo(int(msg.param1), int(msg.param2), msg.param3, msg.param4))

    def _send_banner(self, port: Port, peer: PeerId, msg: Any) -> int:
        """DO_SEND_BANNER: the banner on the asking link, ACCEPTED."""
        self._vehicle.send_banner(port)
        return M.MAV_RESULT_ACCEPTED

    def _request_autopilot_capabilities(self, port: Port, peer: PeerId, msg: Any) -> int:
        """AUTOPILOT_VERSION when param1 is 1 (the "request"); anything else FAILED."""
        if msg.param1 != 1.0:
            return M.MAV_RESULT_FAILED
        return self._send_once(port, peer, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _get_home_position(self, port: Port, peer: PeerId, msg: Any) -> int:
        return self._send_once(port, peer, M.MAVLINK_MSG_ID_HOME_POSITION)

    def _send_once(self, port: Port, peer: PeerId, msgid: int) -> int:
        """`msgid` once to the sender; FAILED for a message this boat does not know."""
        if msgid not in telemetry.BUILDERS:
            return M.MAV_RESULT_FAILED
        v = self._vehicle
        msg = v.message(msgid)
        if msg is not None:
            v.send(port, msg, peer)
        return M.MAV_RESULT_ACCEPTED

    HANDLERS = {M.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
                M.MAVLINK_MSG_ID_AUTOPILOT_VERSION_REQUEST: _on_autopilot_version_request,
                M.MAVLINK_MSG_ID_COMMAND_LONG: _on_command,
                M.MAVLINK_MSG_ID_COMMAND_INT: _on_command}
    COMMANDS = {M.MAV_CMD_DO_SET_MODE: _do_set_mode,
                M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
                M.MAV_CMD_REQUEST_MESSAGE: _request_message,
                M.MAV_CMD_DO_SEND_BANNER: _send_banner,
                M.MAV_CMD_DO_SET_SERVO: _set_servo,
                M.MAV_CMD_DO_REPEAT_SERVO: _repeat_servo,
                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_autopilot_capabilities,
                M.MAV_CMD_GET_HOME_POSITION: _get_home_position,
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
                M.MAV_CMD_MISSION_START: _mission_start,
                M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
                M.MAV_CMD_DO_SET_HOME: _set_home,
                M.MAV_CMD_DO_REPOSITION: _reposition,
                M.MAV_CMD_DO_SET_REVERSE: _set_reverse,
                M.MAV_CMD_RUN_PREARM_CHECKS: _run_prearm_checks}
