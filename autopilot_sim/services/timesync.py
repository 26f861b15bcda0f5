"""TIMESYNC, as ArduPilot's `GCS_MAVLINK::handle_timesync` answers it: a request (tc1 = 0)
is echoed to its sender with ts1 kept and tc1 the boat's time since boot in nanoseconds, so
a GCS (MAVSDK, MAVROS) can measure the round trip and the offset of the two clocks. A
TIMESYNC with tc1 set is a reply to a request the boat never sends, and is ignored."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service
from bridge.transport import PeerId


class TimeSync(Service):
    """Answers time-sync requests; holds no state."""

    def _on_timesync(self, port: Port, peer: PeerId, msg: Any) -> None:
        if msg.tc1 != 0:
            return
        v = self._vehicle
        v.send(port, M.MAVLink_timesync_message(v.now_us * 1000, msg.ts1), peer)

    HANDLERS = {M.MAVLINK_MSG_ID_TIMESYNC: _on_timesync}
