"""Telemetry rates of one boat, per link: the `SRn_*` stream-rate parameters of the port's
channel, MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL overrides of one message, and
REQUEST_DATA_STREAM, as ArduPilot's `GCS_MAVLINK` streams them.

The rates become each port's schedule (an interval and a due time per message), which the host's
`StreamEngine` sends from; this service only rewrites it when a rate changes. Nothing
streams faster than 50 Hz; HEARTBEAT goes at 1 Hz unless overridden.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim import telemetry
from autopilot_sim.params import STREAM_RATE_MAX_HZ
from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service
from bridge.transport import PeerId

#: The shortest interval anything streams at (50 Hz).
MIN_INTERVAL_US = 20_000
#: The longest interval SET_MESSAGE_INTERVAL sets: longer asks get this (GCS_MAVLINK's cap).
MAX_INTERVAL_US = 60_000_000


class StreamConfig(Service):
    """Keeps every port's schedule in step with its rates; holds no state of its own (the
    overrides and due times are the port's)."""

    def interval_us(self, port: Port, msgid: int) -> int:
        """Current interval of `msgid` on `port` (-1 = off)."""
        if msgid in port.overrides_us:
            return port.overrides_us[msgid]
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return telemetry.HEARTBEAT_INTERVAL_US
        group = telemetry.STREAM_OF.get(msgid)
        if group is None:
            return -1
        rate = self._vehicle.params.get(f"SR{min(port.channel, 3)}_{group}")
        return int(1e6 / rate) if rate > 0 else -1

    def reschedule(self, port: Port) -> None:
        """Rebuild `port`'s schedule from its current intervals."""
        intervals = {}
        for msgid in telemetry.STREAMED:
            interval = self.interval_us(port, msgid)
            if interval > 0:
                intervals[msgid] = max(interval, MIN_INTERVAL_US)
        port.set_intervals(intervals, self._vehicle.now_us)

    def restart(self) -> None:
        """A boot: every port back to its `SRn_*` rates alone, everything due now."""
        for port in self._vehicle.ports:
            port.overrides_us.clear()
            port.clear_due()
            self.reschedule(port)

    @staticmethod
    def _schedulable(msgid: int) -> bool:
        return msgid in telemetry.STREAM_OF or msgid in telemetry.INTERVAL_ONLY \
            or msgid == M.MAVLINK_MSG_ID_HEARTBEAT

    def _set_message_interval(self, port: Port, peer: PeerId, msg: Any) -> int:
        """As `GCS_MAVLINK::set_message_interval`: param1 the message id, param2 the interval
        (us; 0 the default rate, -1 off, other negatives DENIED; whole milliseconds, at
        least 1 ms and at most a minute), param3 (a response target) must be 0."""
        msgid, interval_us = int(msg.param1), msg.param2
        if msg.param3 != 0 or not self._schedulable(msgid) or (interval_us < 0 and interval_us != -1):
            return M.MAV_RESULT_DENIED
        if interval_us == 0:
            port.overrides_us.pop(msgid, None)
        elif interval_us == -1:
            port.overrides_us[msgid] = -1
        else:
            port.overrides_us[msgid] = max(1_000, int(min(interval_us, MAX_INTERVAL_US)) // 1_000 * 1_000)
            port.set_due_us(msgid, self._vehicle.now_us)
        self.reschedule(port)
        return M.MAV_RESULT_ACCEPTED

    def _get_message_interval(self, port: Port, peer: PeerId, msg: Any) -> int:
        """MESSAGE_INTERVAL of the message id in param1 back to the sender (-1: not
        streamed); for a message the boat does not know, interval 0 and FAILED."""
        msgid = int(msg.param1)
        known = self._schedulable(msgid)
        interval = self.interval_us(port, msgid) if known else 0
        # the reply's id is a uint16: an id past it goes truncated, as ArduPilot's C cast sends it
        self._vehicle.send(port, M.MAVLink_message_interval_message(msgid & 0xFFFF, interval), peer)
        return M.MAV_RESULT_ACCEPTED if known else M.MAV_RESULT_FAILED

    def _on_request_data_stream(self, port: Port, peer: PeerId, msg: Any) -> None:
        """Sets the group's `SRn_*` rates (held to `STREAM_RATE_MAX_HZ`; stop: 0) and drops
        the per-message overrides of its messages."""
        groups = telemetry.DATA_STREAM_GROUPS.get(msg.req_stream_id)
        if groups is None or msg.start_stop not in (0, 1):
            return
        rate = min(msg.req_message_rate, STREAM_RATE_MAX_HZ) if msg.start_stop else 0
        params = self._vehicle.params
        for g in groups:
            params.set(f"SR{min(port.channel, 3)}_{g}", rate)
        for msgid, group in telemetry.STREAM_OF.items():
            if group in groups:
                port.overrides_us.pop(msgid, None)
        self.reschedule(port)

    HANDLERS = {M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _on_request_data_stream}
    COMMANDS = {M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
                M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval}
