"""A per-boat planner: one planner per boat, with only its own MAVLink link.

It knows its neighbours only from what it hears on the data plane: their announced state
(position, velocity, personal best, fitness, chosen target), forgotten `neighbour_timeout_s`
after it was last heard. It announces its own state at the data plane's state rate, with its
liveliness token, and plans its own row every `iteration_s` (`SwarmPlanner.plan_one`). A
boat joins the swarm (plans and announces) once it is ready: GUIDED, armed and placed.
"""

from __future__ import annotations

import math

import numpy as np

from bridge.dataplane import DataPlane
from bridge.mavlink_vehicle import GcsLink
from bridge.payload import NeighbourState
from swarm_planner.heard import Heard
from swarm_planner.planner import Boats, Neighbour, Plan, SwarmPlanner
from swarm_planner.ports import BoatSpec, TargetSource


class BoatPlanner:
    def __init__(self, link: GcsLink, spec: BoatSpec, plane: DataPlane, planner: SwarmPlanner,
                 targets: TargetSource, state_rate_hz: float, neighbour_timeout_s: float) -> None:
        self.link = link
        self.spec = spec
        self.sysid = spec.sysid
        self.plane = plane
        self.planner = planner
        self.targets = targets
        self._token = plane.announce(spec.sysid)
        self.state_pub = plane.publisher("state", spec.sysid)
        self.state_sub = plane.subscribe("state")
        self.timeout_us = int(neighbour_timeout_s * 1e6)
        self.neighbours: Heard[NeighbourState] = Heard(self.timeout_us)
        self.iteration_us = int(round(planner.cfg.iteration_s * 1e6))
        self.state_period_us = int(round(1e6 / state_rate_hz))
        self._next_us = 0
        self._next_state_us = 0
        self.last_plan: Plan | None = None
        self.last_target_ne_m = np.full(2, math.nan)

    def restart(self, planner: SwarmPlanner) -> None:
        """Start again with nothing in memory (a restarted process): `planner` fresh, no
        neighbours, no plan; the data-plane ends stay, so sequence numbers go on."""
        self.planner = planner
        self.neighbours = Heard(self.timeout_us)
        self._next_us = self._next_state_us = 0
        self.last_plan = None
        self.last_target_ne_m = np.full(2, math.nan)

    @property
    def vehicle(self):
        return self.link.vehicles.get(self.sysid)

    def step(self, now_us: int) -> None:
        self.link.step(now_us)
        self.after_link(now_us)

    def after_link(self, now_us: int) -> None:
        """The step once its link has stepped at `now_us` (`step`, or `step_links` over the
        links of many planners: links are independent, so stepping them first changes
        nothing): hear the neighbours, plan and announce when due."""
        # Only what neighbours said in earlier ticks: then planners of one tick never see each
        # other's current output, and the order they step in (or their process) cannot matter.
        for msg in self.state_sub.poll(before_us=now_us):
            if msg.sysid != self.sysid:
                self.neighbours.hear(msg.sysid, msg, now_us)
        self.neighbours.forget_old(now_us)
        v = self.vehicle
        if not _in_swarm(v, now_us):
            return
        if now_us >= self._next_us:
            self._next_us = now_us + self.iteration_us
            self._iterate(v, now_us)
        if now_us >= self._next_state_us:
            self._next_state_us = now_us + self.state_period_us
            self._announce(v, now_us)

    def iteration_due(self, now_us: int) -> bool:
        """Whether this tick's step will plan, as far as is known before its link steps (so
        that the pictures of the boats planning together can be fused together)."""
        return _in_swarm(self.vehicle, now_us) and now_us >= self._next_us

    def quiet_until_us(self, now_us: int, samples: bool = True) -> int:
        """The earliest sim time after `now_us` at which this planner may send: its next
        iteration or (with `samples`: its data-plane samples count) state announcement, or
        its link's own send."""
        next_us = min(self._next_us, self._next_state_us) if samples else self._next_us
        return min(max(now_us + 1, next_us), self.link.quiet_until_us(now_us))

    def _iterate(self, v, now_us: int) -> None:
        heard = [Neighbour(m.sysid, np.array([m.north_m, m.east_m]), np.array([m.target_north_m, m.target_east_m]))
                 for m, _ in sorted(self.neighbours.values(), key=lambda e: e[0].sysid)]
        me = Boats(np.array([self.sysid]), np.array([[v.north_m, v.east_m]]),
                   np.array([self.spec.max_speed_mps]), np.array([self.spec.radius_m]))
        targets = self.targets.estimates(now_us, self.sysid)
        plan = self.planner.plan_one(me, heard, targets, now_us / 1e6)
        v.command_velocity(*plan.velocity_ne_mps[0], now_us)
        self.last_plan = plan
        j = int(plan.target_index[0])
        self.last_target_ne_m = targets[j].copy() if j >= 0 else np.full(2, math.nan)

    def _announce(self, v, now_us: int) -> None:
        p = self.last_plan
        best = p.pbest_ne_m[0] if p is not None else (math.nan, math.nan)
        self.state_pub.put(NeighbourState(
            self.sysid, now_us, v.north_m, v.east_m, v.vn_mps, v.ve_mps, v.heading_rad,
            float(best[0]), float(best[1]), float(p.pbest_fitness_m[0]) if p is not None else math.nan,
            int(p.target_index[0]) if p is not None else -1,
            float(self.last_target_ne_m[0]), float(self.last_target_ne_m[1])))


def _in_swarm(v, now_us: int) -> bool:
    """A boat plans and announces while it is alive and ready: not in the swarm until it
    can be commanded."""
    return v is not None and v.alive(now_us) and v.ready
