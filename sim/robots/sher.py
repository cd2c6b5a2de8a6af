"""The Steady-Hand Eye Robot (SHER) of seed 001, section II-A: X, Y, Z translation stages with
1 µm absolute encoders, then roll and tilt of the tool. Numbers: assets/robots/sher/README.md.

World frame = SHER base frame. In seed 001 only the stages move (the needle sits off the tool
axis, so rotations would move its tip); IK therefore moves x, y, z by default.
"""

from __future__ import annotations

import numpy as np

from .base import ASSETS, Composition, Encoder, Rig, RobotSpec, compose

STAGE_ENCODER_RESOLUTION = 1e-6       # [m], absolute encoders on the stages (seed 001, II-A)
STAGE_ENCODER_NOISE = 0.1e-6          # [m] std before quantisation (chosen)
# [rad] (chosen): 2^20 counts per turn, 0.5 µm at the needle tip 90 mm from the tilt axis
ROTARY_ENCODER_RESOLUTION = 2 * np.pi / 2 ** 20

_STAGE = Encoder(STAGE_ENCODER_RESOLUTION, STAGE_ENCODER_NOISE)
_ROTARY = Encoder(ROTARY_ENCODER_RESOLUTION, 0.0)

SPEC = RobotSpec(
    name="sher",
    asset=ASSETS / "robots" / "sher" / "sher.xml",
    scene=ASSETS / "robots" / "sher" / "scene.xml",
    joint_names=("x", "y", "z", "roll", "tilt"),
    actuator_names=("x", "y", "z", "roll", "tilt"),
    home=(0.0, 0.0, 0.0, 0.0, 0.0),
    ik_joints=("x", "y", "z"),
    encoders=(_STAGE, _STAGE, _STAGE, _ROTARY, _ROTARY),
    default_instrument="needle",
)


def load(instrument: str = "needle") -> Composition:
    """SHER with an instrument at its tool mount, as one mjcf.RootElement (+ tip site name)."""
    return compose(SPEC, instrument)


def rig(instrument: str = "needle") -> Rig:
    """A simulated SHER (world = base frame) with ``instrument``."""
    return Rig(SPEC, instrument)
