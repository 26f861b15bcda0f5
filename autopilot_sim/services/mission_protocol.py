"""The mission protocol of one boat: upload, download, clear and the current item, as
ArduPilot's `MissionItemProtocol` serves them.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1) <-> MISSION_ITEM_INT -> MISSION_ACK.
A request not answered within `REQUEST_RETRY_US` is sent again; after `UPLOAD_TIMEOUT_US`
without an item the upload is cancelled ("Mission upload timeout", MISSION_ACK
OPERATION_CANCELLED). Download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT ->
MISSION_ITEM_INT. As in ArduPilot, item 0 is home. Only `MAV_MISSION_TYPE_MISSION` is stored;
fence and rally lists are reported empty and uploads of them refused with
MAV_MISSION_UNSUPPORTED. Legacy MISSION_ITEM (float degrees) is taken as its _INT twin, and a
legacy MISSION_REQUEST is answered with a MISSION_ITEM.

While an upload runs, another GCS's MISSION_COUNT and any download are DENIED, a
MISSION_CLEAR_ALL is an ERROR (the upload goes on), an item out of sequence is
INVALID_SEQUENCE (the item asked for is still awaited); an item with no upload running is an
ERROR. A waypoint or loiter item off the globe is INVALID_PARAM5_X / PARAM6_Y. An item sent
with `current` 2 is a guided "fly to" (MAVProxy's `guided`, QGroundControl's fallback): in
GUIDED the boat drives there (MISSION_ACK ACCEPTED), otherwise MAV_MISSION_ERROR; `current` 3
(change altitude) is accepted and means nothing to a boat (`handle_mission_item`,
`GCS_MAVLINK_Rover::handle_guided_request`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.mission import NAV_COMMANDS, MissionItem
from autopilot_sim.modes import RoverMode
from autopilot_sim.port import Port
from autopilot_sim.services.guided import GLOBAL_FRAMES
from autopilot_sim.services.vehicle import Service, Vehicle
from autopilot_sim.update_schedule import NEVER_US
from bridge.geodesy import MAX_LAT_E7, MAX_LON_E7
from bridge.transport import PeerId

#: An item asked for and not received is asked for again after this (`MissionItemProtocol`: 1 s).
REQUEST_RETRY_US = 1_000_000
#: An upload with no item for this long is cancelled (`MissionItemProtocol`: 8 s).
UPLOAD_TIMEOUT_US = 8_000_000
#: Items a mission may hold (MISSION_COUNT above it: MAV_MISSION_NO_SPACE).
MAX_ITEMS = 700


@dataclass
class Upload:
    """An upload in progress: who sends it, the items so far, when to ask again."""

    port: Port
    peer: PeerId
    sysid: int
    compid: int
    count: int
    items: list[MissionItem]
    deadline_us: int
    last_item_us: int


def item_from_message(msg: Any) -> MissionItem:
    """A stored item from MISSION_ITEM_INT, or legacy MISSION_ITEM (float degrees)."""
    if msg.get_type() == "MISSION_ITEM":
        x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        x, y = msg.x, msg.y
    return MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                       msg.param4, x, y, msg.z, msg.autocontinue)


class MissionProtocol(Service):
    """Loads and serves the vehicle's `Mission`; holds the upload in progress (a boot drops
    it)."""

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.upload: Upload | None = None

    def restart(self) -> None:
        """A boot: the upload in progress is lost (the stored mission is kept)."""
        self.upload = None

    def quiet_until_us(self) -> int:
        """When `check_upload` may next act: the upload's retry time (never without one)."""
        return NEVER_US if self.upload is None else self.upload.deadline_us

    def check_upload(self, now_us: int) -> None:
        """Ask again for an item not received within `REQUEST_RETRY_US`; with none for
        `UPLOAD_TIMEOUT_US`, cancel the upload."""
        up = self.upload
        if up is not None and now_us >= up.deadline_us:
            if now_us - up.last_item_us >= UPLOAD_TIMEOUT_US:
                v = self._vehicle
                v.send_text(M.MAV_SEVERITY_WARNING, "Mission upload timeout")
                v.send(up.port, M.MAVLink_mission_ack_message(up.sysid, up.compid, M.MAV_MISSION_OPERATION_CANCELLED,
                                                              0), up.peer)
                self.upload = None
            else:
                self._request_item(up)

    def set_current(self, seq: int) -> int:
        """Make item `seq` current (home, 0, means the first item): MAV_RESULT."""
        v = self._vehicle
        if not 0 <= seq < len(v.mission.items):
            return M.MAV_RESULT_FAILED
        v.mission.current_seq = max(seq, 1)
        v.restart_mission_item()
        v.broadcast(v.message(M.MAVLINK_MSG_ID_MISSION_CURRENT))
        return M.MAV_RESULT_ACCEPTED

    def ftp_mission(self) -> tuple[list[MissionItem], int]:
        """The mission as downloaded (item 0 = home) and its current item, for FTP's
        `@MISSION/mission.pck`."""
        mission = self._vehicle.mission
        return [self._home_item(), *mission.items[1:]] if mission.items else [], mission.current_seq

    def _home_item(self) -> MissionItem:
        v = self._vehicle
        lat, lon = v.plane.ned_to_latlon_e7(v.home_n_m, v.home_e_m)
        return MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0,
                           int(round(float(lat))), int(round(float(lon))), v.home_alt_mm / 1000)

    def _request_item(self, up: Upload) -> None:
        v = self._vehicle
        v.send(up.port, M.MAVLink_mission_request_int_message(up.sysid, up.compid, len(up.items),
                                                              M.MAV_MISSION_TYPE_MISSION), up.peer)
        up.deadline_us = min(v.now_us + REQUEST_RETRY_US, up.last_item_us + UPLOAD_TIMEOUT_US)

    def _ack(self, port: Port, peer: PeerId, msg: Any, result: int, mtype: int = 0) -> None:
        self._vehicle.send(port, M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                               result, mtype), peer)

    def _uploading(self, port: Port, peer: PeerId, msg: Any, result: int) -> bool:
        """Whether an upload runs (from anyone but `msg`'s sender, for a MISSION_COUNT); if
        so `msg` is answered `result`."""
        up = self.upload
        if up is None:
            return False
        if msg.get_type() == "MISSION_COUNT" and (up.sysid, up.compid) == (msg.get_srcSystem(), msg.get_srcComponent()):
            return False  # the uploader starts again
        self._ack(port, peer, msg, result)
        return True

    def _on_mission_count(self, port: Port, peer: PeerId, msg: Any) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype != M.MAV_MISSION_TYPE_MISSION:
            self._ack(port, peer, msg, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if self._uploading(port, peer, msg, M.MAV_MISSION_DENIED):
            return
        if msg.count == 0:
            self._vehicle.mission.clear()
            self._ack(port, peer, msg, M.MAV_MISSION_ACCEPTED)
            return
        if msg.count > MAX_ITEMS:
            self._ack(port, peer, msg, M.MAV_MISSION_NO_SPACE)
            return
        now = self._vehicle.now_us
        self.upload = Upload(port, peer, msg.get_srcSystem(), msg.get_srcComponent(), msg.count, [],
                             now + REQUEST_RETRY_US, now)
        self._request_item(self.upload)

    @staticmethod
    def _refusal(msg: Any) -> tuple[MissionItem | None, int | None]:
        """The item of `msg` and why it cannot be stored (`mavlink_int_to_mission_cmd`; None
        if it can): a non-finite value, or a waypoint's or loiter point's latitude/longitude
        off the globe (a legacy MISSION_ITEM's degrees past int32 after * 1e7 included)."""
        if not all(math.isfinite(v) for v in (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)):
            return None, M.MAV_MISSION_INVALID
        item = item_from_message(msg)
        located = item.command in NAV_COMMANDS and item.command != M.MAV_CMD_NAV_RETURN_TO_LAUNCH
        (x_lo, x_hi), (y_lo, y_hi) = ((-MAX_LAT_E7, MAX_LAT_E7), (-MAX_LON_E7, MAX_LON_E7)) if located else \
            ((-(1 << 31), (1 << 31) - 1),) * 2  # a place on the globe, or anything an int32 holds
        if not x_lo <= item.x <= x_hi:
            return item, M.MAV_MISSION_INVALID_PARAM5_X
        if not y_lo <= item.y <= y_hi:
            return item, M.MAV_MISSION_INVALID_PARAM6_Y
        return item, None

    def _guided_request(self, port: Port, peer: PeerId, msg: Any) -> None:
        """An item with `current` 2: a place to drive to now, in GUIDED only."""
        v = self._vehicle
        item, refusal = self._refusal(msg)
        if refusal is None and msg.frame not in GLOBAL_FRAMES:
            refusal = M.MAV_MISSION_UNSUPPORTED_FRAME
        if refusal is None and not (v.mode == RoverMode.GUIDED and v.position_ready()):
            refusal = M.MAV_MISSION_ERROR
        if refusal is None:
            v.guide_to_location(*(float(c) for c in v.plane.latlon_e7_to_ned(item.x, item.y)))
        self._ack(port, peer, msg, M.MAV_MISSION_ACCEPTED if refusal is None else refusal)

    def _on_mission_item_int(self, port: Port, peer: PeerId, msg: Any) -> None:
        if getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
            return
        if msg.current == 2:
            self._guided_request(port, peer, msg)
            return
        if msg.current == 3:  # change altitude: a boat has none to change
            self._ack(port, peer, msg, M.MAV_MISSION_ACCEPTED)
            return
        up = self.upload
        if up is None:
            self._ack(port, peer, msg, M.MAV_MISSION_ERROR)
            return
        if msg.seq != len(up.items):
            self._ack(port, peer, msg, M.MAV_MISSION_INVALID_SEQUENCE)
            return
        item, refusal = self._refusal(msg)
        if refusal is not None:
            self._ack(port, peer, msg, refusal)
            self.upload = None
            return
        up.items.append(item)
        up.last_item_us = self._vehicle.now_us
        if len(up.items) < up.count:
            self._request_item(up)
            return
        mission = self._vehicle.mission
        mission.items = up.items
        self.upload = None
        mission.current_seq = min(1, len(up.items) - 1) if len(up.items) > 1 else 0
        self._vehicle.send(port, M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"Flight plan received"), peer)
        self._ack(port, peer, msg, M.MAV_MISSION_ACCEPTED)

    def _count(self, mtype: int) -> int:
        """Items a download of `mtype` lists: the mission's, or home alone (item 0, as
        ArduPilot stores it once it has a home) when there is none; fence and rally none."""
        if mtype != M.MAV_MISSION_TYPE_MISSION:
            return 0
        v = self._vehicle
        return len(v.mission.items) or int(v.position_ready())

    def _send_count(self, port: Port, peer: PeerId, msg: Any, mtype: int) -> None:
        self._vehicle.send(port, M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                                 self._count(mtype), mtype), peer)

    def _on_mission_request_list(self, port: Port, peer: PeerId, msg: Any) -> None:
        if self._uploading(port, peer, msg, M.MAV_MISSION_DENIED):
            return
        self._send_count(port, peer, msg, getattr(msg, "mission_type", 0))

    def _on_mission_request_int(self, port: Port, peer: PeerId, msg: Any) -> None:
        """Item `seq` (0: home); past the list, its count again and MAV_MISSION_ERROR, as
        MissionItemProtocol tells a GCS the list's real size."""
        if self._uploading(port, peer, msg, M.MAV_MISSION_DENIED):
            return
        mission = self._vehicle.mission
        items = mission.items
        mtype = getattr(msg, "mission_type", 0)
        if not 0 <= msg.seq < self._count(mtype):
            self._send_count(port, peer, msg, mtype)
            self._ack(port, peer, msg, M.MAV_MISSION_ERROR, mtype)
            return
        it = self._home_item() if msg.seq == 0 else items[msg.seq]
        legacy = msg.get_type() == "MISSION_REQUEST"  # answered in kind, degrees as floats
        make = M.MAVLink_mission_item_message if legacy else M.MAVLink_mission_item_int_message
        x, y = (it.x / 1e7, it.y / 1e7) if legacy else (it.x, it.y)
        self._vehicle.send(port, make(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command,
            int(it.seq == mission.current_seq), it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, x, y, it.z, M.MAV_MISSION_TYPE_MISSION), peer)

    def _on_mission_clear_all(self, port: Port, peer: PeerId, msg: Any) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype == M.MAV_MISSION_TYPE_MISSION:
            if self._uploading(port, peer, msg, M.MAV_MISSION_ERROR):
                return
            self._vehicle.mission.clear()
        self._ack(port, peer, msg, M.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_set_current(self, port: Port, peer: PeerId, msg: Any) -> None:
        self.set_current(msg.seq)

    def _do_set_mission_current(self, port: Port, peer: PeerId, msg: Any) -> int:
        """MAV_CMD_DO_SET_MISSION_CURRENT: param1 the item."""
        return self.set_current(int(msg.param1))

    HANDLERS = {M.MAVLINK_MSG_ID_MISSION_COUNT: _on_mission_count,
                M.MAVLINK_MSG_ID_MISSION_ITEM_INT: _on_mission_item_int,
                M.MAVLINK_MSG_ID_MISSION_ITEM: _on_mission_item_int,
                M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _on_mission_request_list,
                M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: _on_mission_request_int,
                M.MAVLINK_MSG_ID_MISSION_REQUEST: _on_mission_request_int,
                M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _on_mission_clear_all,
                M.MAVLINK_MSG_ID_MISSION_SET_CURRENT: _on_mission_set_current}
    COMMANDS = {M.MAV_CMD_DO_SET_MISSION_CURRENT: _do_set_mission_current}
