"""Central planner iteration cost: pattern, balanced assignment, APSO-kNN, for 20/200/2000 boats.

Boats scattered over an area scaled with the fleet, 5 / 20 / 20 moving targets, mixed
patterns; each iteration moves the boats by their planned velocity and the targets by a
random 0.5 m. Median and worst milliseconds per iteration after warm-up (the assignment warm-
started from the last iteration), and the cost of one cold assignment (targets first seen).

    python benchmarks/bench_planner.py
"""

from __future__ import annotations

import json
import time

import numpy as np

from bridge.area import AreaConfig
from bridge.rng import RngStreams
from swarm_planner.assignment import balanced_assignment
from swarm_planner.patterns import PatternConfig
from swarm_planner.planner import Boats, PlannerConfig, SwarmPlanner

TARGETS_MS = {20: 0.5, 200: 2.0, 2000: 20.0}
TARGETS = {20: 5, 200: 20, 2000: 20}  # the paper works 5 to 20 targets


def case(n: int, iterations: int = 30, warmup: int = 5) -> dict:
    half = 50.0 * np.sqrt(n)
    area = AreaConfig(-half, half, -half, half)
    ids = list(range(1, n + 1))
    planner = SwarmPlanner(PlannerConfig(pattern=PatternConfig(kind="mixed")), area, ids, RngStreams(1))
    rng = np.random.default_rng(1)
    pos = rng.uniform(-half, half, (n, 2))
    targets = rng.uniform(-half, half, (TARGETS[n], 2))
    boats = lambda p: Boats(np.array(ids), p, np.full(n, 3.0), np.full(n, 30.0))  # noqa: E731
    times = []
    for it in range(iterations + warmup):
        t0 = time.perf_counter()
        plan = planner.plan(boats(pos), targets, float(it))
        if it >= warmup:
            times.append(time.perf_counter() - t0)
        pos = pos + plan.velocity_ne_mps
        targets = targets + rng.normal(0.0, 0.5, targets.shape)
    t0 = time.perf_counter()
    balanced_assignment(pos, targets)
    cold_ms = (time.perf_counter() - t0) * 1e3
    ms = float(np.median(times) * 1e3)
    return {"boats": n, "targets": len(targets), "iteration_ms": round(ms, 3),
            "iteration_max_ms": round(float(np.max(times) * 1e3), 3),
            "cold_assignment_ms": round(cold_ms, 2), "target_ms": TARGETS_MS[n], "ok": ms < TARGETS_MS[n]}


def main() -> None:
    for n in (20, 200, 2000):
        print(json.dumps(case(n)), flush=True)


if __name__ == "__main__":
    main()
