"""Where the robot is sent (the rig's side): each picked OCT point mapped into the robot's
measured frame by the run's registration (``PipelineResult.map_points``), and the instrument's
approach along its own axis: the tip stops ``standoff`` short of the mapped point, after a
pre-position ``approach`` farther back on the same line.

The axis is what the rig knows of its instrument: the line from its RCM through the mapped
point (RCM robot; the RCM where the robot was designed to put it), or the probe's upright
axis from its encoders (SHER)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sites import intended, tool_axes


@dataclass(frozen=True)
class Aims:
    """mapped (K, 3): the picked points in the robot's measured frame [m]; axes (K, 3) unit
    approach axes; aims, pre (K, 3): where the tip is sent and the pre-position before it."""

    mapped: np.ndarray
    axes: np.ndarray
    aims: np.ndarray
    pre: np.ndarray


def instrument_axes(scene, mapped: np.ndarray, kin=None) -> np.ndarray:
    """(K, 3) unit approach axes at the mapped points, as the rig knows them: from the RCM
    (RCM robot) or the probe's axis at home read through ``kin`` (SHER; None: exact)."""
    rig = scene.rig
    return tool_axes(mapped, scene.rcm_world,
                     lambda: rig.measured_tip(np.array([rig.spec.home], dtype=float), kin)[1][0])


def aims_of(mapped: np.ndarray, axes: np.ndarray, standoff: np.ndarray,
            approach: float) -> Aims:
    """The aims ``standoff`` (K,) [m] short of the mapped points and the pre-positions
    ``approach`` [m] farther back, along ``axes``."""
    return Aims(mapped, axes, intended(mapped, axes, standoff),
                intended(mapped, axes, standoff + approach))
