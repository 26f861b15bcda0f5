"""Neighbour-state fan-out through the embedded Zenoh router.

Every boat has its own client session, publishes its `NeighbourState` at `rate_hz` with the
stream's real QoS and subscribes to every boat's state through `DataPlane` (decode, accounting).
Boats live in one process or are split over several worker processes. After a warm-up, a
window of sequence numbers is measured: delivered = receipts of other boats' window messages
over what was published to them, loss = 1 - delivered, and one-way latency (publish to poll,
wall clock; the consumer polls every 0.5 ms) p50/p99.

    python benchmarks/bench_dataplane.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time

import numpy as np

from bridge.dataplane import DataPlane
from bridge.payload import NeighbourState
from bridge.zenoh_pubsub import EmbeddedRouter, ZenohPubSub

FLEET = "bench"
WARMUP_S = 1.0
CASES = [(20, 10.0, 1), (20, 10.0, 4), (100, 5.0, 1), (100, 5.0, 4)]
DRAIN_S = 0.5


def run_boats(endpoint: str, ids: list[int], rate_hz: float, window_s: float, start_at: float) -> dict:
    """Run boats `ids` until the window is over; counts of the measured window."""
    planes = [DataPlane(ZenohPubSub([endpoint]), FLEET) for _ in ids]
    pubs = [p.publisher("state", i) for p, i in zip(planes, ids)]
    subs = [p.subscribe("state") for p in planes]
    warm = int(WARMUP_S * rate_hz)
    window = int(window_s * rate_hz)
    received = 0
    latencies: list[float] = []
    period = 1.0 / rate_hz
    next_pub = start_at
    sent = 0
    while time.time() < start_at:
        time.sleep(0.001)
    stop_pub = start_at + (warm + window) * period
    end = stop_pub + DRAIN_S
    while True:
        now = time.time()
        if now >= end:
            break
        if now >= next_pub and sent < warm + window:
            t_us = int(now * 1e6)
            for pub, i in zip(pubs, ids):
                pub.put(NeighbourState(i, t_us, float(sent), 0.0, 0.0, 0.0, 0.0))  # north_m: round index
            sent += 1
            next_pub += period
        now_us = time.time() * 1e6
        for sub, me in zip(subs, ids):
            for msg in sub.poll():
                if msg.sysid == me:
                    continue
                if warm <= msg.north_m < warm + window:
                    received += 1
                    latencies.append(now_us - msg.time_us)
        time.sleep(0.0005)
    dropped = sum(p.snapshot()["state"]["decode_errors"] for p in planes)
    for p in planes:
        p.close()
    return {"received": received, "window_msgs": window, "latencies_us": latencies, "decode_errors": dropped}


def _worker(args):
    return run_boats(*args)


def case(n_boats: int, rate_hz: float, processes: int, window_s: float) -> dict:
    router = EmbeddedRouter("tcp/127.0.0.1:0")
    try:
        groups = [list(range(1 + g, n_boats + 1, processes)) for g in range(processes)]
        start_at = time.time() + 1.5 + 0.02 * n_boats
        jobs = [(router.endpoint, g, rate_hz, window_s, start_at) for g in groups]
        if processes == 1:
            results = [run_boats(*jobs[0])]
        else:
            with mp.get_context("spawn").Pool(processes) as pool:
                results = pool.map(_worker, jobs)
    finally:
        router.close()
    window = results[0]["window_msgs"]
    expected = n_boats * (n_boats - 1) * window
    received = sum(r["received"] for r in results)
    lat = np.concatenate([np.asarray(r["latencies_us"]) for r in results]) / 1000.0
    return {"boats": n_boats, "rate_hz": rate_hz, "processes": processes,
            "delivered_per_s": round(received / (window / rate_hz)),
            "loss_pct": round(100.0 * (1 - received / expected), 3),
            "latency_p50_ms": round(float(np.percentile(lat, 50)), 2) if lat.size else None,
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 2) if lat.size else None,
            "decode_errors": sum(r["decode_errors"] for r in results)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short windows (smoke run)")
    args = ap.parse_args()
    window_s = 2.0 if args.quick else 8.0
    for n, rate, procs in CASES:
        print(json.dumps(case(n, rate, procs, window_s)), flush=True)


if __name__ == "__main__":
    main()
