"""Compile every numba kernel ahead of a first run: `python -m usv_swarm.warm`.

numba compiles a kernel at its first call and caches the machine code on disk (beside the
source, or in the user's cache where that is read-only), where every later process finds it
at once. Without this, a fresh install's first run spends some 20 s compiling (6 s of it
numba's own start), and each process that meets a kernel not yet compiled pays again.
`make`'s set-up runs it once: the fleet's kernels (controllers, boat models, battery) and the
tracker's.
"""

from __future__ import annotations

import sys

from autopilot_sim.warm import warm as warm_fleet
from swarm_planner.tracking.warm import warm as warm_tracker


def warm() -> tuple[int, int]:
    """(fleet ticks, tracker runs) stepped to compile everything."""
    return warm_fleet(), warm_tracker()


def main() -> None:
    ticks, runs = warm()
    print(f"usv_swarm.warm: every kernel is compiled and cached ({ticks} fleet ticks, {runs} tracker runs)",
          file=sys.stderr)


if __name__ == "__main__":
    main()
