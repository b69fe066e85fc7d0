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
from numba import njit
from numpy.typing import NDArray

from ..config import Scenario
from ..observation import ObsField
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
        bias, fast = self.bias, self.fast
        b_phi, b_q = bias.coefficients(dt)
        f_phi, f_q = fast.coefficients(dt)
        bias.value, fast.value, pos, vel, rot, rate = _measure_kernel(
            n, bias.value, b_phi, b_q, fast.value, f_phi, f_q, sc.nav_velocity_noise,
            0.5 * sc.nav_attitude_noise, sc.nav_rate_noise, p, v, r, omega_b)
        return NavSolution(pos, vel, rot, rate)


@njit(cache=True)
def _measure_kernel(n: FloatArray, bias: FloatArray, b_phi: float, b_q: float,
                    fast: FloatArray, f_phi: float, f_q: float, vel_noise: float,
                    half_att_noise: float, rate_noise: float, p: FloatArray, v: FloatArray,
                    r: FloatArray, w: FloatArray) -> tuple:
    """The navigation errors of one measurement from the 15 normals ``n``: the two
    Gauss-Markov position errors advanced (``x <- phi x + q n``), the velocity and rate
    errors white, and the attitude turned by a small rotation through its quaternion
    (``(e/2, 1)`` normalised; cheaper than Rodrigues, the same to O(e^3)), R R_err. Each
    sum in the order the NumPy version summed, so the episodes are the same bit for bit."""
    b_new, f_new = np.empty(3), np.empty(3)
    pos, vel, rate = np.empty(3), np.empty(3), np.empty(3)
    for i in range(3):
        b_new[i] = b_phi * bias[i] + b_q * n[i]
        f_new[i] = f_phi * fast[i] + f_q * n[3 + i]
        pos[i] = p[i] + (b_new[i] + f_new[i])
        vel[i] = v[i] + vel_noise * n[6 + i]
        rate[i] = w[i] + rate_noise * n[12 + i]
    ex, ey, ez = half_att_noise * n[9], half_att_noise * n[10], half_att_noise * n[11]
    k = 1.0 / math.sqrt(1.0 + ex * ex + ey * ey + ez * ez)
    x, y, z = ex * k, ey * k, ez * k
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = k * x, k * y, k * z
    # rotations.quat_to_rot_rows's rows, written out: a kernel here calls only kernels of
    # its own file, since Numba's cache does not see a change in another file's
    e = (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
         2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
         2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))
    rot = np.empty((3, 3))
    for i in range(3):
        a, b, c = r[i, 0], r[i, 1], r[i, 2]
        rot[i, 0] = a * e[0] + b * e[3] + c * e[6]
        rot[i, 1] = a * e[1] + b * e[4] + c * e[7]
        rot[i, 2] = a * e[2] + b * e[5] + c * e[8]
    return b_new, f_new, pos, vel, rot, rate
