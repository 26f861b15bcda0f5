"""The central planner: one planner holding every boat's MAVLink link.

Every `iteration_s` of sim time it plans all boats that are alive and ready (GUIDED, armed,
placed) and commands each one's velocity. Boats that stop heartbeating drop out of the next
iteration, so their targets are reassigned among the rest; boats that appear later join.
"""

from __future__ import annotations

import numpy as np

from bridge.mavlink_vehicle import GcsLink, step_links
from swarm_planner.planner import Boats, Plan, SwarmPlanner
from swarm_planner.ports import BoatPort, BoatSpec, TargetSource


class CentralPlanner:
    def __init__(self, links: list[GcsLink], planner: SwarmPlanner, specs: dict[int, BoatSpec],
                 targets: TargetSource) -> None:
        self.links = links
        self.planner = planner
        self.specs = specs
        self.targets = targets
        self.iteration_us = int(round(planner.cfg.iteration_s * 1e6))
        self._next_us = 0
        self.last_ids: np.ndarray = np.zeros(0, dtype=int)
        self.last_plan: Plan | None = None
        self.last_target_ne_m: np.ndarray = np.zeros((0, 2))  # per row of last_ids; NaN: searching

    def restart(self, planner: SwarmPlanner) -> None:
        """Start again with nothing in memory (a restarted station): `planner` fresh, no plan."""
        self.planner = planner
        self._next_us = 0
        self.last_ids, self.last_plan = np.zeros(0, dtype=int), None
        self.last_target_ne_m = np.zeros((0, 2))

    def vehicles(self) -> list[BoatPort]:
        return [v for link in self.links for v in link.vehicles.values()]

    def active(self, now_us: int) -> list[BoatPort]:
        return [v for v in self.vehicles() if v.alive(now_us) and v.ready and v.sysid in self.specs]

    def step(self, now_us: int) -> None:
        step_links(self.links, now_us)
        if now_us >= self._next_us:
            self._next_us = now_us + self.iteration_us
            self._iterate(now_us)

    def quiet_until_us(self, now_us: int) -> int:
        """The earliest sim time after `now_us` at which this planner may command a boat:
        its next iteration, or a link's own send (heartbeat, retry, setpoint refresh)."""
        return min(max(now_us + 1, self._next_us), *(link.quiet_until_us(now_us) for link in self.links))

    def _iterate(self, now_us: int) -> None:
        boats = self.active(now_us)
        if not boats:
            return
        specs = [self.specs[b.sysid] for b in boats]
        rows = Boats(np.array([b.sysid for b in boats]), np.array([[b.north_m, b.east_m] for b in boats]),
                     np.array([s.max_speed_mps for s in specs]), np.array([s.radius_m for s in specs]))
        targets = self.targets.estimates(now_us)
        plan = self.planner.plan(rows, targets, now_us / 1e6)
        for b, (vn, ve) in zip(boats, plan.velocity_ne_mps):
            b.command_velocity(vn, ve, now_us)
        self.last_ids, self.last_plan = rows.ids, plan
        chosen = plan.target_index >= 0
        self.last_target_ne_m = np.full((len(rows.ids), 2), np.nan)
        self.last_target_ne_m[chosen] = targets[plan.target_index[chosen]]
