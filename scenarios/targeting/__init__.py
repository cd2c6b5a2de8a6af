"""Targeting runs: sites picked in the diagnostic OCT, mapped into the robot's frame by the
run's registration, reached by the robot in physics, judged against the simulator's truth.

Rig side (what a real system has): ``pick`` (the surgeon's click snapped to the segmented
OCT surface), ``aim`` (the registration's map and the instrument's approach axis), ``reach``
(the robot driven on its encoders). Truth side (evaluation only): ``sites`` (where each site
really is) and ``evaluate`` (the tip's error and margin). ``runner`` joins them; ``report`` and
``budget`` (the error budget) build on its results."""
