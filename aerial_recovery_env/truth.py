"""The ground-truth snapshot of one environment step, for scoring, plots and tests.

:meth:`AerialRecoveryEnv.truth` returns one :class:`Truth` per call: a frozen record of the
simulator's true state after the last ``reset`` or ``step``. It is what an evaluation harness,
a plot or a test reads; a policy must not (a real vehicle has no such thing), and the
observation modes ``state`` and ``vision`` carry none of it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .mother import MotherState

FloatArray = NDArray[np.float64]


class Truth(NamedTuple):
    """The true state of the child, the mother and the episode (W frame, SI).

    Immutable (a named tuple: one is made every step, so it must be cheap); its arrays are
    the environment's own and are replaced, never changed, by the next step.
    """

    time: float
    """Simulated time (s) since the reset."""
    position: FloatArray
    """Child CoG (m)."""
    velocity: FloatArray
    """Child CoG velocity (m/s)."""
    rotation: FloatArray
    """R_WB, (3, 3)."""
    body_rate: FloatArray
    """omega_B (rad/s, body frame)."""
    rotor_speeds: tuple[float, float, float, float]
    """FL, FR, RR, RL (rad/s)."""
    mother: MotherState
    """The mother and her platform as flown this step."""
    wind: tuple[float, float, float]
    """Air velocity at the formation (m/s): steady wind plus gust."""
    action: NDArray[np.float32]
    """The last action as applied (clipped); before the first step, the start action."""
    outcome: str | None
    """None while the episode runs, else one of :data:`aerial_recovery_env.OUTCOMES`."""
    touchdown_speed: float
    """Relative speed at the first platform contact (m/s), NaN before one."""
    landing_error: float
    """Horizontal CoG distance from the platform centre at capture (m), NaN otherwise."""
    airborne: bool
    """Whether the child has left the ground (a ground contact before is no crash)."""
    captured: bool
    """Whether the electromagnet holds the child."""
    plant: Any = None
    """The vehicle flown this episode (:class:`~aerial_recovery_env.plant.Plant`)."""
