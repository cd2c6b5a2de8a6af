"""Seed 000's registration runs: schema and its SI specs, acquisition, the simulated annotator,
the run, its evaluation against the simulator's truth, and the Table 1 / Fig. 7 / Fig. 8
reports."""
