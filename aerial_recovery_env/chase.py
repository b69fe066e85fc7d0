"""The chase camera that follows the child (``render_mode`` ``rgb_array`` frames and the
``human`` window's camera): behind it along its heading, above it."""

from __future__ import annotations

import math

import numpy as np

CHASE_BACK, CHASE_UP = 5.0, 2.5
"""The chase camera: metres behind the child along its heading, and above it."""


def _heading(rotation: np.ndarray) -> np.ndarray:
    fwd = np.array([rotation[0, 0], rotation[1, 0], 0.0])
    n = np.linalg.norm(fwd)
    return fwd / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])


def chase_eye(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Where the chase camera is for a child at ``position`` with attitude ``rotation``."""
    return position - CHASE_BACK * _heading(rotation) + np.array([0.0, 0.0, CHASE_UP])


def chase_angles(rotation: np.ndarray) -> tuple[float, float, float]:
    """The chase camera as PyBullet's GUI camera takes it: distance (m), yaw and pitch
    (degrees; yaw 0 looks along +y, so a camera behind a child heading psi has psi - 90)."""
    fwd = _heading(rotation)
    yaw = math.degrees(math.atan2(fwd[1], fwd[0])) - 90.0
    return math.hypot(CHASE_BACK, CHASE_UP), yaw, -math.degrees(math.atan2(CHASE_UP,
                                                                             CHASE_BACK))
