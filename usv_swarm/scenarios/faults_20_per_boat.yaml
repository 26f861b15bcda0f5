# Faults on purpose: the paper's 20-boat, 20-target mission planned on every boat, with a
# planner crash and restart, a permanent planner crash, a boat reboot, a GPS loss, a radio
# outage and a boat that falls silent. summary.json `faults` gives each boat's reaction:
# the GUIDED timeout (3 s), the GCS failsafe (FS_GCS_ENABLE 1: 5 s + 1.5 s, then HOLD), the
# EKF failsafe of the GPS loss (1 s, HOLD), the stop, and the rejoin once the fault is over.
#   usv-swarm run faults_20_per_boat
description: "20 boats per-boat planning with planner crashes, a reboot, a GPS loss, a radio outage and a silent boat"
name: faults_20_per_boat
seed: 1
duration_s: 300
mode: per_boat
fleet:
  count: 20
  spacing_m: 8
  params: {FS_GCS_ENABLE: 1}      # Rover's GCS failsafe is off by default
world:
  area: {north_min_m: -250, north_max_m: 250, east_min_m: -250, east_max_m: 250}
  step_s: 1.0
  target_count: 20
  target_defaults: {motion: random_heading, speed_mps: 1.0, turn_every_steps: 20}
  sensing:
    sensor: {radius_m: 40, pd_at_zero_range: 0.95, pd_at_radius: 0.7, position_sigma_m: 2.0,
             clutter_per_scan: 0.2, scan_rate_hz: 2}
    radius_range_m: [25, 60]
planner:
  iteration_s: 1.0
  max_boats_per_target: 1
  apso: {c1: 1.5, c2: 1.5, c3: 0.5, k: 3, inertia: adaptive, w_max: 0.9, w_min: 0.4, iterations: 300}
  pattern: {kind: mixed, cluster_radius_m: 40}
faults:
  - {kind: planner_crash, at_s: 60, duration_s: 30, boats: [3]}   # crashes, restarts 30 s later
  - {kind: planner_crash, at_s: 90, boats: [7, 12]}               # never comes back
  - {kind: boat_reboot, at_s: 120, duration_s: 8, boats: [5]}      # 8 s to boot, parameters kept
  - {kind: gps_loss, at_s: 150, duration_s: 20, boats: [9]}
  - {kind: radio_outage, at_s: 180, duration_s: 40, boats: [14, 15, 16]}
  - {kind: silent, at_s: 200, boats: [18]}                         # transmits nothing from here on
