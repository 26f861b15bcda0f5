"""Fleet benchmark: N boats in lock-step over in-process links, real MAVLink 2 bytes.

Each boat streams HEARTBEAT at 1 Hz and GLOBAL_POSITION_INT, LOCAL_POSITION_NED and ATTITUDE
at 10 Hz (other streams off); a client per boat sends a 10 Hz velocity setpoint and parses
every frame it receives. Reports real-time factor, microseconds per frame (all frames in both
directions, encode and parse included) and memory per boat (tracemalloc, Python heap).

    python benchmarks/bench_sitl_fleet.py [--counts 20 200 1000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
import tracemalloc

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.params import STREAM_GROUPS
from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.sitl_host import SitlHost, sysid_of
from bridge.clock import LockstepClock
from bridge.mavlink_codec import FrameParser, MavlinkEncoder, decode
from bridge.transport import InProcessTransport

TARGETS_RTF = {20: 50.0, 200: 5.0, 1000: 1.0}
STREAMED = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            M.MAVLINK_MSG_ID_ATTITUDE)


class BenchClient:
    """One planner-side link: encodes setpoints, parses everything the boat sends."""

    def __init__(self, transport: InProcessTransport, sysid: int) -> None:
        self.t = transport
        self.target = sysid
        self.enc = MavlinkEncoder(255, 190)
        self.parser = FrameParser()
        self.frames_in = 0
        self.frames_out = 0

    def send(self, msg) -> None:
        self.t.send(self.enc.encode(msg))
        self.frames_out += 1

    def receive(self) -> None:
        for _, data in self.t.poll():
            for frame in self.parser.feed(data):
                decode(frame)
                self.frames_in += 1


def build(n: int) -> tuple[SitlHost, list[BenchClient]]:
    off = {f"SR0_{g}": 0 for g in STREAM_GROUPS}
    side = math.ceil(math.sqrt(n))
    boats = tuple(BoatConfig(north_m=(i // side) * 20.0, east_m=(i % side) * 20.0, params=off)
                  for i in range(n))
    host = SitlHost(FleetConfig(boats=boats), seed=1, clock=LockstepClock(), base_port=None)
    clients = []
    for i in range(n):
        boat_end, client_end = InProcessTransport.pair()
        host.attach(i, boat_end, 0)
        sysid = sysid_of(i)
        c = BenchClient(client_end, sysid)
        for msgid in STREAMED:
            c.send(M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                  msgid, 100_000, 0, 0, 0, 0, 0))
        c.send(M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0))
        c.send(M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        clients.append(c)
    return host, clients


def run(n: int, sim_s: float) -> dict:
    tracemalloc.start()
    host, clients = build(n)
    host.step()
    for c in clients:
        c.receive()
    mem_bytes = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    ticks_per_setpoint = host.cfg.loop_rate_hz // 10
    ticks = int(sim_s * host.cfg.loop_rate_hz)
    start_in = sum(c.frames_in for c in clients)
    start_out = sum(c.frames_out for c in clients)
    wall0 = time.perf_counter()
    for k in range(ticks):
        if k % ticks_per_setpoint == 0:
            for i, c in enumerate(clients):
                a = 0.3 * i
                c.send(M.MAVLink_set_position_target_local_ned_message(
                    host.now_us // 1000, c.target, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0,
                    2.0 * math.cos(a), 2.0 * math.sin(a), 0, 0, 0, 0, 0, 0))
        host.step()
        for c in clients:
            c.receive()
    wall = time.perf_counter() - wall0
    frames = sum(c.frames_in for c in clients) - start_in + sum(c.frames_out for c in clients) - start_out
    moving = sum(1 for s in host.fleet.dyn.surge_mps if s > 1.5)
    host.close()
    return {"boats": n, "sim_s": sim_s, "wall_s": round(wall, 3), "real_time_factor": round(sim_s / wall, 2),
            "target_rtf": TARGETS_RTF.get(n), "frames": frames,
            "us_per_frame": round(wall / frames * 1e6, 2), "frames_per_boat_per_s": round(frames / n / sim_s, 1),
            "memory_per_boat_kB": round(mem_bytes / n / 1024, 1), "boats_moving": moving}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[20, 200, 1000])
    ap.add_argument("--sim-s", type=float, default=None, help="sim seconds per run (default by N)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    results = []
    for n in args.counts:
        sim_s = args.sim_s or (60.0 if n <= 20 else 20.0 if n <= 200 else 10.0)
        r = run(n, sim_s)
        results.append(r)
        print(json.dumps(r), flush=True)
    if args.json:
        with open(args.json + ".tmp", "w") as f:
            json.dump(results, f, indent=2)
        import os
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    main()
