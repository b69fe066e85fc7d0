"""Where and how the child starts an episode (plain NumPy).

``start_mode="ground"``: at rest on the ground at ``child_start``, motors stopped.
``"above_platform"`` (the ``*-terminal`` scenarios): at the safe height over the platform
(offset by ``child_start``) in steady flight alongside the mother: her velocity, the attitude
and thrust that balance gravity, her acceleration and the rotor drag in the wind, her
angular velocity. ``start_jitter`` adds a random horizontal offset (and a tenth of it in
m/s) from the episode's start stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import QuadrotorParams, Scenario
from .mother import MotherState
from .quadrotor import steady_flight_attitude

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Start:
    position: FloatArray
    """CoG (m, W)."""
    rotation: FloatArray
    """R_WB."""
    velocity: FloatArray
    """m/s, W."""
    angular_velocity: FloatArray
    """rad/s, W."""
    rotor_speed: float
    """Every rotor's speed (rad/s)."""
    in_flight: bool
    """Started in the air (a ground contact then is a crash)."""


def start_state(sc: Scenario, vehicle: QuadrotorParams, mother: MotherState,
                wind: tuple[float, float, float], rest_height: float,
                rng: np.random.Generator) -> Start:
    """The start of ``vehicle`` (the flown one) in scenario ``sc``."""
    jitter = np.zeros(3)
    vjit = np.zeros(3)
    if sc.start_jitter > 0.0:
        jitter[:2] = sc.start_jitter * rng.standard_normal(2)
        vjit[:2] = 0.1 * sc.start_jitter * rng.standard_normal(2)
    if sc.start_mode == "ground":
        p = np.asarray(sc.child_start, dtype=float) + jitter
        p[2] += rest_height
        return Start(p, np.eye(3), np.zeros(3), np.zeros(3), 0.0, False)
    ms = mother
    p = (ms.platform_position + np.array([0.0, 0.0, sc.safe_height + rest_height])
         + np.asarray(sc.child_start, dtype=float) + jitter)
    v = ms.velocity + vjit
    # steady flight alongside the mother: thrust balances gravity, her acceleration and the
    # rotor drag
    heading = math.atan2(ms.rotation[1, 0], ms.rotation[0, 0])
    r, thrust = steady_flight_attitude(vehicle, v, ms.acceleration, heading, wind)
    return Start(p, r, v, ms.angular_velocity.copy(),
                 math.sqrt(thrust / (4.0 * vehicle.thrust_coefficient)), True)
