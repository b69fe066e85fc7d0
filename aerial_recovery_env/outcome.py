"""How an episode ends: the capture rules, the crash rules and the arena's bounds.

Plain NumPy, no PyBullet: the environment hands :class:`TouchdownJudge` what the simulator
says (which bodies the child touches, its pose and velocity, the platform's pose), so each
rule is testable on numbers. The rules (design document, section "Outcomes"):

* a contact with the mother's airframe is ``crashed_mother``; with the ground, once the child
  has been airborne, ``crashed_ground`` (also when it falls through the ground plane);
* the first platform contact fixes the touchdown speed (relative to the platform's material
  point under the CoG); above ``touchdown_speed_limit`` it is a ``hard_landing``;
* a platform contact with the CoG outside the capture zone (``capture_radius`` in x and y of
  the platform frame) is ``crashed_platform``; inside it, with the CoG within
  ``capture_height`` of its resting height and the tilt under :data:`MAX_CAPTURE_TILT`, the
  electromagnet holds the child: ``captured``; in contact for :data:`PLATFORM_CONTACT_TIMEOUT`
  without that, ``crashed_platform``;
* further than ``max_separation`` from the platform horizontally or above ``ceiling``:
  ``out_of_bounds``; ``timeout`` (a truncation) is the environment's.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .config import Scenario

FloatArray = NDArray[np.float64]

OUTCOMES = ("captured", "crashed_ground", "crashed_platform", "crashed_mother", "hard_landing",
            "out_of_bounds", "timeout")
AIRBORNE_HEIGHT = 0.3
"""CoG height (m) over its resting height above which the child counts as airborne."""
MAX_CAPTURE_TILT = math.radians(45.0)
"""Largest tilt (rad) of the child relative to the platform at which the magnet holds it.
At 11.5 m/s airspeed the child flies about 30 deg nose-down relative to the platform to hold
off the rotor drag, and touches down so; the 0.1 m height window is the binding limit (it
admits about 33 deg for the 0.4 m x 0.1 m airframe). This bound only rules out a child on
its side or upside down."""
PLATFORM_CONTACT_TIMEOUT = 2.0
"""Seconds in contact with the platform without meeting the capture conditions before the
touchdown counts as a failed (off-zone) landing."""
GROUND_FLOOR = -1.0
"""CoG height (m) below which the child has numerically passed through the ground."""


class TouchdownJudge:
    """The outcome of one episode, decided contact by contact."""

    def __init__(self, scenario: Scenario, rest_height: float, physics_dt: float) -> None:
        self.scenario = scenario
        self.rest_height = rest_height
        self.physics_dt = physics_dt
        self.reset(airborne=False)

    def reset(self, airborne: bool, scenario: Scenario | None = None) -> None:
        if scenario is not None:
            self.scenario = scenario
        self.outcome: str | None = None
        self.touchdown_speed = math.nan
        self.landing_error = math.nan
        self.contact_time = 0.0
        self.airborne = airborne

    def is_airborne_height(self, z: float) -> bool:
        return z > self.rest_height + AIRBORNE_HEIGHT

    @property
    def failed(self) -> bool:
        return self.outcome is not None and self.outcome != "captured"

    def contacts(self, kinds: set[str]) -> bool:
        """Judge the bodies touched (``ground``, ``platform``, ``airframe``). True when a
        platform contact remains to be judged by :meth:`platform_contact`."""
        if "airframe" in kinds:
            self.outcome = "crashed_mother"
            return False
        if "ground" in kinds and self.airborne:
            self.outcome = "crashed_ground"
            return False
        return "platform" in kinds and self.outcome != "captured"

    def platform_contact(self, p: FloatArray, r_wb: FloatArray, vel_before: FloatArray,
                         p_wp: FloatArray, r_wp: FloatArray, v_wp: FloatArray,
                         w_wp: FloatArray) -> None:
        """Judge a platform contact: CoG ``p``, attitude ``r_wb``, velocity before the step,
        and the platform frame's origin, R_WP, velocity and angular velocity (all W)."""
        sc = self.scenario
        if math.isnan(self.touchdown_speed):
            v_rel = np.asarray(vel_before) - (v_wp + np.cross(w_wp, p - p_wp))
            self.touchdown_speed = float(np.linalg.norm(v_rel))
            if self.touchdown_speed > sc.touchdown_speed_limit:
                self.outcome = "hard_landing"
                return
        rel = r_wp.T @ (p - p_wp)  # CoG in the platform frame
        if abs(rel[0]) > sc.capture_radius or abs(rel[1]) > sc.capture_radius:
            self.outcome = "crashed_platform"
            return
        r_pb = r_wp.T @ r_wb
        tilt = math.acos(max(-1.0, min(1.0, float(r_pb[2, 2]))))
        if abs(rel[2] - self.rest_height) <= sc.capture_height and tilt <= MAX_CAPTURE_TILT:
            self.outcome = "captured"
            self.landing_error = float(math.hypot(rel[0], rel[1]))
            return
        self.contact_time += self.physics_dt
        if self.contact_time > PLATFORM_CONTACT_TIMEOUT:
            self.outcome = "crashed_platform"

    def bounds(self, p: FloatArray, platform_position: FloatArray) -> None:
        """Leaving the arena, or falling through the ground (numerically lost)."""
        sc = self.scenario
        d = p - platform_position
        if math.hypot(d[0], d[1]) > sc.max_separation or p[2] > sc.ceiling:
            self.outcome = "out_of_bounds"
        elif p[2] < GROUND_FLOOR:
            self.outcome = "crashed_ground"
