# How radio loss and latency degrade the swarm, central against per-boat planning.
# The radio (`radio:` of a scenario) is whatever crosses it in each mode: central, the
# planner-boat MAVLink links both ways and the detections sent to the station; per boat,
# the neighbour state and shared tracks between boats.
#   usv-swarm sweep sweep_loss_latency --out runs/sweep_loss_latency
# 6 loss x 4 latency x 2 modes x 3 seeds = 144 runs of 300 s (about 15 minutes on 2 cores, 2026-12-18);
# a re-started sweep skips the runs that finished.
description: "Sweep: radio loss x latency x central/per-boat planning, 144 runs of paper_10_targets"
name: sweep_loss_latency
base: paper_10_targets
set:
  duration_s: 300
  radio: {loss: bernoulli, jitter: normal, jitter_s: 0.02}
grid:
  radio.loss_prob: [0.0, 0.1, 0.3, 0.5, 0.8, 0.95]
  radio.delay_s: [0.0, 0.25, 1.0, 3.0]
  mode: [central, per_boat]
seeds: 3
# paired.csv: each cell's change against the ideal radio of the same seed and mode
baseline: {radio.loss_prob: 0.0, radio.delay_s: 0.0}
metrics: [coverage_final, mean_distance_m, mean_distance_last_quarter_m, gospa_mean_m, targets_never_tracked,
          convergence_time_s, exploitation_mean, link_delivery_ratio]
