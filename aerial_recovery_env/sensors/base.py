"""The sensor interface, and the noise process the sensors share. Plain NumPy.

A sensor is one class in one file: its name, the name of its random stream, the observation
fields it contributes (:class:`~aerial_recovery_env.observation.ObsField`, in the order they
appear in the state vector) and four methods. The environment builds one of each registered
sensor (:func:`aerial_recovery_env.sensors.register_sensor`), then per episode:

* :meth:`Sensor.reset` with the episode's scenario, the sensor's own seeded generator and the
  true state at the start;
* :meth:`Sensor.sense` once per control step (and once after the reset) with the true state;
* :meth:`Sensor.contribute` writes its fields, in SI units, into the observation being built;
  sensors contribute in registration order, so a later one may read an earlier one's field
  (the radio subtracts the navigation position).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ..observation import ObsField

if TYPE_CHECKING:
    from ..config import QuadrotorParams, Scenario
    from ..truth import Truth

FloatArray = NDArray[np.float64]


class Sensor:
    """Base class of the environment's sensors (see the module docstring)."""

    name: ClassVar[str] = ""
    """Key in the registry and in ``env.sensors``."""
    stream: ClassVar[str | None] = None
    """Name of the random stream it draws from (None: it draws nothing)."""
    FIELDS: ClassVar[tuple[ObsField, ...]] = ()
    """The state-vector fields it contributes."""

    def attach(self, scenario: Scenario, child: QuadrotorParams, world: Any,
               observation: str) -> None:
        """Once, when the environment is built (``world`` is its
        :class:`~aerial_recovery_env.sim.BulletWorld`; ``observation`` its mode)."""

    def reset(self, scenario: Scenario, rng: np.random.Generator, truth: Truth) -> None:
        """A new episode: ``scenario`` as drawn for it, ``rng`` the sensor's own stream."""
        raise NotImplementedError

    def sense(self, truth: Truth) -> None:
        """Measure the true state after a control step (and after the reset)."""
        raise NotImplementedError

    def contribute(self, out: dict[str, Any]) -> None:
        """Write this sensor's fields (SI values by field name) into ``out``."""
        raise NotImplementedError


class GaussMarkov:
    """Vector first-order Gauss-Markov process with stationary std ``sigma`` and time ``tau``.

    Discretised exactly: ``x <- exp(-dt/tau) x + sigma sqrt(1 - exp(-2 dt/tau)) w``.
    Starts from its stationary distribution.
    """

    def __init__(self, rng: np.random.Generator, sigma: float, tau: float, dim: int = 3) -> None:
        self.rng, self.sigma, self.tau = rng, sigma, tau
        self.value = sigma * rng.standard_normal(dim)
        self._dt = -1.0
        self._phi = self._q = 0.0

    def coefficients(self, dt: float) -> tuple[float, float]:
        """``(phi, q)`` of a step of ``dt``: ``x <- phi x + q w``."""
        if dt != self._dt:
            self._phi = math.exp(-dt / self.tau)
            self._q = self.sigma * math.sqrt(1.0 - self._phi**2)
            self._dt = dt
        return self._phi, self._q

    def step(self, dt: float, noise: FloatArray | None = None) -> FloatArray:
        """Advance by ``dt``; ``noise`` (standard normal, one per channel) if drawn already."""
        phi, q = self.coefficients(dt)
        if noise is None:
            noise = self.rng.standard_normal(self.value.size)
        self.value = phi * self.value + q * noise
        return self.value
