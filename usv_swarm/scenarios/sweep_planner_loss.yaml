# What losing planners costs: k of 20 per-boat planners crash for good at 100 s (k = 0, 1, 5,
# 10), against the central station crashing at 100 s, on the 20-boat, 20-target mission.
# The GCS failsafe is on (FS_GCS_ENABLE 1), so boats left without a planner stop in HOLD.
#   usv-swarm sweep sweep_planner_loss --out runs/sweep_planner_loss
# 6 cases x 3 seeds = 18 runs of 400 s (about 10 minutes on 2 cores); the findings are in docs/results.md.
description: "Sweep: k of 20 per-boat planners (0, 1, 5, 10) or the central station lost at 100 s"
name: sweep_planner_loss
base: paper_20_targets
set:
  duration_s: 400
  planner.apso.iterations: 400
  fleet.params: {FS_GCS_ENABLE: 1}
runs:
  - {mode: per_boat, faults: []}
  - {mode: per_boat, faults: [{kind: planner_crash, at_s: 100, boats: [10]}]}
  - {mode: per_boat, faults: [{kind: planner_crash, at_s: 100, boats: [2, 6, 10, 14, 18]}]}
  - {mode: per_boat, faults: [{kind: planner_crash, at_s: 100, boats: [1, 3, 5, 7, 9, 11, 13, 15, 17, 19]}]}
  - {mode: central, faults: []}
  - {mode: central, faults: [{kind: planner_crash, at_s: 100}]}
seeds: 3
metrics: [coverage_final, gospa_mean_m, mean_distance_m, mean_distance_last_quarter_m, targets_never_tracked,
          exploitation_mean]
