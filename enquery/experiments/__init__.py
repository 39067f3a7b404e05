"""Experiment runners: one readable module per paper experiment, run outside CI."""
