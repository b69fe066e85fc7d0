"""The child flight controller's own navigation solution (its GPS/IMU fusion output).

The position error is a slow GPS drift (first-order Gauss-Markov, ``nav_bias_time``) plus a
fast error correlated over 0.5 s (a fused estimate is smooth, not white); velocity, attitude
and gyro errors are white. Every draw from the sensor's own generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import Scenario
from ..observation import ObsField
from ..rotations import quat_to_rot_rows
from ..truth import Truth
from .base import GaussMarkov, Sensor

FloatArray = NDArray[np.float64]

FAST_ERROR_TIME = 0.5
"""Correlation time (s) of the fast navigation position error."""


@dataclass(frozen=True)
class NavSolution:
    """The child's own navigation estimate (what its flight controller reports)."""

    position: FloatArray
    """m, W."""
    velocity: FloatArray
    """m/s, W."""
    rotation: FloatArray
    """R_WB estimate, (3, 3)."""
    body_rate: FloatArray
    """rad/s, body frame."""


class NavigationSensor(Sensor):
    """Errors of the child's navigation solution; :attr:`solution` is the latest one."""

    name = "navigation"
    stream = "navigation"
    FIELDS = (
        ObsField("position", 3, 100.0, 10.0, "m", "own navigation position p_W (GPS/IMU fusion)"),
        ObsField("velocity", 3, 10.0, 10.0, "m/s", "own navigation velocity v_W"),
        ObsField("rotation", 9, 1.0, 1.0, "", "own attitude R_WB, row-major"),
        ObsField("body_rate", 3, 10.0, 10.0, "rad/s", "own gyro omega_B"),
    )

    def __init__(self, scenario: Scenario | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.solution: NavSolution | None = None
        if scenario is not None and rng is not None:
            self._start(scenario, rng)

    def _start(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.sc = scenario
        self.rng = rng
        self.dt = 1.0 / scenario.control_hz
        self.bias = GaussMarkov(rng, scenario.nav_position_bias, scenario.nav_bias_time)
        self.fast = GaussMarkov(rng, scenario.nav_position_noise, FAST_ERROR_TIME)

    def reset(self, scenario: Scenario, rng: np.random.Generator, truth: Truth) -> None:
        self._start(scenario, rng)

    def sense(self, truth: Truth) -> None:
        self.solution = self.measure(self.dt, truth.position, truth.velocity, truth.rotation,
                                     truth.body_rate)

    def contribute(self, out: dict[str, Any]) -> None:
        nav = self.solution
        out["position"] = nav.position
        out["velocity"] = nav.velocity
        out["rotation"] = nav.rotation.reshape(-1)
        out["body_rate"] = nav.body_rate

    def measure(self, dt: float, p: FloatArray, v: FloatArray, r: FloatArray,
                omega_b: FloatArray) -> NavSolution:
        sc = self.sc
        n = self.rng.standard_normal(15)  # one draw for all channels: cheaper at 100 Hz
        p_err = self.bias.step(dt, n[0:3]) + self.fast.step(dt, n[3:6])
        v_err = sc.nav_velocity_noise * n[6:9]
        ex, ey, ez = (0.5 * sc.nav_attitude_noise * n[9:12]).tolist()
        # small rotation through its quaternion (cheaper than Rodrigues, same to O(e^3)),
        # and R R_err, in plain floats (cheaper than NumPy at 3 x 3)
        k = 1.0 / math.sqrt(1.0 + ex * ex + ey * ey + ez * ez)
        e = quat_to_rot_rows(ex * k, ey * k, ez * k, k)
        rows = r.tolist()
        r_est = np.array([[a * e[0] + b * e[3] + c * e[6], a * e[1] + b * e[4] + c * e[7],
                           a * e[2] + b * e[5] + c * e[8]] for a, b, c in rows])
        w_err = sc.nav_rate_noise * n[12:15]
        return NavSolution(p + p_err, v + v_err, r_est, omega_b + w_err)
