"""Imported once by the fork server that planner processes come from
(`processes._planner_context`): the tracker's kernels are loaded there (compiled, where no
cache has them yet), so every planner process forked from it starts with their machine code
instead of each loading it again (0.3-0.4 s a process, measured; a run with a planner process
a boat starts 20). Only an optimisation: if it fails, the server still serves (an exception
here would end it, and every planner's start with it), each planner then loads its own
kernels, and the failure is logged."""

import logging

from swarm_planner.tracking.warm import warm

try:
    warm()
except Exception:  # noqa: BLE001 - whatever it was, planners still start without it
    logging.getLogger(__name__).exception("loading the tracker's kernels in the fork server failed")
