"""Compile every numba kernel ahead of a first run: `python -m usv_swarm.warm`.

numba compiles a kernel at its first call and caches the machine code on disk (beside the
source, or in the user's cache where that is read-only), where every later process finds it
at once. Without this, a fresh install's first run spends some 20 s compiling (6 s of it
numba's own start), and each process that meets a kernel not yet compiled pays again.
`make`'s set-up runs it once: the fleet's kernels through every target kind and both boat
models, the tracker's through every model and associator, then the quickstart scenario for
a few sim seconds, central and per boat, for the MAVLink and data-plane paths a run takes,
and a frame table (the many-links read of bigger fleets).
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.warm import warm as warm_fleet
from bridge.config import load_yaml
from bridge.frame_table import FrameTable
from bridge.mavlink_codec import MavlinkEncoder
from swarm_planner.tracking.warm import warm as warm_tracker
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig
from usv_swarm.scenario_library import resolve

MISSION_S = 8.0
HEARTBEAT = M.MAVLink_heartbeat_message(M.MAV_TYPE_SURFACE_BOAT, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3)


def warm() -> tuple[int, int, int]:
    """(fleet ticks, tracker runs, missions) stepped to compile everything."""
    ticks, runs = warm_fleet(), warm_tracker()
    cfg = load_yaml(resolve("quickstart"), MissionConfig)
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("central", "per_boat"):
            mission = dataclasses.replace(cfg, mode=mode, duration_s=MISSION_S)
            summary = run_mission(mission, Path(tmp) / mode, source="warm", figures=False)
            if summary["status"] != "complete":
                raise RuntimeError(f"the warm-up's {mode} mission ended {summary['status']}: {summary.get('reason')}")
    heartbeat = MavlinkEncoder(1, 1).encode(HEARTBEAT)
    FrameTable([heartbeat * 2, heartbeat, b"not a frame"])
    return ticks, runs, 2


def main() -> None:
    ticks, runs, missions = warm()
    print(f"usv_swarm.warm: every kernel is compiled and cached ({ticks} fleet ticks, {runs} tracker runs, "
          f"{missions} missions)", file=sys.stderr)


if __name__ == "__main__":
    main()
