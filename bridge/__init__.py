"""The bottom layer of usv-swarm: clock, seeded RNG streams, configuration, geodesy,
transports and the MAVLink codec. Nothing here imports `autopilot_sim` or `swarm_planner`."""
