"""The command protocol of one boat: COMMAND_LONG and COMMAND_INT, each answered by one
COMMAND_ACK, and SET_MODE, as ArduPilot's `GCS_MAVLINK::handle_command_*`.

A command with a non-finite param1..4 is DENIED and one nobody runs UNSUPPORTED. This service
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
from autopilot_sim.services.vehicle import Service
from bridge.transport import PeerId

#: COMPONENT_ARM_DISARM param2 that skips the pre-arm checks.
FORCE_ARM_MAGIC = 21196


def _result(ok: bool) -> int:
    return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED


class CommandService(Service):
    """Answers every command; runs the vehicle's own. Holds no state."""

    def _on_set_mode(self, port: Port, peer: PeerId, msg: Any) -> None:
        result = self._set_mode(msg.base_mode, msg.custom_mode)
        # ArduPilot acks SET_MODE with the message id as the "command" (Mission Planner expects it).
        self._vehicle.ack(port, peer, msg, M.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_command(self, port: Port, peer: PeerId, msg: Any) -> None:
        v = self._vehicle
        v.counters.commands += 1
        if all(math.isfinite(p) for p in (msg.param1, msg.param2, msg.param3, msg.param4)):
            result = v.run_command(port, peer, msg)
        else:
            result = M.MAV_RESULT_DENIED
        v.ack(port, peer, msg, msg.command, result)

    def _set_mode(self, base_mode: float, custom_mode: float) -> int:
        """A mode change asked with the custom-mode flag in `base_mode`; UNSUPPORTED without."""
        if int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return _result(self._vehicle.set_mode(int(custom_mode)))
        return M.MAV_RESULT_UNSUPPORTED

    def _do_set_mode(self, port: Port, peer: PeerId, msg: Any) -> int:
        return self._set_mode(msg.param1, msg.param2)

    def _arm_disarm(self, port: Port, peer: PeerId, msg: Any) -> int:
        """param1 1 arms (param2 `FORCE_ARM_MAGIC` skips the checks), 0 disarms."""
        v = self._vehicle
        if msg.param1 == 1.0:
            ok, why = v.arm(force=int(msg.param2) == FORCE_ARM_MAGIC)
            if not ok:
                v.send_text(M.MAV_SEVERITY_CRITICAL, why)
            return _result(ok)
        if msg.param1 == 0.0:
            v.disarm()
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def _return_to_launch(self, port: Port, peer: PeerId, msg: Any) -> int:
        return _result(self._vehicle.set_mode(RoverMode.RTL))

    def _mission_start(self, port: Port, peer: PeerId, msg: Any) -> int:
        """AUTO from the current item; a first/last item range (param1/2) is DENIED."""
        if msg.param1 != 0 or msg.param2 != 0:
            return M.MAV_RESULT_DENIED
        return _result(self._vehicle.set_mode(RoverMode.AUTO))

    def _change_speed(self, port: Port, peer: PeerId, msg: Any) -> int:
        """param1 the speed type (air or ground speed), param2 the speed (m/s, > 0), held to
        the hull's top speed."""
        if int(msg.param1) not in (M.SPEED_TYPE_AIRSPEED, M.SPEED_TYPE_GROUNDSPEED) or msg.param2 <= 0:
            return M.MAV_RESULT_DENIED
        v = self._vehicle
        v.set_nav_speed(min(msg.param2, v.max_speed_mps))
        return M.MAV_RESULT_ACCEPTED

    def _set_home(self, port: Port, peer: PeerId, msg: Any) -> int:
        """param1 1: home where the boat is; else at latitude/longitude (COMMAND_LONG
        param5/6 in degrees, COMMAND_INT x/y in degrees * 1e7). HOME_POSITION on every link."""
        v = self._vehicle
        if msg.param1 == 1.0:
            v.home_n_m, v.home_e_m = v.estimate_ne()
        else:
            is_int = msg.get_type() == "COMMAND_INT"
            lat_e7 = msg.x if is_int else msg.param5 * 1e7
            lon_e7 = msg.y if is_int else msg.param6 * 1e7
            if not (math.isfinite(lat_e7) and math.isfinite(lon_e7)) or abs(lat_e7) > 9e8 or abs(lon_e7) > 1.8e9:
                return M.MAV_RESULT_DENIED
            n, e = v.plane.latlon_e7_to_ned(lat_e7, lon_e7)
            v.home_n_m, v.home_e_m = float(n), float(e)
        v.broadcast(v.message(M.MAVLINK_MSG_ID_HOME_POSITION))
        return M.MAV_RESULT_ACCEPTED

    def _request_message(self, port: Port, peer: PeerId, msg: Any) -> int:
        """REQUEST_MESSAGE: the message id in param1, sent once to the sender."""
        return self._send_once(port, peer, int(msg.param1))

    def _request_autopilot_capabilities(self, port: Port, peer: PeerId, msg: Any) -> int:
        return self._send_once(port, peer, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _get_home_position(self, port: Port, peer: PeerId, msg: Any) -> int:
        return self._send_once(port, peer, M.MAVLINK_MSG_ID_HOME_POSITION)

    def _send_once(self, port: Port, peer: PeerId, msgid: int) -> int:
        if msgid not in telemetry.BUILDERS:
            return M.MAV_RESULT_DENIED
        v = self._vehicle
        msg = v.message(msgid)
        if msg is not None:
            v.send(port, msg, peer)
        return M.MAV_RESULT_ACCEPTED

    HANDLERS = {M.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
                M.MAVLINK_MSG_ID_COMMAND_LONG: _on_command,
                M.MAVLINK_MSG_ID_COMMAND_INT: _on_command}
    COMMANDS = {M.MAV_CMD_DO_SET_MODE: _do_set_mode,
                M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
                M.MAV_CMD_REQUEST_MESSAGE: _request_message,
                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_autopilot_capabilities,
                M.MAV_CMD_GET_HOME_POSITION: _get_home_position,
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
                M.MAV_CMD_MISSION_START: _mission_start,
                M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
                M.MAV_CMD_DO_SET_HOME: _set_home}
