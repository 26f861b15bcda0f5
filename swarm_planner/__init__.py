"""The swarm planner (APSO-kNN, search patterns, tracking, metrics, mission runner).

`swarm_planner.cli` is the project's composition root: the one module allowed to wire
`autopilot_sim` and `swarm_planner` together.
"""
