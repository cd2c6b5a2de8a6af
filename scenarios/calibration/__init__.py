"""Seed 001's calibration runs: schema and its SI specs, acquisition of the calibration
volumes, target picking, the run, its evaluation and the Tables I-II report."""
