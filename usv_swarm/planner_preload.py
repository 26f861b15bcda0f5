"""Imported once by the fork server that planner processes come from
(`processes._planner_context`): the tracker's kernels are loaded there (compiled, where no
cache has them yet), so every planner process forked from it starts with their machine code
instead of each loading it again (0.3-0.4 s a process, measured; a run with a planner process
a boat starts 20)."""

from swarm_planner.tracking.warm import warm

warm()
