"""Host N simulated boats in one process, each serving MAVLink like ArduPilot SITL.

Boat i (0-based) has sysid i + 1 (like `--auto-sysid`; ids repeat past 255) and listens on TCP
`base_port + 10 * i` (like `--count`); base port 0 gives every boat an OS-chosen free port.
An optional `out` endpoint (e.g. ``udpout:127.0.0.1:14550``) carries every boat's telemetry
on one link and routes commands back by `target_system`.

The host loop is lock-step: each tick polls every link, runs the autopilots, steps the fleet's
physics by 1/loop_rate and sends the telemetry due. With a `LockstepClock` the host advances
sim time itself (`step`, `run_until`); with a `WallClock`, `run` paces ticks to wall time
times the speedup. With a `ParamStore` each boat starts with its saved parameters and
saves its changes (`usv-swarm sitl`); without one the host is stateless.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.autopilot import SETPOINT_MSGID, RoverAutopilot, receive_setpoints
from autopilot_sim.fleet import Fleet
from autopilot_sim.param_store import ParamStore
from autopilot_sim.port import Port
from autopilot_sim.scenario import FleetConfig
from autopilot_sim.stream_engine import StreamEngine
from bridge.clock import LockstepClock, WallClock
from bridge.endpoint import Endpoint, parse_endpoint
from bridge.geodesy import LocalTangentPlane
from bridge.loop import TickLoop
from bridge.mavlink_codec import decode
from bridge.mavlink_link import TABLE_MIN_CHUNKS, LinkReads, MavlinkLink, read_links
from bridge.net import TcpClientTransport, TcpReadiness, TcpServerTransport, open_transport
from bridge.rng import RngStreams
from bridge.transport import Transport

UPDATE_INTERVAL_US = 100_000
MAX_SYSID = 255


def sysid_of(index: int) -> int:
    """Boat `index` gets sysid index + 1 (`--auto-sysid`). MAVLink has 255 system ids, so in
    fleets larger than that ids repeat; each boat then needs a link of its own."""
    return index % MAX_SYSID + 1
SERIAL0 = 0
OUT_CHANNEL = 1


class SitlHost(TickLoop):
    """The boats of `cfg`, their links and the loop that drives them."""

    #: From this many links and chunks in a tick, they are split in one frame table (`read_links`).
    table_min_chunks = TABLE_MIN_CHUNKS

    def __init__(self, cfg: FleetConfig, seed: int, clock: LockstepClock | WallClock,
                 base_port: int | None = 5760, bind_host: str = "127.0.0.1",
                 out: str | Endpoint | None = None,
                 param_store: ParamStore | None = None,
                 wrap_port: Callable[[int, Transport], Transport] | None = None) -> None:
        """`wrap_port(index, transport)`, if given, stands in front of each boat's TCP port
        (an emulated radio at the boat's end)."""
        boats = cfg.resolved_boats()
        self.cfg = cfg
        self.clock = clock
        self.plane = LocalTangentPlane(cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_alt_m)
        self.fleet = Fleet([b.model for b in boats], [b.hull_params() for b in boats], [b.north_m for b in boats],
                           [b.east_m for b in boats], [math.radians(b.heading_deg) for b in boats],
                           cfg.gps, cfg.environment, RngStreams(seed))
        self.boats = [RoverAutopilot(i, sysid_of(i), self.fleet, self.plane, b, cfg)
                      for i, b in enumerate(boats)]
        if param_store is not None:  # saved parameters (usv-swarm sitl); before ids are printed
            for i, boat in enumerate(self.boats):
                param_store.attach(i, boat)
        self.dt_us = cfg.tick_us
        self.now_us = 0
        #: Boats stopped by a failure of their own, by index: what failed (see `_contain`).
        self.failures: dict[int, str] = {}
        self._live = list(self.boats)
        #: Boats with a parameter list in progress (indices): a list starts only from a
        #: message the boat handles, so the tick's sending asks these, not every boat.
        self._listing: set[int] = set()
        self._next_update_us = 0
        self._own_links: list[tuple[MavlinkLink, Port, RoverAutopilot]] = []
        self._shared_links: list[tuple[MavlinkLink, dict[int, Port]]] = []
        self._own_by_index: dict[int, MavlinkLink] = {}
        #: Own links read every tick (sockets, serial), and in-process ones woken by input.
        self._polled: list[tuple[int, tuple[MavlinkLink, Port, RoverAutopilot]]] = []
        self._woken: list[tuple[int, tuple[MavlinkLink, Port, RoverAutopilot]]] = []
        #: The polled links' bare TCP transports, asked in one system call which have work
        #: (an idle one's poll then costs no system call of its own); opened with the first.
        self._tcp: TcpReadiness | None = None
        self.streams = StreamEngine()
        self.endpoints: list[tuple[int, str]] = []
        #: Called with the new sim time after every tick's physics and telemetry (world, data
        #: plane, planners in process, recorders).
        self.tick_hooks: list[Callable[[int], None]] = []
        if base_port is not None:
            for i, boat in enumerate(self.boats):
                port = 0 if base_port == 0 else base_port + 10 * i
                transport = TcpServerTransport(Endpoint("tcp_server", bind_host, port))
                self.attach(i, wrap_port(i, transport) if wrap_port else transport, SERIAL0)
                self.endpoints.append((boat.sysid, f"tcp:{bind_host}:{transport.local_address[1]}"))
        self.out_link: MavlinkLink | None = None
        if out is not None:
            if len(self.boats) > MAX_SYSID:
                raise ValueError(f"--out carries all boats on one link, which holds at most "
                                 f"{MAX_SYSID} distinct sysids; got {len(self.boats)} boats")
            ep = parse_endpoint(out) if isinstance(out, str) else out
            self.out_link = self.attach_shared(open_transport(ep), OUT_CHANNEL)

    # ---------------------------------------------------------------- links

    def attach(self, index: int, transport: Transport, channel: int) -> MavlinkLink:
        """Serve boat `index` on its own link (a TCP port, an in-process pair...)."""
        link = MavlinkLink(transport, f"boat{index + 1}/ch{channel}")
        boat = self.boats[index]
        port = boat.add_port(link, channel)
        self.streams.add(boat, port)
        entry = (link, port, boat)
        self._own_links.append(entry)
        self._own_by_index.setdefault(index, link)
        if hasattr(transport, "on_input"):  # in-process: polled only when it has input
            order = len(self._own_links)
            transport.on_input = lambda: self._woken.append((order, entry))
            self._woken.append((order, entry))
        else:
            if type(transport) in (TcpServerTransport, TcpClientTransport):
                if self._tcp is None:
                    self._tcp = TcpReadiness()
                self._tcp.add(transport)
            self._polled.append((len(self._own_links), entry))
        return link

    def attach_shared(self, transport: Transport, channel: int) -> MavlinkLink:
        """One link carrying every boat (a ground-station UDP link)."""
        link = MavlinkLink(transport, f"shared/ch{channel}")
        ports = {i: b.add_port(link, channel) for i, b in enumerate(self.boats)}
        for i, b in enumerate(self.boats):
            self.streams.add(b, ports[i])
        self._shared_links.append((link, ports))
        return link

    def _polled_with_work(self) -> list[tuple[int, tuple[MavlinkLink, Port, RoverAutopilot]]]:
        """The polled links whose read this tick may bring something: those the readiness
        group's look (one system call for all) finds work for, those holding frames read
        ahead, and every link whose transport is not in the group. A read of any other
        would bring nothing and do nothing: leaving it out spares its poll."""
        due, grouped = self._tcp.look(), self._tcp.members
        return [e for e in self._polled
                if (t := e[1][0].transport) in due or t not in grouped or e[1][0].staged]

    def own_link(self, index: int) -> MavlinkLink:
        """Boat `index`'s own link (its TCP port or in-process pair)."""
        try:
            return self._own_by_index[index]
        except KeyError:
            raise KeyError(f"boat {index} has no own link") from None

    def detach(self, index: int) -> None:
        """Close and drop boat `index`'s own links: it goes silent, as a boat lost at sea."""
        for link, _port, boat in self._own_links:
            if boat.index == index:
                self.streams.remove_link(link)
                link.close()
        self._own_links = [e for e in self._own_links if e[2].index != index]
        self._polled = [w for w in self._polled if w[1][2].index != index]
        self._woken = [w for w in self._woken if w[1][2].index != index]
        self._own_by_index.pop(index, None)

    def links(self) -> list[MavlinkLink]:
        return [lk for lk, _, _ in self._own_links] + [lk for lk, _ in self._shared_links]

    # ---------------------------------------------------------------- the loop

    def step(self) -> None:
        """One loop tick at `now_us`, then advance sim time by one tick.

        An exception raised by one boat (handling a message, its periodic update or its
        telemetry) stops that boat alone (`_contain`); the tick goes on for the others.
        """
        now = self.now_us
        failures = self.failures
        ready = self._polled if self._tcp is None else self._polled_with_work()
        if self._woken:  # in attach order, each link once, as a loop over every link would go
            ready = sorted(dict(ready + self._woken).items())
            self._woken = []
        # All links read at once; a stopped (or unpowered, or deaf) boat's input is drained and dropped.
        reads = read_links([link for _order, (link, _port, _boat) in ready], self.table_min_chunks)
        counts = reads.counts()
        heard = []  # (k, link, port, boat) of the boats that hear what link k brought
        for k, (_order, (link, port, boat)) in enumerate(ready):
            if counts[k] and boat.index not in failures and boat.powered and boat.radio_rx:
                heard.append((k, link, port, boat))
        heard = self._take_setpoints(heard, reads, now)
        for k, link, port, boat in heard:
            for peer, frame in reads.frames(k):
                msg = self._decode(link, frame)
                if msg is None:
                    continue
                try:
                    boat.receive(port, peer, frame, msg, now)
                except Exception as exc:  # contained to this boat, reported
                    self._contain(boat, f"handling {msg.get_type()}", exc)
                    break
            self._note_listing(boat)
        by_sysid = None  # built only on ticks where a shared link has input
        for link, ports in self._shared_links:
            for peer, frame in link.poll():
                msg = self._decode(link, frame)
                if msg is None:
                    continue
                if by_sysid is None:
                    by_sysid = {b.sysid: b for b in self._live}
                target = getattr(msg, "target_system", 0)
                targets = list(self._live) if target == 0 else [by_sysid.get(target)]
                for boat in targets:
                    if boat is None or boat.index in failures or not (boat.powered and boat.radio_rx):
                        continue
                    try:
                        boat.receive(ports[boat.index], peer, frame, msg, now)
                    except Exception as exc:  # contained to this boat, reported
                        self._contain(boat, f"handling {msg.get_type()}", exc)
                    self._note_listing(boat)
        if now >= self._next_update_us:
            due = self._updates_due(now)
            for boat in list(self._live):
                if not boat.powered:
                    continue
                if not due[boat.index]:
                    boat.now_us = now  # as its loop would have set it
                    continue
                try:
                    boat.update(now)
                except Exception as exc:  # contained to this boat, reported
                    self._contain(boat, "in its update", exc)
            self._next_update_us = now + UPDATE_INTERVAL_US
        self.fleet.step(now, self.dt_us / 1e6)
        self.now_us = now + self.dt_us
        if isinstance(self.clock, LockstepClock):
            self.clock.advance_us(self.dt_us)
        self.streams.send_due(self.now_us, self._contain)
        for index in sorted(self._listing):  # in the fleet's order, as a loop over every boat
            boat = self.boats[index]
            if index in failures or not boat.param_protocol.listing:
                self._listing.discard(index)
            elif boat.transmitting:
                try:
                    boat.param_protocol.send_lists()
                except Exception as exc:  # contained to this boat, reported
                    self._contain(boat, "sending parameters", exc)
        for hook in self.tick_hooks:  # after the tick's telemetry is out, as a peer process sees it
            hook(self.now_us)

    def _note_listing(self, boat: RoverAutopilot) -> None:
        if boat.param_protocol.listing:
            self._listing.add(boat.index)

    def _updates_due(self, now_us: int) -> list[bool]:
        """By boat index, whose 10 Hz loop has anything to do (`UpdateSchedule.due`)."""
        return self.fleet.updates.due(now_us, self.fleet).tolist()

    @staticmethod
    def _take_setpoints(heard: list, reads: LinkReads, now_us: int) -> list:
        """The planners' setpoints in one batch (`receive_setpoints`), for the boats that
        heard nothing else this tick (on any of their links, in link order), decoded
        straight from the tick's frame table where it holds them; what is left goes message
        by message."""
        if not heard:
            return heard
        links_of: dict[int, tuple[RoverAutopilot, list[int]]] = {}  # boat index -> (boat, its links heard)
        for k, _, _, boat in heard:
            entry = links_of.get(boat.index)
            if entry is None:
                links_of[boat.index] = (boat, [k])
            else:
                entry[1].append(k)
        only = reads.only(SETPOINT_MSGID)
        entries = [e for e in links_of.values() if all(only[k] for k in e[1])]
        if not entries:
            return heard
        counts = reads.counts()
        taken = receive_setpoints([b for b, _ in entries], reads.columns([k for _, ks in entries for k in ks]),
                                  [sum(counts[k] for k in ks) for _, ks in entries], now_us)
        done = {b.index for (b, _), ok in zip(entries, taken) if ok}
        return [h for h in heard if h[3].index not in done] if done else heard

    def _contain(self, boat: RoverAutopilot, doing: str, exc: Exception) -> None:
        """Stop `boat` after an exception of its own, as a crashed autopilot stops.

        Like ArduPilot's internal-error report, the boat first sends a CRITICAL STATUSTEXT
        ("Internal Error: ...", on every link) and cuts its motors; then it stops responding:
        no heartbeats, telemetry or replies, its input drained and dropped, its links left
        open (closing a socket that holds unread input resets it and could lose the text).
        A ground station sees the text and then link loss. Recorded in `failures`.
        """
        self.failures[boat.index] = f"{doing}: {type(exc).__name__}: {exc}"
        self._live = [b for b in self._live if b is not boat]
        with contextlib.suppress(Exception):  # a boat too broken to report is stopped anyway
            boat.disarm(announce=False)
        with contextlib.suppress(Exception):
            boat.send_text(M.MAV_SEVERITY_CRITICAL,
                           f"Internal Error: {type(exc).__name__} {doing}; autopilot stopped")
        boat.silent = True

    @staticmethod
    def _decode(link: MavlinkLink, frame):
        try:
            return decode(frame)
        except Exception:  # a checked frame pymavlink still cannot build: count, drop
            link.counters.decode_errors += 1
            return None

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Run paced to a `WallClock` until `should_stop()` (checked at least every 50 ms)."""
        clock = self.clock
        if not isinstance(clock, WallClock):
            raise TypeError("SitlHost.run needs a WallClock; use step/run_until for lock-step")
        while clock.sleep_until(self.now_us, should_stop) and not should_stop():
            self.step()

    def close(self) -> None:
        for link in self.links():
            link.close()
        if self._tcp is not None:
            self._tcp.close()
