"""The parameter protocol of one boat: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET,
as ArduPilot's `GCS_Param.cpp`, plus the parameter rows its FTP `@PARAM/param.pck` serves.

A set outside the parameter's bounds is refused with a warning and the unchanged value back
to the sender; a stored one takes effect at once (`Vehicle.apply_params`), is announced on
every link and reported to `on_saved` (persistence). Requested lists are paced: at most
`PARAM_LIST_PER_TICK` values per link per tick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.ftp_files import ParamRow
from autopilot_sim.params import ParamSpec
from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service, Vehicle
from bridge.transport import PeerId

#: PARAM_VALUEs of requested lists sent per link per loop tick (500/s at 50 Hz: one client's
#: 75-value list in 0.16 s).
PARAM_LIST_PER_TICK = 10
#: PARAM_VALUE's param_index in replies to a set or to a read by name (-1 as uint16).
NO_INDEX = 0xFFFF


class ParamProtocol(Service):
    """Serves the boat's `ParamTable`; keeps the lists in progress and the save callback."""

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        #: Called with (canonical name, value) after a PARAM_SET is stored (persistence).
        self.on_saved: Callable[[str, float], None] | None = None
        #: Lists in progress: port -> {peer: index of the next value to send}; a port is
        #: here only while it has one.
        self._lists: dict[Port, dict[PeerId, int]] = {}

    @property
    def listing(self) -> bool:
        """Some client's parameter list is still being sent."""
        return bool(self._lists)

    def send_lists(self) -> None:
        """On each link, the next `PARAM_LIST_PER_TICK` values of one list in progress, the
        clients taking turns (a link's parameter traffic is bounded however many ask, as
        ArduPilot bounds it per channel). A client whose output is backed up is skipped; one
        gone is forgotten. So clients asking again and again, and never reading, cost at most
        one link's budget, not a list per request. Links go in the boat's order (a signing
        key from the scenario counts its stamps across them)."""
        v = self._vehicle
        specs = v.params.specs()
        for port in v.ports:
            cursors = self._lists.get(port)
            if cursors is None:
                continue
            live = port.link.peers()
            for peer in list(cursors):
                if peer not in live:
                    del cursors[peer]
                elif port.link.backlog_bytes(peer) == 0:
                    start = cursors.pop(peer)
                    end = min(start + PARAM_LIST_PER_TICK, len(specs))
                    for spec in specs[start:end]:
                        v.send(port, self._value(spec), peer)
                    if end < len(specs):
                        cursors[peer] = end  # to the back of the queue
                    break
            if not cursors:
                del self._lists[port]

    def store(self, name: str, value: float) -> ParamSpec | None:
        """Set a parameter (None if unknown); a sysid outside 1..255 keeps the current one."""
        v = self._vehicle
        spec = v.params.set(name, value)
        if spec is not None and spec.name == "SYSID_THISMAV" and not 1 <= v.params.get(spec.name) <= 255:
            v.params.set(spec.name, v.sysid)
        return spec

    def restore(self, values: dict[str, float]) -> tuple[dict[str, float], list[str]]:
        """Set saved values (by either spelling) and apply them: the values now held, by
        canonical name, and the names not known."""
        held: dict[str, float] = {}
        unknown: list[str] = []
        for name, value in values.items():
            spec = self.store(name, value)
            if spec is None:
                unknown.append(name)
            else:
                held[spec.name] = self._vehicle.params.get(spec.name)
        self._vehicle.apply_params()
        return held, unknown

    def ftp_rows(self) -> list[ParamRow]:
        """Every parameter as `@PARAM/param.pck` lists it (name as listed, type, value,
        default)."""
        p = self._vehicle.params
        return [ParamRow(p.listed_name(s), s.mav_type, p.get(s.name), p.default(s.name))
                for s in p.specs()]

    def _value(self, spec: ParamSpec, asked_name: str | None = None, index: int | None = None) -> Any:
        """PARAM_VALUE of `spec`, named as asked (either spelling) or as listed, with `index`
        (None: its place in the list; `NO_INDEX` for a reply to a set or to a read by name,
        as GCS_Param.cpp sends them)."""
        p = self._vehicle.params
        name = asked_name or p.listed_name(spec)
        return M.MAVLink_param_value_message(name.encode(), p.get(spec.name), spec.mav_type,
                                             len(p), p.index_of(spec) if index is None else index)

    def _on_param_request_list(self, port: Port, peer: PeerId, msg: Any) -> None:
        """Start streaming the list to `peer`, or restart it, as ArduPilot's
        `queued_param_send` does; `send_lists` paces it. The banner comes first, as
        `handle_param_request_list` sends it ("a convenient way to get extra information")."""
        self._vehicle.send_banner(port)
        self._lists.setdefault(port, {})[peer] = 0

    def _on_param_request_read(self, port: Port, peer: PeerId, msg: Any) -> None:
        """By index (param_index >= 0), or by name (-1); any other index names nothing."""
        p = self._vehicle.params
        if msg.param_index >= 0:
            spec, asked, index = p.at(msg.param_index), None, None
        elif msg.param_index == -1:
            asked = _param_id(msg)
            spec, index = p.spec(asked), NO_INDEX
        else:
            return
        if spec is not None:
            self._vehicle.send(port, self._value(spec, asked, index), peer)

    def _on_param_set(self, port: Port, peer: PeerId, msg: Any) -> None:
        v = self._vehicle
        name = _param_id(msg)
        spec = v.params.spec(name)
        if spec is None:
            v.send_text(M.MAV_SEVERITY_WARNING, f"Param {name}: unknown parameter")
            return
        why = spec.bounds.refusal(msg.param_value)
        if why is not None:
            # ArduPilot's reply to a set it denies (GCS_Param.cpp): a warning and the
            # unchanged value to the sender, so its ground station shows nothing changed.
            v.send_text(M.MAV_SEVERITY_WARNING, f"Param write denied ({name}): {why}")
            v.send(port, self._value(spec, name, NO_INDEX), peer)
            return
        self.store(name, msg.param_value)
        v.apply_params()
        if self.on_saved is not None:
            self.on_saved(spec.name, v.params.get(spec.name))
        # ArduPilot announces a changed value on every link.
        v.broadcast(self._value(spec, name, NO_INDEX))


    HANDLERS = {M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
                M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
                M.MAVLINK_MSG_ID_PARAM_SET: _on_param_set}


def _param_id(msg: Any) -> str:
    """The parameter name a PARAM_REQUEST_READ or PARAM_SET asks for."""
    return msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
