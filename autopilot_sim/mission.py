"""The mission a boat flies in AUTO, and the MAVLink mission protocol that loads it.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1) <-> MISSION_ITEM_INT -> MISSION_ACK.
A request not answered within `REQUEST_RETRY_US` is sent again, up to `REQUEST_RETRIES` times,
then the upload is cancelled (MISSION_ACK OPERATION_CANCELLED). Download: MISSION_REQUEST_LIST
-> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT. As in ArduPilot, item 0 is home.
Only `MAV_MISSION_TYPE_MISSION` is stored; fence and rally lists are reported empty and
uploads of them refused with MAV_MISSION_UNSUPPORTED.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.modes import RoverMode
from bridge.transport import PeerId

REQUEST_RETRY_US = 1_500_000
REQUEST_RETRIES = 5


@dataclass(frozen=True)
class MissionItem:
    """One stored item; x/y are degrees * 1e7 for global frames."""

    seq: int
    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    autocontinue: int = 1


@dataclass
class Upload:
    port: object
    peer: PeerId
    sysid: int
    compid: int
    count: int
    items: list[MissionItem]
    deadline_us: int
    retries: int = 0


class Mission:
    """Stored items, the current item and any upload in progress."""

    def __init__(self) -> None:
        self.items: list[MissionItem] = []
        self.current_seq = 0
        self.upload: Upload | None = None

    def has_navigation(self) -> bool:
        return any(it.seq > 0 and it.command in NAV_COMMANDS for it in self.items)

    def state(self, mode: int) -> int:
        if len(self.items) <= 1:
            return M.MISSION_STATE_NO_MISSION
        if self.current_seq >= len(self.items):
            return M.MISSION_STATE_COMPLETE
        return M.MISSION_STATE_ACTIVE if mode == RoverMode.AUTO else M.MISSION_STATE_PAUSED


NAV_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                          M.MAV_CMD_NAV_LOITER_UNLIM})


def item_from_message(msg) -> MissionItem:
    """A stored item from MISSION_ITEM_INT, or legacy MISSION_ITEM (float degrees)."""
    if msg.get_type() == "MISSION_ITEM":
        x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        x, y = msg.x, msg.y
    return MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                       msg.param4, x, y, msg.z, msg.autocontinue)
