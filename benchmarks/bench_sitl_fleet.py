"""Fleet benchmark: N boats in lock-step over in-process links, real MAVLink 2 bytes.

Each boat streams HEARTBEAT at 1 Hz and GLOBAL_POSITION_INT, LOCAL_POSITION_NED and ATTITUDE
at 10 Hz (other streams off); a client per boat sends a 10 Hz velocity setpoint and parses
every frame it receives (CRC checked, fields decoded), all links at once as the planner's GCS
links are read: split in one frame table (`mavlink_link.read_links`) and decoded in batches
per message type. Reports real-time factor, microseconds per frame (all frames in both
directions, encode and parse included), CPU per boat at 1x (ardurover SITL: about 3 % of a
core), memory per boat (tracemalloc, Python heap), and pymavlink's pack + parse of the same
frames measured in the same run.

    python benchmarks/bench_sitl_fleet.py [--counts 20 1000 10000] [--json out.json]
    python benchmarks/bench_sitl_fleet.py --heap-ab --counts 10000   # frozen set-up heap against walked
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import time
import tracemalloc
from types import SimpleNamespace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.heap import frozen_heap

TARGETS_RTF = {20: 300.0, 1000: 10.0, 10000: 1.0}
STREAMED = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            M.MAVLINK_MSG_ID_ATTITUDE)


def packages(prefix: str = "") -> SimpleNamespace:
    """What the benchmark drives, from the work tree's packages or from an old revision's
    extracted beside them (`prefix` "old_", `ab_compare.py fleet`)."""
    import importlib
    mod = lambda name: importlib.import_module(prefix + name)  # noqa: E731
    return SimpleNamespace(params=mod("autopilot_sim.params"), scenario=mod("autopilot_sim.scenario"),
                           sitl_host=mod("autopilot_sim.sitl_host"), clock=mod("bridge.clock"),
                           batch=mod("bridge.mavlink_batch"), codec=mod("bridge.mavlink_codec"),
                           link=mod("bridge.mavlink_link"), transport=mod("bridge.transport"),
                           vehicle=mod("bridge.mavlink_vehicle"))


class BenchClient:
    """One planner-side link: encodes setpoints, and its link parses everything the boat sends."""

    def __init__(self, pkg: SimpleNamespace, transport, sysid: int) -> None:
        self.pkg = pkg
        self.link = pkg.link.MavlinkLink(transport)
        self.target = sysid
        self.enc = pkg.codec.MavlinkEncoder(255, 190)

    def send(self, msg) -> None:
        self.link.send(self.enc.encode(msg))

    def send_velocity(self, time_boot_ms: int, vn_mps: float, ve_mps: float) -> None:
        """A velocity setpoint, encoded as the planner's GCS links encode theirs
        (`mavlink_vehicle.velocity_setpoint_frame`, where the revision has it)."""
        frame_of = getattr(self.pkg.vehicle, "velocity_setpoint_frame", None)
        if frame_of is None:
            self.send(M.MAVLink_set_position_target_local_ned_message(
                time_boot_ms, self.target, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, vn_mps, ve_mps, 0, 0, 0, 0, 0, 0))
        else:
            self.link.send(frame_of(self.enc, time_boot_ms, self.target, 1, vn_mps, ve_mps))


class FleetBench:
    """N boats of one `SitlHost` and a client per boat, stepped tick by tick (`tick`)."""

    def __init__(self, n: int, pkg: SimpleNamespace | None = None) -> None:
        pkg = pkg or packages()
        self.pkg = pkg
        off = {f"SR0_{g}": 0 for g in pkg.params.STREAM_GROUPS}
        side = math.ceil(math.sqrt(n))
        boats = tuple(pkg.scenario.BoatConfig(north_m=(i // side) * 20.0, east_m=(i % side) * 20.0, params=off)
                      for i in range(n))
        self.host = host = pkg.sitl_host.SitlHost(pkg.scenario.FleetConfig(boats=boats), seed=1,
                                                  clock=pkg.clock.LockstepClock(), base_port=None)
        self.clients = []
        for i in range(n):
            boat_end, client_end = pkg.transport.InProcessTransport.pair()
            host.attach(i, boat_end, 0)
            sysid = pkg.sitl_host.sysid_of(i)
            c = BenchClient(pkg, client_end, sysid)
            for msgid in STREAMED:
                c.send(M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                      msgid, 100_000, 0, 0, 0, 0, 0))
            c.send(M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0))
            c.send(M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            self.clients.append(c)
        host.step()
        self.receive(self.clients)
        self._woken: list[BenchClient] = []
        for c in self.clients:
            c.link.transport.on_input = lambda c=c: self._woken.append(c)
        self._ticks_per_setpoint = host.cfg.loop_rate_hz // 10
        self._k = 0

    def receive(self, clients: list[BenchClient]) -> None:
        """What every link brought this tick, decoded in batches across links (one batch per
        message type, as the planner's `step_links` decodes its position reports): from the
        frame table where the links were split in one (`read_links`; a revision without it
        polls each link), the rest from their parsers' frames."""
        pkg = self.pkg
        links = [c.link for c in clients]
        read_links = getattr(pkg.link, "read_links", None)
        if read_links is None:
            frames = [f for link in links for _, f in link.poll()]
        else:
            reads = read_links(links)
            rows, table = reads.table_rows, reads.table
            if len(rows):
                ids = table.msgid[rows]
                for msgid in np.unique(ids).tolist():
                    these = rows[ids == msgid]
                    if pkg.batch.batch_layout(msgid) is not None:
                        table.columns(these)
                    else:
                        for frame in table.frames(these):
                            pkg.codec.decode(frame)
            frames = [f for k in range(len(links)) for _, f in reads.parsed(k)]
        by_msg: dict[int, list] = {}
        for frame in frames:
            by_msg.setdefault(frame.msgid, []).append(frame)
        for msgid, group in by_msg.items():
            if pkg.batch.batch_layout(msgid) is not None:
                pkg.batch.decode_rows(group)
            else:
                for frame in group:
                    pkg.codec.decode(frame)

    def tick(self) -> None:
        """One host tick: a 10 Hz velocity setpoint from every client when due, the boats'
        tick, then what the links brought, read by only the clients whose link brought
        something (as a GCS of many links reads)."""
        host = self.host
        if self._k % self._ticks_per_setpoint == 0:
            for i, c in enumerate(self.clients):
                a = 0.3 * i
                c.send_velocity(host.now_us // 1000, 2.0 * math.cos(a), 2.0 * math.sin(a))
        self._k += 1
        host.step()
        self.receive(self._woken)
        self._woken.clear()

    def frames(self) -> int:
        """Frames the clients' links have received and sent."""
        return sum(c.link.counters.frames_in + c.link.counters.frames_out for c in self.clients)


def run(n: int, sim_s: float) -> dict:
    pkg = packages()
    FleetBench(2, pkg).host.close()  # modules imported, caches filled: memory traced is the boats'
    tracemalloc.start()
    bench = FleetBench(n, pkg)
    mem_bytes = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    host = bench.host
    start = bench.frames()
    wall = timed(bench, sim_s)
    frames = bench.frames() - start
    moving = sum(1 for s in host.fleet.dyn.surge_mps if s > 1.5)
    host.close()
    rtf = sim_s / wall
    return {"boats": n, "sim_s": sim_s, "wall_s": round(wall, 3), "real_time_factor": round(rtf, 2),
            "target_rtf": TARGETS_RTF.get(n), "frames": frames,
            "us_per_frame": round(wall / frames * 1e6, 2), "frames_per_boat_per_s": round(frames / n / sim_s, 1),
            "cpu_per_boat_at_1x_pct": round(100.0 / (rtf * n), 4),
            "pymavlink_us_per_frame": round(pymavlink_us_per_frame(), 2),
            "memory_per_boat_kB": round(mem_bytes / n / 1024, 1), "boats_moving": moving}


def timed(bench: FleetBench, sim_s: float, frozen: bool = True) -> float:
    """Wall seconds of `sim_s` of the fleet's ticks, its set-up heap frozen for the loop as
    `usv-swarm sitl` runs it (`frozen`), or walked by the collector as before."""
    with frozen_heap() if frozen else contextlib.nullcontext():
        wall0 = time.perf_counter()
        for _ in range(int(sim_s * bench.host.cfg.loop_rate_hz)):
            bench.tick()
        return time.perf_counter() - wall0


def heap_ab(n: int, sim_s: float, rounds: int = 2) -> dict:
    """A fleet of `n` boats built afresh and run with its set-up heap frozen and walked,
    alternated `rounds` times each way: what freezing the heap saves a tick."""
    ms = {True: [], False: []}
    for r in range(rounds):
        for frozen in ((False, True) if r % 2 == 0 else (True, False)):
            bench = FleetBench(n)
            ms[frozen].append(timed(bench, sim_s, frozen) / (sim_s * bench.host.cfg.loop_rate_hz) * 1e3)
            bench.host.close()
            del bench
            gc.collect()
    return {"boats": n, "sim_s": sim_s, "ms_per_tick_frozen": [round(x, 2) for x in ms[True]],
            "ms_per_tick_walked": [round(x, 2) for x in ms[False]],
            "walked_over_frozen": round(sum(ms[False]) / sum(ms[True]), 2)}


def pymavlink_us_per_frame(rounds: int = 2000) -> float:
    """pymavlink's own pack + parse_buffer of the benchmark's frame mix (per boat per second:
    1 HEARTBEAT, 10 each of GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE and the
    setpoint), in this process, now: the yardstick for `us_per_frame`."""
    tx = M.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = M.MAVLink(None)
    mix = ([M.MAVLink_heartbeat_message(11, 3, 217, 15, 4, 3)]
           + [M.MAVLink_global_position_int_message(1000, -353632610, 1491652300, 584000, 0, 150, -20, 0, 9000)] * 10
           + [M.MAVLink_local_position_ned_message(1000, 12.5, -3.25, 0.0, 1.5, -0.2, 0.0)] * 10
           + [M.MAVLink_attitude_message(1000, 0.0, 0.0, 1.57, 0.0, 0.0, 0.01)] * 10
           + [M.MAVLink_set_position_target_local_ned_message(1000, 1, 1, 1, 3527, 0, 0, 0, 1.5, 0.5, 0, 0, 0, 0, 0, 0)] * 10)
    t0 = time.perf_counter()
    for _ in range(rounds // len(mix) + 1):
        for msg in mix:
            rx.parse_buffer(msg.pack(tx))
    return (time.perf_counter() - t0) / ((rounds // len(mix) + 1) * len(mix)) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[20, 1000, 10000])
    ap.add_argument("--sim-s", type=float, default=None, help="sim seconds per run (default by N)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--heap-ab", action="store_true",
                    help="instead: each count run with its set-up heap frozen and walked, alternated")
    args = ap.parse_args()
    results = []
    for n in args.counts:
        sim_s = args.sim_s or (60.0 if n <= 20 else 20.0 if n <= 200 else 10.0 if n <= 1000 else 2.0)
        r = heap_ab(n, sim_s) if args.heap_ab else run(n, sim_s)
        results.append(r)
        print(json.dumps(r), flush=True)
    if args.json:
        with open(args.json + ".tmp", "w") as f:
            json.dump(results, f, indent=2)
        import os
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    main()
