"""Experiments: the episode runner, sweeps, metrics and reports."""
