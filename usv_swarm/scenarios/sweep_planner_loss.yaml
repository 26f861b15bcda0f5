# What losing planners costs: k of 20 per-boat planners crash for good at 50 s (k = 0, 5, 10),
# against the central station crashing at 50 s, on the 20-boat, 20-target mission (200 s).
# The GCS failsafe is on (FS_GCS_ENABLE 1), so boats left without a planner stop in HOLD.
#   usv-swarm sweep sweep_planner_loss --out runs/sweep_planner_loss
# 5 cases x 3 seeds = 15 runs of 200 s (about 25 minutes on 2 cores: per-boat runs are slow,
# each boat fuses its 19 neighbours' tracks); the findings are in docs/results.md.
description: "Sweep: k of 20 per-boat planners (0, 5, 10) or the central station lost at 50 s"
name: sweep_planner_loss
base: paper_20_targets
set:
  duration_s: 200
  planner.apso.iterations: 200
  fleet.params: {FS_GCS_ENABLE: 1}
runs:
  - {mode: per_boat, faults: []}
  - {mode: per_boat, faults: [{kind: planner_crash, at_s: 50, boats: [2, 6, 10, 14, 18]}]}
  - {mode: per_boat, faults: [{kind: planner_crash, at_s: 50, boats: [1, 3, 5, 7, 9, 11, 13, 15, 17, 19]}]}
  - {mode: central, faults: []}
  - {mode: central, faults: [{kind: planner_crash, at_s: 50}]}
seeds: 3
metrics: [coverage_final, gospa_mean_m, mean_distance_m, mean_distance_last_quarter_m, targets_never_tracked,
          exploitation_mean]
