"""Anatomical landmarks used by the initial alignment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validation import as_transform, as_vector3, transform_points


@dataclass(frozen=True)
class Landmarks:
    """Fovea and optic nerve head centre, (3,) each [m], in one cloud's frame.

    For porcine eyes, which have no fovea, the central fiducial wire stands in for it (seed 000).
    """

    fovea: np.ndarray
    onh: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "fovea", as_vector3(self.fovea, "Landmarks.fovea"))
        object.__setattr__(self, "onh", as_vector3(self.onh, "Landmarks.onh"))

    def as_array(self) -> np.ndarray:
        """(2, 3) array: fovea, onh."""
        return np.stack([self.fovea, self.onh])

    @classmethod
    def from_array(cls, arr: np.ndarray) -> "Landmarks":
        return cls(fovea=arr[0], onh=arr[1])

    def transformed(self, T: np.ndarray) -> "Landmarks":
        """The landmarks mapped by a (4, 4) rigid transform T_a_b (self in frame b)."""
        T = as_transform(T, "Landmarks.transformed T")
        return Landmarks.from_array(transform_points(T, self.as_array()))
