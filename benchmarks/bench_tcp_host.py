"""Per-tick cost of the SITL host serving N boats on TCP ports on loopback (the boats' side
of the processes deployment, `usv-swarm sitl`), each port with a client that reads all it
is sent and sends a GCS heartbeat once a sim second: most ticks, most ports bring nothing,
and what reading them costs is the host's. Compare revisions by running this with each one's
packages first on `PYTHONPATH`, in turn.

    python benchmarks/bench_tcp_host.py [--boats 20] [--blocks 10] [--ticks 500]
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import time

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boats", type=int, default=20)
    ap.add_argument("--blocks", type=int, default=10, help="blocks of ticks timed (the median is reported)")
    ap.add_argument("--ticks", type=int, default=500, help="ticks a block")
    args = ap.parse_args()
    host = SitlHost(FleetConfig(count=args.boats), 1, LockstepClock(), base_port=0)
    clients = [socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1]))) for _, url in host.endpoints]
    for c in clients:
        c.setblocking(False)
    heartbeat = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                            M.MAV_STATE_ACTIVE, 3).pack(M.MAVLink(None, 255, 190))
    per_s = 1_000_000 // host.dt_us

    def drain() -> None:
        for c in clients:
            try:
                while c.recv(1 << 16):
                    pass
            except BlockingIOError:
                pass

    def tick(k: int) -> float:
        if k % per_s == 0:
            for c in clients:
                c.send(heartbeat)
        t = time.perf_counter()
        host.step()
        spent = time.perf_counter() - t
        drain()  # the clients' reading is not the host's cost
        return spent

    for k in range(2 * per_s):  # the clients accepted, the boats streaming
        tick(k)
    blocks = [sum(tick(k) for k in range(args.ticks)) / args.ticks * 1e6 for _ in range(args.blocks)]
    print(json.dumps({"boats": args.boats, "us_per_tick": round(statistics.median(blocks), 1),
                      "blocks": [round(b, 1) for b in blocks]}))
    for c in clients:
        c.close()
    host.close()


if __name__ == "__main__":
    main()
