"""The reward: named terms with their weights, from the true state (no PyBullet).

Per step the reward is the sum of :data:`REWARD_WEIGHTS`' terms (each reported in
``info["reward_terms"]``): ``progress`` is potential-based (the change of minus the distance
to a landing funnel whose goal height over the platform equals the horizontal distance,
capped at the safe height), so it does not change which policy is optimal; ``velocity``
weighs the relative speed by closeness (``exp(-d / 3 m)``); ``tilt``, ``spin`` and
``action_rate`` are shaping penalties; ``capture`` (scaled by the landing error) and
``failure`` are paid once, at the end.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .config import Scenario
from .mother import MotherState

REWARD_WEIGHTS = {
    "progress": 2.0,       # per metre of closing on the landing funnel (potential-based)
    "velocity": -0.005,    # per m/s of relative speed, weighted by closeness (per step: at
                           # 100 Hz it costs 0.5 v per second, below the 2 v of progress)
    "tilt": -0.02,         # per rad^2 of tilt
    "spin": -0.002,        # per (rad/s)^2 of body rate
    "action_rate": -0.01,  # per squared change of the normalised action
    "capture": 100.0,      # once, on capture, scaled by (1 - 0.5 landing_error / capture_radius)
    "failure": -50.0,      # once, on crash, hard landing or leaving the arena
}
CLOSENESS_LENGTH = 3.0
"""Horizontal distance (m) over which the velocity term's weight falls by e."""


def funnel_distance(p: NDArray[np.float64], mother: MotherState, rest_height: float,
                    safe_height: float) -> float:
    """Distance (m) of the CoG ``p`` to the landing funnel over the platform."""
    return _funnel(*map(float, p), mother.rotation.tolist(),
                   mother.platform_position.tolist(), rest_height, safe_height)


def _funnel(x: float, y: float, z: float, rows: list[list[float]], plat: list[float],
            rest_height: float, safe_height: float) -> float:
    # R^T (p - platform) in plain floats: cheaper than NumPy on 3-vectors
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
    dx, dy, dz = x - plat[0], y - plat[1], z - plat[2]
    d_xy = math.hypot(r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz)
    goal_h = rest_height + min(d_xy, safe_height)
    return math.hypot(d_xy, r02 * dx + r12 * dy + r22 * dz - goal_h)


class Reward:
    """The reward of one episode (it holds the last potential)."""

    def __init__(self, rest_height: float) -> None:
        self.rest_height = rest_height
        self.safe_height = 0.0
        self.capture_radius = 1.0
        self._phi = 0.0

    @property
    def potential(self) -> float:
        """The last potential (minus the distance to the landing funnel, m)."""
        return self._phi

    @potential.setter
    def potential(self, value: float) -> None:
        self._phi = value

    def _potential(self, p: NDArray[np.float64], mother: MotherState) -> float:
        return -funnel_distance(p, mother, self.rest_height, self.safe_height)

    def reset(self, scenario: Scenario, p: NDArray[np.float64], mother: MotherState) -> None:
        """A new episode (its scenario's safe height and capture radius)."""
        self.safe_height = scenario.safe_height
        self.capture_radius = scenario.capture_radius
        self._phi = self._potential(p, mother)

    def terms(self, p: NDArray[np.float64], v: NDArray[np.float64], r: NDArray[np.float64],
              omega_b: NDArray[np.float64], mother: MotherState, action: NDArray[np.float64],
              prev_action: NDArray[np.float32], outcome: str | None,
              landing_error: float) -> dict[str, float]:
        """This step's terms, from the true state after it and the action that led there."""
        w = REWARD_WEIGHTS
        px, py, pz = p.tolist()
        plat = mother.platform_position.tolist()
        phi = -_funnel(px, py, pz, mother.rotation.tolist(), plat, self.rest_height,
                       self.safe_height)
        progress = w["progress"] * (phi - self._phi)
        self._phi = phi
        closeness = math.exp(-math.hypot(px - plat[0], py - plat[1]) / CLOSENESS_LENGTH)
        (vx, vy, vz), (ux, uy, uz) = v.tolist(), mother.platform_velocity.tolist()
        dx, dy, dz = vx - ux, vy - uy, vz - uz
        v_rel = math.sqrt(dx * dx + dy * dy + dz * dz)
        tilt = math.acos(max(-1.0, min(1.0, float(r[2, 2]))))
        wx, wy, wz = omega_b.tolist()
        (a0, a1, a2, a3), (b0, b1, b2, b3) = action.tolist(), prev_action.tolist()
        d0, d1, d2, d3 = a0 - b0, a1 - b1, a2 - b2, a3 - b3
        terms = {
            "progress": progress,
            "velocity": w["velocity"] * v_rel * closeness,
            "tilt": w["tilt"] * tilt * tilt,
            "spin": w["spin"] * (wx * wx + wy * wy + wz * wz),
            "action_rate": w["action_rate"] * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3),
            "capture": 0.0,
            "failure": 0.0,
        }
        if outcome == "captured":
            terms["capture"] = w["capture"] * (
                1.0 - 0.5 * landing_error / self.capture_radius)
        elif outcome is not None:
            terms["failure"] = w["failure"]
        return terms
