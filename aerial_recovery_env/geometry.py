"""The mother's shape, as boxes in her body frame: one description for the PyBullet bodies
(``sim.py``) and for the camera's planar renderer (``render.py``). Plain Python, no PyBullet.

Mother frame M: origin at her CoG, x to the nose, z up. The platform frame P sits
``platform_height`` above the CoG along z; its landing surface is the plane z_P = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import Scenario

FUSELAGE_HALF = (0.8, 0.13, 0.13)
WING_HALF = (0.25, 1.072, 0.02)  # span 2.144 m, paper Table 3
WING_OFFSET = (0.05, 0.0, 0.0)
PLATE_THICKNESS = 0.04
RIM_THICKNESS = 0.04

GROUND_RGB = (0.42, 0.55, 0.35)
AIRFRAME_RGB = ((0.85, 0.85, 0.88), (0.7, 0.72, 0.78))
PLATE_RGB = (0.55, 0.55, 0.58)
RIM_RGB = (0.9, 0.45, 0.1)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in its part's frame (M for the airframe, P for the platform)."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    rgb: tuple[float, float, float]
    textured_top: bool = False
    """The +z face carries the nested tag texture (the platform floor)."""


def airframe_boxes() -> list[Box]:
    """Fuselage and wing, in M."""
    return [Box((0.0, 0.0, 0.0), FUSELAGE_HALF, AIRFRAME_RGB[0]),
            Box(WING_OFFSET, WING_HALF, AIRFRAME_RGB[1])]


def platform_boxes(sc: Scenario) -> list[Box]:
    """Plate (top face at z_P = 0) and its four rim walls, in P."""
    half = sc.platform_size / 2.0
    t = RIM_THICKNESS / 2.0
    rim_h = max(sc.platform_rim / 2.0, 1e-3)
    rim_z = rim_h
    return [
        Box((0.0, 0.0, -PLATE_THICKNESS / 2.0), (half, half, PLATE_THICKNESS / 2.0), PLATE_RGB,
            textured_top=True),
        Box((0.0, half + t, rim_z), (half + 2 * t, t, rim_h), RIM_RGB),
        Box((0.0, -half - t, rim_z), (half + 2 * t, t, rim_h), RIM_RGB),
        Box((half + t, 0.0, rim_z), (t, half, rim_h), RIM_RGB),
        Box((-half - t, 0.0, rim_z), (t, half, rim_h), RIM_RGB),
    ]


def mother_extent(sc: Scenario) -> float:
    """Radius (m) around the platform centre that holds all of the mother's shape: her
    airframe (``platform_height`` below P) and the platform with its rim."""
    boxes = [Box((b.center[0], b.center[1], b.center[2] - sc.platform_height), b.half, b.rgb)
             for b in airframe_boxes()] + platform_boxes(sc)
    return max(math.sqrt(sum((abs(c) + h) ** 2 for c, h in zip(b.center, b.half)))
               for b in boxes)
