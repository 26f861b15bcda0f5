"""MAVLink FTP of one boat: each FILE_TRANSFER_PROTOCOL payload to its `FtpServer`
(`autopilot_sim.ftp`, the protocol) over the boat's `@PARAM` and `@MISSION` files
(`autopilot_sim.ftp_files`), and the replies back to the sender, in order."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.ftp import FtpServer
from autopilot_sim.ftp_files import BoatFilesystem, ParamRow
from autopilot_sim.mission import MissionItem
from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service, Vehicle
from bridge.transport import PeerId


class FileTransfer(Service):
    """The FTP server of a boat whose files list `params()` and `mission()` (the parameter
    and mission services' views); a boot closes every session (`restart`)."""

    def __init__(self, vehicle: Vehicle, params: Callable[[], Sequence[ParamRow]],
                 mission: Callable[[], tuple[Sequence[MissionItem], int]]) -> None:
        super().__init__(vehicle)
        self._params = params
        self._mission = mission
        self.restart()

    def restart(self) -> None:
        """No session, no file open."""
        self.server = FtpServer(BoatFilesystem(self._params, self._mission))

    def _on_file_transfer_protocol(self, port: Port, peer: PeerId, msg: Any) -> None:
        v = self._vehicle
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        for payload in self.server.handle(bytes(msg.payload), (port, peer, *src), v.now_us):
            v.send(port, M.MAVLink_file_transfer_protocol_message(0, *src, payload), peer)

    HANDLERS = {M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _on_file_transfer_protocol}
