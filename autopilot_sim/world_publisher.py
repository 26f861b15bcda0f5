"""Publishes a simulated fleet's sensing and state on the data plane.

Each boat publishes its detection batches as its sensor releases them; ground truth goes on
the simulation-only truth stream whenever targets move. With `state_rate_hz` set (the SITL
host, where no planner speaks for the boats) each boat also holds a liveliness token and
publishes its neighbour state (GPS estimate, velocity, heading) at that rate; in a mission
the boats' planners do that instead.
Data-plane ids are boat index + 1: the MAVLink sysid for fleets of up to 255 boats.
"""

from __future__ import annotations

from collections.abc import Callable

from autopilot_sim.fleet import FleetSnapshot
from autopilot_sim.world import World
from bridge.dataplane import DataPlane
from bridge.payload import NeighbourState


class WorldPublisher:
    """Call `step(now_us)` after every physics tick. `snapshot()` gives the boats' positions:
    a simulated `Fleet.snapshot`, or real boats' reports (where truth and report coincide)."""

    def __init__(self, n_boats: int, snapshot: Callable[[], FleetSnapshot], world: World | None,
                 plane: DataPlane, state_rate_hz: float | None) -> None:
        self.snapshot = snapshot
        self.world = world
        self.plane = plane
        self.ids = list(range(1, n_boats + 1))
        speaks = state_rate_hz is not None
        self._tokens = [plane.announce(i) for i in self.ids] if speaks else []
        self.state_pubs = [plane.publisher("state", i) for i in self.ids] if speaks else []
        self.detection_pubs = {i: plane.publisher("detections", i) for i in self.ids} if world else {}
        self.truth_pub = plane.publisher("truth") if world else None
        self.state_period_us = int(round(1e6 / state_rate_hz)) if speaks else 0
        self._next_state_us = 0
        #: Sysids of boats with no position fix: they cannot place what they sense, so their
        #: detection batches are not published (fault injection, GPS loss).
        self.unplaced: set[int] = set()
        #: Whether targets moved at the last `step` (new truth went out).
        self.truth_changed = False

    def step(self, now_us: int) -> None:
        """The world stepped, its batches and truth published, and the boats' state when
        due. On most ticks nothing of the world is due (`World.next_event_us`) and no state
        either: then the boats' positions are not even looked at."""
        world, speaks = self.world, self.state_pubs and now_us >= self._next_state_us
        self.truth_changed = False
        if not speaks and (world is None or (now_us < world.next_event_us and self.truth_pub.seq > 0)):
            return
        f = self.snapshot()
        if world is not None:
            for batch in world.step(now_us, f.true_ne_m, f.reported_ne_m):
                if batch.sysid not in self.unplaced:
                    self.detection_pubs[batch.sysid].put(batch)
            self.truth_changed = world.truth_changed
            if world.truth_changed or self.truth_pub.seq == 0:  # and once at the start
                self.truth_pub.put(world.truth(now_us))
        if speaks:
            self._next_state_us = now_us + self.state_period_us
            for i, pub in enumerate(self.state_pubs):
                (n, e), (vn, ve) = f.reported_ne_m[i], f.velocity_ne_mps[i]
                pub.put(NeighbourState(self.ids[i], now_us, float(n), float(e), float(vn), float(ve),
                                       float(f.yaw_rad[i])))
