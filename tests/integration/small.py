"""A small mission for end-to-end tests: 4 boats, 2 moving targets, 60 s."""

SMALL = {
    "name": "small", "seed": 4, "duration_s": 60,
    "fleet": {"count": 4, "spacing_m": 10},
    "world": {"area": {"north_min_m": -80, "north_max_m": 80, "east_min_m": -80, "east_max_m": 80},
              "target_count": 2, "target_defaults": {"motion": "random_heading", "speed_mps": 0.8},
              "sensing": {"sensor": {"radius_m": 40, "clutter_per_scan": 0.2}}},
    "planner": {"max_boats_per_target": 2},
}
