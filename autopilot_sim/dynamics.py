"""The whole fleet's hull dynamics: shared state arrays, and the boat models that step them.

Boats are grouped by model (`autopilot_sim.boat_models`); each group steps its boats once per
tick on the fleet's arrays, so a fleet of one model costs one compiled call per tick
whatever its size, and a mixed fleet one per model.
"""

from __future__ import annotations

import numpy as np

from autopilot_sim.boat_models import model_class
from autopilot_sim.boat_models.base import BoatModel, Demand, HullState
from autopilot_sim.hull import HullParams, wrap_pi


class FleetDynamics(HullState):
    """State of N hulls (arrays of length N, index = boat index) and their models."""

    def __init__(self, models: list[str], hulls: list[HullParams], north_m, east_m, yaw_rad) -> None:
        n = len(hulls)
        self.n = n
        self.north_m = np.array(north_m, dtype=float).reshape(n)
        self.east_m = np.array(east_m, dtype=float).reshape(n)
        self.yaw_rad = wrap_pi(np.array(yaw_rad, dtype=float).reshape(n))
        self.surge_mps = np.zeros(n)
        self.yaw_rate_rps = np.zeros(n)
        self.throttle = np.zeros(n)
        self.vn_mps = np.zeros(n)
        self.ve_mps = np.zeros(n)
        self.demand = Demand(np.zeros(n), np.zeros(n))
        self.groups: list[BoatModel] = []
        #: boat index -> (its model, its place in that model's arrays)
        self._owner: list[tuple[BoatModel, int]] = [None] * n  # type: ignore[list-item]
        for name in dict.fromkeys(models):
            members = np.flatnonzero(np.array([m == name for m in models]))
            model = model_class(name)(members, [hulls[i] for i in members])
            self.groups.append(model)
            for k, i in enumerate(members):
                self._owner[int(i)] = (model, k)
        #: Per boat, for the controllers' feed-forward: the speed full throttle settles at and
        #: the astern thrust ratio (mirrors of the models' parameters).
        self.max_speed_mps = np.zeros(n)
        self.reverse_ratio = np.zeros(n)
        for g in self.groups:
            self.max_speed_mps[g.rows] = g.max_speed_mps
            self.reverse_ratio[g.rows] = g.reverse_ratio

    def model_of(self, i: int) -> BoatModel:
        return self._owner[i][0]

    def set_param(self, i: int, name: str, value: float) -> None:
        """Set boat `i`'s SIM_* hull parameter `name` (clamped by its model)."""
        model, k = self._owner[i]
        model.set_param(k, name, value)
        self.max_speed_mps[i] = model.max_speed_mps[k]
        self.reverse_ratio[i] = model.reverse_ratio[k]

    def outputs(self, i: int) -> dict[int, float]:
        """Boat `i`'s actuator outputs by ArduPilot servo function (-1..1)."""
        model, k = self._owner[i]
        return {fn: float(v[k]) for fn, v in model.outputs.items()}

    def step(self, dt_s: float, current_ned_mps=(0.0, 0.0), wind_ned_mps=(0.0, 0.0)) -> None:
        """Advance every hull by `dt_s` seconds under `self.demand` (set by the controllers)."""
        for g in self.groups:
            g.step(dt_s, self, self.demand, current_ned_mps, wind_ned_mps)
