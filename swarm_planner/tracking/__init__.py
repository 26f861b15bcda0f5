"""Multi-target tracking, one module per role as in Stone Soup: motion models, Kalman
predictor/updater, measurement conversion, gating, association, initiation, deletion, the
tracker that composes them, track-to-track fusion and the metrics (docs/tracking.md)."""
