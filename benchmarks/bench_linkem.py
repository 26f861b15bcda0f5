"""Link emulator figures: in-process throughput and the `usv-swarm linkem` proxy over UDP.

1. `LinkEmulator` alone: frames per second through `submit` + `due` for three models (delay
   only; Bernoulli loss with normal jitter; Gilbert-Elliott bursts, bandwidth queue,
   duplication and reordering). Target: >= 200k frames/s.
2. The proxy as its own process between two UDP sockets on loopback, with a configured 20 ms
   delay, offered 20k, 30k and 50k frames/s of 40-byte frames for 3 s: delivered rate and the
   latency it adds beyond the configured delay (p50 / p99, against the same sockets talking
   directly). Target: >= 20k frames/s with < 1 ms added.

    python benchmarks/bench_linkem.py [--quick]
"""

from __future__ import annotations

import argparse
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bridge.linkem import LinkEmulator, LinkModel
from bridge.rng import RngStreams

CLI = Path(sys.executable).parent / "usv-swarm"
MODELS = {
    "delay only": LinkModel(delay_s=0.05),
    "bernoulli + normal jitter": LinkModel(delay_s=0.05, jitter="normal", jitter_s=0.01, loss="bernoulli",
                                           loss_prob=0.1),
    "GE + bandwidth + dup + reorder": LinkModel(delay_s=0.05, loss="gilbert_elliott", ge_good_to_bad=0.02,
                                                bandwidth_bps=1e8, queue_bytes=1 << 20, duplicate_prob=0.01,
                                                reorder_prob=0.01),
}


def emulator_rate(model: LinkModel, frames: int) -> float:
    em = LinkEmulator(model, RngStreams(1).stream("bench"))
    data = bytes(64)
    t0 = time.perf_counter()
    now = 0
    for k in range(frames):
        em.submit(data, now)
        now += 10  # 100k frames per sim second
        if k % 64 == 0:
            em.due(now)
    em.due(now + 10_000_000)
    return frames / (time.perf_counter() - t0)


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.setblocking(False)
    return s


def blast(tx: socket.socket, rx: socket.socket, to, rate_hz: float, seconds: float) -> tuple[int, int, np.ndarray]:
    """Send numbered frames at `rate_hz` to `to`, receive on `rx`: (sent, received, one-way
    latencies in s). One thread that sleeps in select until the next send is due or a frame
    arrives, so the measuring process does not spin against the proxy for the 2 cores."""
    n = int(rate_hz * seconds)
    sent_at = np.zeros(n)
    lat = []
    t0 = time.perf_counter()
    k = 0
    end = None
    while True:
        now = time.perf_counter()
        while k < n and t0 + k / rate_hz <= now:
            sent_at[k] = time.perf_counter()
            tx.sendto(k.to_bytes(4, "big") + bytes(36), to)
            k += 1
        while True:
            try:
                data, _ = rx.recvfrom(64)
            except BlockingIOError:
                break
            lat.append(time.perf_counter() - sent_at[int.from_bytes(data[:4], "big")])
        if k >= n:
            end = end or now + 1.0
            if now > end or len(lat) >= n:
                break
        wake = (t0 + k / rate_hz) if k < n else end
        select.select([rx], [], [], max(0.0, wake - time.perf_counter()))
    return n, len(lat), np.asarray(lat)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def proxy_figures(rates: list[float], seconds: float, delay_s: float = 0.02) -> list[dict]:
    tx, rx = _udp(), _udp()
    n, got, direct = blast(tx, rx, rx.getsockname(), rates[0], 1.0)
    base_ms = np.percentile(direct, (50, 99)) * 1e3
    port = _free_port()
    proc = subprocess.Popen([str(CLI), "linkem", "--listen", f"udpin:127.0.0.1:{port}",
                             "--forward", f"udpout:127.0.0.1:{rx.getsockname()[1]}", "--delay-s", str(delay_s)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out = []
    try:
        proc.stdout.readline()
        blast(tx, rx, ("127.0.0.1", port), 1000, 1.0)  # warm-up
        for rate in rates:
            sent, received, lat = blast(tx, rx, ("127.0.0.1", port), rate, seconds)
            added = (np.percentile(lat, (50, 99)) - delay_s) * 1e3 - base_ms if received else (np.nan, np.nan)
            out.append({"offered_hz": rate, "delivered_hz": received / seconds, "delivered_frac": received / sent,
                        "added_p50_ms": float(added[0]), "added_p99_ms": float(added[1])})
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
        tx.close()
        rx.close()
    print(f"direct loopback: p50 {base_ms[0]:.3f} ms, p99 {base_ms[1]:.3f} ms (subtracted below)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    frames = 100_000 if args.quick else 500_000
    print("| model | frames/s |\n|---|---|")
    for name, model in MODELS.items():
        print(f"| {name} | {emulator_rate(model, frames):,.0f} |")
    rows = proxy_figures([20_000, 30_000, 50_000], 1.0 if args.quick else 3.0)
    print("| offered frames/s | delivered frames/s | delivered | added p50 (ms) | added p99 (ms) |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['offered_hz']:,.0f} | {r['delivered_hz']:,.0f} | {r['delivered_frac']:.1%} | "
              f"{r['added_p50_ms']:.3f} | {r['added_p99_ms']:.3f} |")


if __name__ == "__main__":
    main()
