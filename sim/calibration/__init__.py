"""Seed 001's calibration scene: SHER with the off-axis needle over a target board or an
open-sky retina patch (``scene``, ``board``, ``retina``), its OCT volumes (``render``) and the
truth that only the evaluation reads (``truth``)."""
