"""The navigator's edges: training runs, policy files, held-out evaluation and single-map runs."""
