"""The `processes` deployment: the boats side in this process (SITL host, world, the embedded
Zenoh router), the planner side in other processes (one central, or one per boat), MAVLink
over TCP on loopback and the data plane over Zenoh, stepped by a conservative clock
protocol with lookahead (as in parallel discrete-event simulation).

Clock protocol (JSON on Zenoh, keys `usv/<fleet>/clock/go` and `usv/<fleet>/clock/ack/<n>`):
each tick the coordinator waits until the boats hold every command frame the planners
reported sending, steps the boats, then announces `go` with the sim time and what the boats
side has sent so far - MAVLink frames per boat link, data-plane samples per stream and source
(plus what the planners reported publishing) - and the boats' true positions (the range of
emulated links); a `go` gives only the counts that changed since the one before, which the
planners add up (most ticks only a few boats send). Each planner waits until its links and
subscriptions hold all of that, steps, and acknowledges with what it sent and its lookahead:
the earliest sim time at which it may next send anything others wait for (its next planner
iteration, setpoint refresh, heartbeat, and, if another planner process hears them, state or
track share; `PlannerSide.quiet_until_us`). Until then it sends none of that, so the
coordinator steps the boats on without waiting, and the planner acknowledges again only
when its lookahead is reached or a `go` says `sync`. The two sides then run side by side,
the planners a few ticks behind, and a run is still the same run as in process: the same
seed gives the same summary.json and timeseries.csv.

The lookahead assumes that what the planners hear changes nothing that makes them answer at
once. That holds while every boat is GUIDED, armed and on the air (`BoatsSide.settled`), so
a tick in which one is not is a `sync` tick, lock-step as before; so is every tick of a run
with scheduled faults, or with boat-to-planner MAVLink that reorders (a stale heartbeat
overtaking a newer one can make a planner command at once). A planner that sends before the
lookahead it announced fails the run rather than let it differ.

A planner process steps behind the boats, so its sockets may already hold what the boats
sent in later ticks. Each `go` therefore also caps what the planner takes in that tick: the
frames of each boat link and the samples of each source up to the counts the `go` gives
(`EmulatedTransport.admit_in` before an emulated inbound radio, `MavlinkLink.admit_frames`
on a plain link, `StreamSubscription.admit_until`); the rest wait for their own tick, so
they enter an emulated link, or reach a planner, when they would in process. So a boat's
state a planner announces between its lookaheads holds the position of its own tick.

A planner process that holds every boat's planner (per boat, `planner_processes: 1`) is the
only one to hear its boats' announcements and shared tracks: it counts what its own
subscriptions must have received from them itself, so they bind no lookahead and only its
MAVLink does (on paper_20_targets the boats wait at about half as many ticks).

Emulated links run in the planner processes, on the tick's sim time: the waits count what
reached a link (frames before the inbound emulator, samples before the stream links) and
the planners report the frames their outbound emulators put on the wire. A frame held by an
outbound emulator goes on the wire when it is due, so a lookahead ends there at the latest.

A dead or silent participant never hangs the run (`usv_swarm.supervise`): every wait of the
coordinator watches the planner processes' exit and the stop request, and has a deadline; a
`stop` ends the planners' waits too, and each planner exits with its coordinator. The run
then ends `failed` or `interrupted` with its files written as far as it got.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import signal
from collections.abc import Sequence
from multiprocessing import forkserver
from pathlib import Path

import yaml

from autopilot_sim.sitl_host import sysid_of
from autopilot_sim.warm import warm as warm_fleet
from bridge.clock import CpuStopwatch, Stopwatch, WallClock, poll_until
from bridge.config import from_dict, to_dict
from bridge.dataplane import DataPlaneFactory
from bridge.endpoint import parse_endpoint
from bridge.geodesy import LocalTangentPlane
from bridge.link_accounting import LINK_CSV, IterationMeter, class_totals, link_rows, records
from bridge.linkem import EmulatedTransport
from bridge.net import TcpClientTransport, TcpReadiness
from bridge.pubsub import QoS
from bridge.recording import salvage_tlog, write_atomic, write_csv
from bridge.rng import RngStreams
from bridge.stream_links import RadioPositions
from swarm_planner.ports import BoatSpec
from usv_swarm.boats_side import BoatsSide
from usv_swarm.links import emulate_mavlink, gcs_link, stream_links_for
from usv_swarm.mission_config import MissionConfig
from usv_swarm.planner_side import PlannerSide
from usv_swarm.results import RunEnd, failed_by, write_results
from usv_swarm.run_observer import RunObserver, RunRecord
from usv_swarm.supervise import RunStopped, Supervisor, exit_with

CLOCK_QOS = QoS(congestion="block", priority="real_time")  # batched: an express put costs 10x the CPU
START_TIMEOUT_S = 30.0
SILENT_PLANNER_S = 60.0  # a live planner process that says nothing for this long fails the run
SILENT_COORDINATOR_S = 120.0  # a planner whose coordinator says nothing for this long gives up
#: A `go` goes at least this often (wall time) however little the ticks tell, so a planner
#: never takes a slow run (a small --speedup) for a silent coordinator.
GO_AT_LEAST_EVERY_S = 1.0
MATCH_STEP_S = 0.05  # matching-status waits in short slices, so stop requests are seen
REPORT_TIMEOUT_S = 10.0  # the planners' reports after a complete run
STOPPING_REPORT_TIMEOUT_S = 1.0  # ... after a stop or a failure (SIGINT/SIGTERM: stopped within 2 s)


def _keys(fleet: str) -> tuple[str, str]:
    return f"usv/{fleet}/clock/go", f"usv/{fleet}/clock/ack"


def _wait(cond, what: str, timeout_s: float = 60.0, wake=None) -> None:
    """Poll until `cond()` (`poll_until`: a planner that has caught up leaves the CPU to the
    boats' side it waits for; `wake` blocks until a message may have come); a participant
    that stays silent for `timeout_s` is an error."""
    if not poll_until(cond, timeout_s, wake=wake):
        raise TimeoutError(f"processes deployment: timed out waiting for {what}")


def _received(sub) -> int:
    """What has reached a subscription from the sources it listens to (before its links)."""
    if sub.source == "*":
        return sum(sub.arrived_from.values())
    return sub.arrived_from.get(sub.source, 0)


def _frames_in(link) -> int:
    """MAVLink frames that have reached one end of a boat's link (a `MavlinkLink` or its
    recording), before its inbound emulator, if any."""
    t = link.transport
    return t.arrived_in if isinstance(t, EmulatedTransport) and t.inbound is not None else link.counters.frames_in


def _frames_sent(link, transport) -> int:
    """MAVLink frames the planner has put on the wire to a boat (after its outbound emulator)."""
    if isinstance(transport, EmulatedTransport):
        return transport.released_out
    return link.link.counters.frames_out


def _stream_source(key: str) -> tuple[str, int]:
    """(stream, source sysid) of a `stream/source` key of `published` (0: the truth)."""
    stream, _, source = key.rpartition("/")
    return stream, int(source)


class _Told:
    """Counts (MAVLink frames per boat, samples per `stream/source`) as the `go`s tell them:
    each carries only the counts that changed since the one before, so a tick with little
    news is a short message; a planner adds them up in order (`_Heard`)."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}

    def changes(self, counts: dict[str, int]) -> dict[str, int]:
        last = self._last
        out = {key: n for key, n in counts.items() if last.get(key) != n}
        last.update(out)
        return out


class _Heard:
    """What the `go`s taken so far tell, added up: frames per boat (sysid as a string) and
    samples published by stream, then source sysid."""

    def __init__(self) -> None:
        self.frames: dict[str, int] = {}
        self.published: dict[str, dict[int, int]] = {}

    def take(self, go: dict) -> None:
        self.frames.update(go["frames"])
        for key, n in go["published"].items():
            stream, source = _stream_source(key)
            self.published.setdefault(stream, {})[source] = n


def _admit(rows, subs, frames: dict[str, int], published: dict[str, dict[int, int]]) -> None:
    """Cap what the planner takes in a tick at what the boats and the planners had sent by
    it (the `go`s' `frames`, and `published` by stream, added up: `_Heard`): later frames
    and samples wait. The count caps the frames that enter an emulated inbound radio, or on
    a plain link (which loses nothing) the frames handed to the planner
    (`MavlinkLink.admit_frames`): of the links of `rows` ((link, transport, grouped, name)
    each; a cap holds until the count changes), and of every subscription."""
    for lk, t, _, name in rows:
        if isinstance(t, EmulatedTransport) and t.inbound is not None:
            t.admit_in = frames[name]
        else:
            lk.link.admit_frames = frames[name]
    for sub in subs:
        sub.admit_until(published.get(sub.stream, {}))


def _expected(subs, published: dict[str, dict[int, int]]) -> list[int]:
    """What each of `subs` must have received by a tick whose `go` says `published` (by
    stream): its source's count, or for a subscription to every source (`*`) its stream's
    total, summed once a stream."""
    totals = {stream: sum(counts.values()) for stream, counts in published.items()}
    return [totals.get(sub.stream, 0) if sub.source == "*" else published.get(sub.stream, {}).get(sub.source, 0)
            for sub in subs]


def _reorders(mavlink_cfg, direction: str, sysids) -> bool:
    """Whether some boat's MAVLink link reorders frames in `direction` ("up" or "down")."""
    return any((m := mavlink_cfg.model(direction, s)) is not None and m.reorder_prob > 0 for s in sysids)


def uplink_at_boats(mavlink_cfg, sysids) -> bool:
    """Whether the planner-to-boat radio is emulated at the boats' end (`UplinkAtBoats`): so
    unless it reorders, because frames a boat reads in one tick then come out in due order,
    where at the planner's end those the radio released before the planner's sends come
    first."""
    return not _reorders(mavlink_cfg, "up", sysids)


class UplinkAtBoats:
    """The planners' uplinks emulated where the boats read them (`emulate_mavlink` at the
    boat's end), so a frame the radio holds goes to the boat when it is due, with no planner
    to release it and no lookahead to end there. The frames enter the link when the boats
    read them: the tick the planner sent them, as in process. The link figures of each of
    the planner side's iterations are taken once the boats have read what the planners sent
    in it, and joined to the planners' rows (`write_results`)."""

    def __init__(self, cfg: MissionConfig, positions: RadioPositions, now_us) -> None:
        self.cfg = cfg
        self.positions = positions
        self.now_us = now_us
        self.entries: list = []
        self.meter = IterationMeter(cfg.emulated_classes(), lambda: self.entries)
        self.period_us = int(round(cfg.planner.iteration_s * 1e6))
        self.rows: list[dict] = []
        self._next_us = 0

    def wrap(self, index: int, transport):
        """Boat `index`'s TCP port behind its uplink emulator (`SitlHost`'s `wrap_port`)."""
        t, entries = emulate_mavlink(self.cfg.link_sections()[0], transport, sysid_of(index), self.cfg.seed,
                                     self.now_us, self.positions, ("up",), at="boat")
        self.entries.extend(entries)
        return t

    def read(self, planner_step_us: int) -> None:
        """The boats have read what the planners sent at their step at `planner_step_us`:
        if the planner side ended an iteration there (its rule: the first step at or after
        the previous one's end plus the period), take the iteration's link figures."""
        if planner_step_us > 0 and planner_step_us >= self._next_us:
            self.rows.append(self.meter.columns())
            self._next_us = planner_step_us + self.period_us


def _reported(latest: dict[int, dict]) -> tuple[dict[int, int], dict[str, int]]:
    """What the planners' latest acknowledgements say they sent: MAVLink frames per boat,
    and samples per `stream/source`."""
    sent: dict[int, int] = {}
    published: dict[str, int] = {}
    for ack in latest.values():
        sent.update({int(s): c for s, c in ack.get("frames", {}).items()})
        published.update(ack.get("published", {}))
    return sent, published


def _await_commands(supervisor: Supervisor, host, sysids, sent: dict[int, int]) -> None:
    """Wait until every boat's link holds the frames its planner reported sending."""
    for i, s in enumerate(sysids):
        link, want = host.own_link(i), sent.get(s, 0)
        if _frames_in(link) >= want:
            continue
        # read ahead only while frames are missing: the host's own poll must see the link
        # exactly as in process (a client's arrival included)
        supervisor.wait(lambda link=link, want=want: link.prefetch() or _frames_in(link) >= want,
                        f"boat {s}'s commands", SILENT_PLANNER_S)


class _Clock:
    """The coordinator's clock messages as a planner receives them: `go`s in order, and
    whether a stop came (the run is over, normally or not: the planner reports at once).

    The coordinator leaves out the `go` of a tick that tells nothing new and needs no
    acknowledgement (`_goes_out`): three ticks in four of a settled mission, whose
    boats' telemetry falls on the same ticks. The next `go` stands for them, and they are
    pending before it, each `tick_us` after the one before, as the `go`s they would have been."""

    def __init__(self, sub, tick_us: int) -> None:
        self.sub = sub
        self.tick_us = tick_us
        self.pending: list[dict] = []
        self.stopped = False
        self._next_k = 0  # the tick after the last one pending

    def poll(self) -> bool:
        """Take what arrived; True if a `go` is pending or a stop came."""
        for sample in self.sub.poll():
            msg = json.loads(sample.payload)
            if msg.get("stop"):
                self.stopped = True
                continue
            k, now_us = msg["k"], msg["now_us"]
            self.pending.extend({"k": j, "now_us": now_us - (k - j) * self.tick_us, "published": {},
                                 "sync": False, "frames": {}} for j in range(self._next_k, k))
            self.pending.append(msg)
            self._next_k = k + 1
        return self.stopped or bool(self.pending)


def _told_nothing(go: dict) -> bool:
    """Whether a `go` carries no news for a planner: no count moved, no positions, and no
    sync point (a planner steps such a tick as one it had been told of)."""
    return not (go["frames"] or go["published"] or go["sync"] or "positions" in go)


def _goes_out(go: dict, covered: bool, since_last_go_s: float) -> bool:
    """Whether the coordinator sends a tick's `go`: unless it tells nothing, the planners'
    lookahead covers the tick (no acknowledgement is awaited) and one went out less than
    `GO_AT_LEAST_EVERY_S` ago."""
    return not (_told_nothing(go) and covered and since_last_go_s < GO_AT_LEAST_EVERY_S)


def _planner_main(cfg_data: dict, router: str, urls: dict, own: list[int], specs: dict, record_dir: str,
                  index: int, conn, coordinator_pid: int) -> None:
    """A planner process: exits with the coordinator, leaves Ctrl-C (sent to the whole
    process group) to it, and sends its report - or its error - over `conn`."""
    exit_with(coordinator_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _plan(cfg_data, router, urls, own, specs, record_dir, index, conn.send)
    except Exception as exc:
        conn.send({"error": failed_by(exc).reason})
        raise


def _plan(cfg_data: dict, router: str, urls: dict, own: list[int], specs: dict, record_dir: str,
          index: int, send) -> None:
    """A planner process's work: its links, pictures and planners, stepped on the
    coordinator's go until its stop; `send`s the report as soon as its logs are closed
    (closing the Zenoh sessions takes a while: the coordinator need not wait for it)."""
    cpu = CpuStopwatch()  # what this process costs, in the summary's wall.cpu_s
    cfg = from_dict(MissionConfig, cfg_data, source="processes")
    z = dataclasses.replace(cfg.dataplane.zenoh, connect=(router,))
    factory = DataPlaneFactory(dataclasses.replace(cfg.dataplane, transport="zenoh", zenoh=z))
    plane = LocalTangentPlane(cfg.fleet.origin_lat_deg, cfg.fleet.origin_lon_deg, cfg.fleet.origin_alt_m)
    now = {"us": 0}
    epoch_us = int(cfg.fleet.epoch_unix_s * 1e6)
    sysids = sorted(int(s) for s in specs)
    mine = own if cfg.mode == "per_boat" else sysids
    mavlink_cfg, dataplane_link = cfg.link_sections()
    positions = RadioPositions(dataplane_link.station_ne_m)
    transports, entries, opened = [], [], []
    directions = ("down",) if uplink_at_boats(mavlink_cfg, sysids) else ("up", "down")
    for s in mine:
        t, e = emulate_mavlink(mavlink_cfg, TcpClientTransport(parse_endpoint(urls[str(s)])), s, cfg.seed,
                               lambda: now["us"], positions, directions)
        transports.append(t)
        entries.extend(e)
    links = [gcs_link(cfg, t, s, plane, Path(record_dir), lambda: epoch_us + now["us"]) for t, s in zip(transports, mine)]

    def link_entries():
        return entries + [e for sl in opened for e in sl.emulators]
    meter = IterationMeter(cfg.emulated_classes(), link_entries)
    side = PlannerSide(cfg, RngStreams(cfg.seed), factory, sysids,
                       {int(s): BoatSpec(**v) for s, v in specs.items()}, links, own=mine, record=True,
                       links_for=stream_links_for(dataplane_link, cfg.seed, lambda: now["us"], positions, opened),
                       link_columns=meter.columns)
    clock_session = factory.open().pubsub
    go_key, ack_key = _keys(cfg.dataplane.fleet)
    clock = _Clock(clock_session.subscribe(go_key, woken=True), cfg.fleet.tick_us)  # a go wakes its waiting planner at once
    ack = clock_session.publisher(f"{ack_key}/{index}", CLOCK_QOS)
    subs = side.subscriptions()
    pubs = {f"state/{p.sysid}": p.state_pub for p in side.boat_planners}
    pubs.update({f"tracks/{s}": pic.tracks_pub for s, pic in side.pictures.items() if s is not None})
    ack.wait_matched(START_TIMEOUT_S)
    ack.put(json.dumps({"k": -1, "published": {k: 0 for k in pubs}}).encode())  # its sources, none sent yet
    try:
        _step_on_the_clock(side, clock, ack, links, transports, mine, subs, pubs, now, positions,
                           heard_elsewhere=set(own) != set(sysids))
        report = {**side.report(), "links": records(link_entries()), "cpu_s": cpu.elapsed_s}
    finally:
        side.close()
    try:
        send(report)
    finally:
        factory.close()


def _step_on_the_clock(side, clock, ack, links, transports, mine, subs, pubs, now, positions,
                       heard_elsewhere: bool = True) -> None:
    """Step the planner side on each `go` until the coordinator's stop: wait for the tick's
    frames and samples, step, and acknowledge with what was sent and the new lookahead when
    the last one is reached or the tick is a sync point (between the two, nothing promised is sent).

    What this process's own publishers have sent, its subscriptions wait for as counted here
    (a `go` can only repeat what an acknowledgement said). Unless other planner processes
    hear them (`heard_elsewhere`), its samples then bind no lookahead: only its MAVLink does."""
    promise = LookaheadPromise(side, [t for t in transports if isinstance(t, EmulatedTransport)], heard_elsewhere)
    heard = _Heard()
    names = [str(s) for s in mine]  # the boats' keys in the clock's messages
    position = {name: k for k, name in enumerate(names)}
    own_sources = [(*_stream_source(key), pub) for key, pub in pubs.items()]
    tcp = TcpReadiness()  # which bare TCP links have input, in one system call per look
    try:
        grouped = [type(t) is TcpClientTransport for t in transports]
        for t, g in zip(transports, grouped):
            if g:
                tcp.add(t)
        rows = list(zip(links, transports, grouped, names))
        emulated = {k for k, g in enumerate(grouped) if not g}  # read at every wait
        while True:
            _wait(clock.poll, "the coordinator's next tick", SILENT_COORDINATOR_S, clock.sub.wait)
            if clock.stopped:
                break
            go = clock.pending.pop(0)
            heard.take(go)
            frames, published = heard.frames, heard.published
            for stream, source, pub in own_sources:  # all it sent by the last tick
                published.setdefault(stream, {})[source] = pub.sent
            now["us"] = go["now_us"]  # what arrives now enters its link at this tick, as in process
            if "positions" in go:
                positions.record(go["now_us"], *zip(*[(s, (n, e)) for s, n, e in go["positions"]]))

            # what each link and subscription must have brought, fixed for the tick (not
            # recounted at every poll of the wait): a link whose count this `go` left as it
            # was held its frames at the last wait already (counts only grow)
            changed = [rows[k] for k in sorted(emulated.union(position[n] for n in go["frames"] if n in position))]
            due = [(lk, t, g, frames[name]) for lk, t, g, name in changed]
            expected = list(zip(subs, _expected(subs, published)))
            _admit(changed, subs, frames, published)

            def ready(due=due, expected=expected):
                # a bare TCP link is read only while it lacks frames (and has input): one
                # that holds the tick's frames already, read ahead at an earlier tick (the
                # planner steps behind the boats), hands them out as staged at its poll
                short = [g and _frames_in(lk.link) < n for lk, _, g, n in due]
                with_work = tcp.due() if any(short) else ()
                for (lk, t, g, _), lacks in zip(due, short):
                    if not g or (lacks and t in with_work):
                        lk.link.prefetch()
                for sub, n in expected:  # the same for a subscription without links
                    if sub.emulated or _received(sub) < n:
                        sub.prefetch()
                return (all(_frames_in(lk.link) >= n for lk, _, _, n in due)
                        and all(_received(sub) >= n for sub, n in expected))

            # a stop while waiting (another participant was lost): report what we have
            _wait(lambda: ready() or (clock.poll() and clock.stopped), f"tick {go['k']} data", SILENT_COORDINATOR_S)
            if clock.stopped:
                break
            side.step(go["now_us"])
            # what the promise covers, as sums: every count only grows, so the sums hold
            # exactly when no count moved
            sent = (sum(_frames_sent(lk, t) for lk, t in zip(links, transports)),
                    sum(lk.link.counters.frames_out for lk in links),
                    sum(p.sent for p in pubs.values()) if heard_elsewhere else 0)
            if promise.kept(go["now_us"], go["sync"], sent):
                continue
            ack.put(json.dumps({"k": go["k"], "frames": {name: _frames_sent(lk, t) for lk, t, _, name in rows},
                                "published": {k: p.sent for k, p in pubs.items()},
                                "quiet_until_us": promise.until_us}).encode())
    finally:
        tcp.close()


class LookaheadPromise:
    """A planner side's promise to send nothing before its lookahead (MAVLink, and with
    `samples` its data-plane samples), tick by tick. `kept` is True for a tick inside the
    last promise (nothing to acknowledge), and raises if the side sent what it promised not
    to (`sent`: whatever counts that, sent and put on the wire): the boats have run on, so
    the run would differ from in process. At a sync point or once the
    lookahead is reached it takes a new promise (`PlannerSide.quiet_until_us`, and no later
    than a frame its emulated links still hold is due on the wire) and is False: acknowledge."""

    def __init__(self, side: PlannerSide, emulated: Sequence[EmulatedTransport] = (), samples: bool = True) -> None:
        """`samples`: whether the side's data-plane samples are promised too (someone in
        another process hears them; `PlannerSide.quiet_until_us`)."""
        self.side = side
        self.emulated = list(emulated)
        self.samples = samples
        self.until_us = 0
        self._said = None  # what the side had sent when it promised

    def kept(self, now_us: int, sync: bool, sent) -> bool:
        if now_us < self.until_us and not sync:
            if sent != self._said:
                raise RuntimeError(f"processes deployment: the planner side sent at {now_us} us, "
                                   f"before the lookahead it announced ({self.until_us} us)")
            return True
        releases = [t.next_release_us for t in self.emulated]
        self.until_us = min([self.side.quiet_until_us(now_us, self.samples)] + [r for r in releases if r is not None])
        self._said = sent
        return False


def _covers(ack: dict, k: int, now_us: int, sync: bool) -> bool:
    """Whether a planner's latest acknowledgement covers tick `k` (at `now_us`): it is that
    tick's, or it promised to send nothing until later and the tick is no sync point."""
    return ack.get("k") == k or (not sync and ack.get("quiet_until_us", 0) > now_us)


def _planner_groups(cfg: MissionConfig, planner_processes: int | None, source: str) -> int | None:
    """How many planner processes the boats' planners are split into (None: one a boat)."""
    if planner_processes is None:
        return None
    boats = len(cfg.fleet.resolved_boats())
    if cfg.mode != "per_boat":
        raise ValueError(f"{source}: planner_processes applies to per-boat planning; "
                         f"the central planner is one process (mode is {cfg.mode!r})")
    if not 1 <= planner_processes <= boats:
        raise ValueError(f"{source}: planner_processes must be 1..{boats} (one process per boat at most), "
                         f"got {planner_processes}")
    return planner_processes


def _split(sysids: list[int], n: int) -> list[list[int]]:
    """`sysids` in `n` runs of consecutive ones, sizes differing by one at most."""
    size, extra = divmod(len(sysids), n)
    groups, at = [], 0
    for g in range(n):
        end = at + size + (g < extra)
        groups.append(sysids[at:end])
        at = end
    return groups


def _planner_context():
    """Where planner processes come from: forked from a server process that has imported
    this module once and loaded the tracker's kernels (`planner_preload`), so that each
    starts with its imports done and the kernels' code in memory instead of spending more
    than a CPU second on them (a run with a planner process a boat spawned 20), the server
    started now, importing while the boats' side is built. Like spawn, and unlike a fork of
    the coordinator, a child holds none of the coordinator's sessions, sockets or threads."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([__name__, "usv_swarm.planner_preload"])
    forkserver.ensure_running()
    return ctx


def _whose(own: list[int]) -> str:
    return f"boat {own[0]}" if len(own) == 1 else f"boats {own[0]}-{own[-1]}"


def run_processes(cfg: MissionConfig, out: Path, should_stop=lambda: False, progress=None,
                  source: str = "mission", figures: bool = True, speedup: float | None = None,
                  observer: RunObserver | None = None, planner_processes: int | None = None) -> dict:
    """Run `cfg` as a multi-process co-simulation; writes the same run directory as
    `run_mission` and returns the summary. `observer` hears of each iteration the boats'
    side records (the truth: tracks and the planners' rows stay in their processes until
    the end). Per boat, the boats' planners run in `planner_processes` processes (default:
    one a boat, as on boats of their own; fewer share a machine's cores better), each
    holding a run of consecutive sysids; the results are the same either way."""
    groups_n = _planner_groups(cfg, planner_processes, source)
    if cfg.external or cfg.targets_from != "tracks":
        raise ValueError(f"{source}: the processes deployment runs simulated boats with trackers "
                         "(external endpoints and sensed_truth run in process)")
    ranged = cfg.ranged_links()
    mavlink_cfg = cfg.link_sections()[0]
    sysids = range(1, len(cfg.fleet.resolved_boats()) + 1)
    reorders = _reorders(mavlink_cfg, "down", sysids)
    if any((m := mavlink_cfg.model("up", s)) is not None and m.corrupt_prob > 0 for s in sysids):
        raise ValueError(f"{source}: corrupting planner-to-boat MAVLink runs in process only: a corrupted frame "
                         "can hold a boat's parser until more bytes come, which lock-step counts cannot foresee")
    out = Path(out)
    (out / "mavlink").mkdir(parents=True, exist_ok=True)
    watch, cpu = Stopwatch(), CpuStopwatch()
    ctx = _planner_context()
    zcfg = dataclasses.replace(cfg, dataplane=dataclasses.replace(cfg.dataplane, transport="zenoh"))
    factory = DataPlaneFactory(zcfg.dataplane)
    radio_positions = RadioPositions(cfg.link_sections()[1].station_ne_m)
    uplink = UplinkAtBoats(cfg, radio_positions, lambda: boats.host.now_us) \
        if cfg.emulated_classes() and uplink_at_boats(mavlink_cfg, sysids) else None
    boats = BoatsSide(zcfg, RngStreams(cfg.seed), factory, source, base_port=0, record=True,
                      wrap_port=uplink.wrap if uplink is not None else None)
    host = boats.host
    if uplink is not None and uplink.entries:
        if ranged:  # the distance a frame is sent over, as the planner's end records it
            host.tick_hooks.append(lambda now: radio_positions.record(now, boats.sysids, boats.snapshot().true_ne_m))
        host.tick_hooks.append(lambda now: uplink.read(now - host.dt_us))
    else:
        uplink = None
    if speedup is not None:  # real time: the coordinator paces every tick to the wall clock
        host.tick_hooks.append(WallClock(speedup).sleep_until)
    host.tick_hooks.append(boats.after_step)
    urls = {str(s): url for s, url in host.endpoints}
    specs = {str(s): dataclasses.asdict(sp) for s, sp in boats.specs.items()}
    groups = _split(list(boats.sysids), groups_n or len(boats.sysids)) if cfg.mode == "per_boat" \
        else [list(boats.sysids)]
    clock = factory.open_local().pubsub
    go_key, ack_key = _keys(cfg.dataplane.fleet)
    ack_sub = clock.subscribe(f"{ack_key}/*", woken=True)  # an acknowledgement wakes the waiting coordinator
    go_pub = clock.publisher(go_key, CLOCK_QOS)
    supervisor = Supervisor(should_stop)
    warm_fleet()  # its kernels load while the fork server imports (starting a planner waits for it)
    for n, own in enumerate(groups):
        parent, child = ctx.Pipe()
        joined = dataclasses.replace(zcfg, dataplane=factory.client_config)  # the router's credentials too
        p = ctx.Process(target=_planner_main, args=(to_dict(joined), factory.router_endpoint, urls, own, specs,
                                                    str(out), n, child, os.getpid()), daemon=True)
        p.start()
        supervisor.add(f"planner process {n} ({_whose(own) if cfg.mode == 'per_boat' else 'central'})",
                       p, parent, child)
    latest: dict[int, dict] = {}
    acks = 0  # acknowledgements taken so far

    def collect():
        nonlocal acks
        for sample in ack_sub.poll():
            n = int(sample.key.rsplit("/", 1)[1])
            latest[n] = json.loads(sample.payload)
            acks += 1

    def covered(k: int, now_us: int, sync: bool) -> bool:
        return all(_covers(latest.get(n, {}), k, now_us, sync) for n in range(len(groups)))

    end = RunEnd()
    k = waits = syncs = gos = 0  # ticks stepped, those that waited for the planners' acknowledgements, sync points, gos sent
    try:
        supervisor.wait(lambda: collect() or len(latest) == len(groups), "the planner processes to start",
                        START_TIMEOUT_S * 2)
        for pub in [*boats.publisher.detection_pubs.values(), boats.publisher.truth_pub]:
            supervisor.wait(lambda pub=pub: pub.wait_matched(MATCH_STEP_S), "the planners' subscriptions",
                            START_TIMEOUT_S)
        end_us = int(cfg.duration_s * 1e6)
        lookahead = not cfg.faults and not reorders  # else every tick is a sync point (lock-step)
        was_settled = False
        told = 0
        record = RunRecord(boats.recorder.truth_rows, [], [], boats.recorder.rows, [],
                           {s: spec.radius_m for s, spec in boats.specs.items()})
        awaited = -1  # the acknowledgements whose command frames every link was seen to hold
        published_by_planners: dict[str, int] = {}
        detection_keys = [(f"detections/{s}", p) for s, p in boats.publisher.detection_pubs.items()]
        boat_keys = [str(s) for s in boats.sysids]
        told_frames, told_published = _Told(), _Told()
        since_go = Stopwatch()
        while host.now_us < end_us:
            supervisor.check()
            if awaited != acks:  # links only gain frames: with no new report, they still hold them
                awaited = acks
                sent, published_by_planners = _reported(latest)
                _await_commands(supervisor, host, boats.sysids, sent)
            host.step()
            if observer is not None and len(boats.recorder.rows) > told:
                told = len(boats.recorder.rows)
                observer.iteration(record)
            published = {key: p.sent for key, p in detection_keys}
            published["truth/0"] = boats.publisher.truth_pub.sent
            published.update(published_by_planners)
            settled = lookahead and boats.settled()
            sync = not (settled and was_settled) or host.now_us >= end_us  # the last tick: every report
            was_settled = settled
            syncs += sync
            frames = {key: host.own_link(i).counters.frames_out for i, key in enumerate(boat_keys)}
            go = {"k": k, "now_us": host.now_us, "published": told_published.changes(published), "sync": sync,
                  "frames": told_frames.changes(frames)}
            if ranged:  # range models in the planner processes need where the boats are
                go["positions"] = [[s, float(n), float(e)] for s, (n, e) in zip(boats.sysids, boats.snapshot().true_ne_m)]
            collect()
            now_covered = covered(k, host.now_us, sync)
            if _goes_out(go, now_covered, since_go.elapsed_s):  # else the next go stands for it
                go_pub.put(json.dumps(go).encode())
                gos += 1
                since_go = Stopwatch()
            if not now_covered:
                waits += 1
                supervisor.wait(lambda k=k, now_us=host.now_us, sync=sync: collect() or covered(k, now_us, sync),
                                f"tick {k} acknowledgements", SILENT_PLANNER_S, ack_sub.wait)
            k += 1
            if progress is not None and k % 50 == 0:
                progress(host.now_us / 1e6, cfg.duration_s, host.now_us / 1e6 / max(watch.elapsed_s, 1e-9))
        if uplink is not None:  # what the planners sent at their last step enters its links too
            _await_commands(supervisor, host, boats.sysids, _reported(latest)[0])
            for i in range(len(boats.sysids)):
                host.own_link(i).prefetch()
            uplink.read(host.now_us)
    except RunStopped as exc:
        end = RunEnd(exc.status, str(exc))
    except KeyboardInterrupt:
        end = RunEnd("interrupted", "stopped by a signal (SIGINT/SIGTERM)")
    except Exception as exc:  # the run is over: its files say why, and the caller gets the summary
        end = failed_by(exc)
    finally:
        go_pub.put(json.dumps({"stop": True}).encode())
        complete = end.status == "complete"
        started = {name for n, (name, _, _) in enumerate(supervisor.children) if n in latest}
        got, missing = supervisor.collect(REPORT_TIMEOUT_S if complete else STOPPING_REPORT_TIMEOUT_S, started)
        supervisor.close(REPORT_TIMEOUT_S if complete else 0.0)
        for tmp in (out / "mavlink").glob(".*.tlog.tmp"):  # the logs of planner processes that died
            salvage_tlog(tmp)
        if missing and complete:
            end = RunEnd("failed", "; ".join(missing))
        reports = [got[name] for name, _, _ in supervisor.children if name in got]
        write_atomic(out / "scenario.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
        link_recs = [e for r in reports for e in r["links"]] + records(uplink.entries if uplink else [])
        coordinator_cpu_s = cpu.elapsed_s
        summary = write_results(out, cfg, boats, reports, host.now_us / 1e6, end, watch.elapsed_s,
                                {"never_ready": [], "links": class_totals(link_recs)},
                                {"cpu_s": round(coordinator_cpu_s + sum(r["cpu_s"] for r in reports), 3),
                                 "coordinator_cpu_s": round(coordinator_cpu_s, 3), "ticks": k, "ticks_waited": waits,
                                 "ticks_synced": syncs, "acknowledgements": acks, "gos": gos}, uplink.rows if uplink else None)
        if link_recs:
            write_csv(out / "links.csv", LINK_CSV, link_rows(link_recs))
        host.close()
        factory.close()
    if observer is not None:
        observer.finish(summary)
    if figures and summary["status"] == "complete":  # 4 s of drawing would delay a stop: `usv-swarm plot`
        from usv_swarm.figures import draw_run

        draw_run(out)
    return summary
