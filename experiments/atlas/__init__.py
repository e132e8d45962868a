"""The robustness atlas (`make atlas`): its axes and points, the run, the full-stack subset and
the report."""
