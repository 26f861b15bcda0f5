"""What compiles the fleet's kernels ahead of a first run (`python -m usv_swarm.warm` runs it).

The controllers, both boat models and the battery are numba kernels (`bridge.jit`), compiled
at their first call and cached on disk. This steps a fleet of one rudder boat and one skid
boat through every navigation target kind (a waypoint driven forwards and astern, loiter in
and out of its radius, GUIDED heading and turn-rate setpoints, stop, motors off), armed and
disarmed, so that every layout a run passes is compiled once, at set-up.
"""

from __future__ import annotations

from autopilot_sim.control import TargetKind
from autopilot_sim.fleet import Fleet
from autopilot_sim.hull import HULL_PRESETS
from autopilot_sim.scenario import EnvironmentConfig, GpsConfig
from bridge.rng import RngStreams

TICKS = 25


def warm() -> int:
    """Step the two-boat fleet through every target kind; returns the ticks stepped."""
    models = ["motorboat", "motorboat-skid"]
    fleet = Fleet(models, [HULL_PRESETS[m] for m in models], [0.0, 10.0], [0.0, 0.0], [0.0, 1.0], GpsConfig(),
                  EnvironmentConfig(), RngStreams(0))
    ctl, ticks = fleet.ctl, 0
    ctl.point_n_m[:], ctl.speed_mps[:], ctl.turn_rate_rps[:] = 30.0, 2.0, 0.3
    for kind in TargetKind:
        for armed, backing in ((True, False), (True, True), (False, False)):
            ctl.kind[:] = int(kind)
            ctl.reversed[:] = backing
            fleet.armed[:] = armed
            for _ in range(TICKS):
                fleet.step(ticks * 20_000, 0.02)
                ticks += 1
    return ticks
