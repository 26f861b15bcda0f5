"""Drive a boat the way a ground station would, waiting in sim time."""

from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as M

from tests.mavclient import run_until

VEL_ONLY = 0x0DC7  # 3527
VEL_YAW = 0x09C7
VEL_YAW_RATE = 0x05C7
POS_ONLY = 0x0DF8


def command(rig, cmd: int, *params: float, sysid: int = 1, timeout_s: float = 2.0):
    """Send COMMAND_LONG and return its COMMAND_ACK (or None)."""
    c = rig.client
    p = list(params) + [0.0] * (7 - len(params))
    before = len(c.of_type("COMMAND_ACK"))
    c.send(c.mav.command_long_encode(sysid, 1, cmd, 0, *p))
    run_until(rig.host, [c], lambda: len(c.of_type("COMMAND_ACK")) > before, timeout_s)
    acks = c.of_type("COMMAND_ACK")[before:]
    return acks[0] if acks else None


def set_mode(rig, mode: int):
    return command(rig, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)


def arm(rig, force: bool = False):
    return command(rig, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)


def guided_armed(rig) -> None:
    assert set_mode(rig, 15).result == M.MAV_RESULT_ACCEPTED
    assert arm(rig).result == M.MAV_RESULT_ACCEPTED


def velocity(rig, vn: float, ve: float, mask: int = VEL_ONLY, frame=M.MAV_FRAME_LOCAL_NED,
             yaw: float = 0.0, yaw_rate: float = 0.0, sysid: int = 1):
    c = rig.client
    c.send(c.mav.set_position_target_local_ned_encode(0, sysid, 1, frame, mask, 0, 0, 0, vn, ve, 0,
                                                      0, 0, 0, yaw, yaw_rate))


def fly(rig, seconds: float, vn: float, ve: float, rate_hz: float = 10.0, **kw) -> None:
    """Refresh a velocity setpoint at `rate_hz` for `seconds` of sim time."""
    ticks = int(seconds * rate_hz)
    for _ in range(ticks):
        velocity(rig, vn, ve, **kw)
        rig.host.run_for(1.0 / rate_hz)
        rig.client.poll()


def last(rig, name: str):
    rig.client.poll()
    msgs = rig.client.of_type(name)
    return msgs[-1] if msgs else None


def texts(rig) -> list[str]:
    """STATUSTEXTs received, chunked ones (non-zero id) reassembled as the spec says."""
    rig.client.poll()
    out, chunks = [], {}
    for m in rig.client.of_type("STATUSTEXT"):
        if m.id == 0:
            out.append(m.text)
        else:
            chunks.setdefault(m.id, []).append(m.text)
            if len(m.text) < 50:
                out.append("".join(chunks.pop(m.id)))
    return out


def speed_heading(rig) -> tuple[float, float]:
    g = last(rig, "GLOBAL_POSITION_INT")
    return math.hypot(g.vx, g.vy) / 100.0, math.degrees(math.atan2(g.vy, g.vx))

#: Velocity-only mask with the acceleration group *not* ignored: Rover refuses it.
ACC_FREE_MASK = VEL_ONLY & ~0x1C0


class DoItem(NamedTuple):
    """A mission item that is no waypoint (DO_SET_SERVO, DO_CHANGE_SPEED ...)."""

    command: int
    param1: float
    param2: float
    param3: float = 0.0
    param4: float = 0.0


def upload_mission(rig, items: list) -> int:
    """Upload home plus `items` over the mission protocol: (north, east) waypoints in metres
    from home, or `DoItem`s; the MISSION_ACK type."""
    c = rig.client
    hp = command(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) and last(rig, "HOME_POSITION")
    lat0, lon0 = hp.latitude, hp.longitude
    scale = math.cos(math.radians(lat0 / 1e7))

    def encode(seq: int, item):
        if isinstance(item, DoItem):
            return c.mav.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_MISSION, item.command, 0, 1, item.param1,
                                                 item.param2, item.param3, item.param4, 0, 0, 0, 0)
        n, e = item
        lat, lon = lat0 + int(n / 0.011131884502145034), lon0 + int(e / (0.011131884502145034 * scale))
        return c.mav.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                             M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, lat, lon, 0, 0)

    items = [(0.0, 0.0), *items]
    c.send(c.mav.mission_count_encode(1, 1, len(items), 0))
    served = set()
    while True:
        ok = run_until(rig.host, [c], lambda: c.of_type("MISSION_ACK") or
                       any(r.seq not in served for r in c.of_type("MISSION_REQUEST_INT")), 3.0)
        assert ok
        if c.of_type("MISSION_ACK"):
            return c.of_type("MISSION_ACK")[-1].type
        req = next(r for r in c.of_type("MISSION_REQUEST_INT") if r.seq not in served)
        served.add(req.seq)
        c.send(encode(req.seq, items[req.seq]))
