"""The vehicle an episode flies: the nominal child, randomised and drawn with a spread.

Every policy builds its model from the nominal :class:`~aerial_recovery_env.config.
QuadrotorParams` (``env.child_params``: what a datasheet and a scale give). The vehicle the
simulator flies is drawn per episode from the scenario's spreads (each a relative standard
deviation, the draw bounded at three of them): the mass (the inertia scales with it, the
shape staying the same), each rotor-drag coefficient, the motor time constant and each
rotor's thrust coefficient. The autopilot's rate loop and mixer keep the nominal values,
as a real autopilot's allocation does. The drawn vehicle is ground truth:
``env.truth().plant``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .config import QuadrotorParams, Scenario, validate

SPREAD_BOUND = 3.0
"""A draw is bounded at this many standard deviations."""


@dataclass(frozen=True)
class Plant:
    """The vehicle one episode flies."""

    params: QuadrotorParams
    """Its mass, inertia, rotor drag and motor time constant (the rest as nominal)."""
    rotor_gains: tuple[float, float, float, float]
    """Each rotor's thrust coefficient over the nominal one (FL, FR, RR, RL)."""

    @property
    def exact(self) -> bool:
        """Whether it is the nominal vehicle itself (every rotor as nominal)."""
        return self.rotor_gains == (1.0, 1.0, 1.0, 1.0)


def scale_mass(params: QuadrotorParams, factor: float) -> QuadrotorParams:
    """The same vehicle ``factor`` times heavier, its inertia scaled alike."""
    return dataclasses.replace(params, mass=params.mass * factor,
                               inertia=tuple(j * factor for j in params.inertia))


def _factor(rng: np.random.Generator, spread: float, size: int | None = None):
    x = rng.standard_normal(size)
    return 1.0 + spread * np.clip(x, -SPREAD_BOUND, SPREAD_BOUND)


def has_spread(scenario: Scenario) -> bool:
    return (scenario.plant_mass_spread > 0.0 or scenario.plant_drag_spread > 0.0
            or scenario.plant_motor_spread > 0.0 or scenario.plant_thrust_spread > 0.0)


def draw_plant(vehicle: QuadrotorParams, scenario: Scenario,
               rng: np.random.Generator | None) -> Plant:
    """The episode's vehicle around ``vehicle`` (the nominal, or the randomised mission's
    draw) with the scenario's spreads; ``vehicle`` itself when there are none."""
    if not has_spread(scenario):
        return Plant(vehicle, (1.0, 1.0, 1.0, 1.0))
    sc = scenario
    mass = float(_factor(rng, sc.plant_mass_spread))
    drag = _factor(rng, sc.plant_drag_spread, 3)
    tau = float(_factor(rng, sc.plant_motor_spread))
    gains = _factor(rng, sc.plant_thrust_spread, 4)
    p = scale_mass(vehicle, mass)
    p = dataclasses.replace(p, rotor_drag=tuple(float(d * f) for d, f in
                                                zip(vehicle.rotor_drag, drag)),
                            motor_time_constant=vehicle.motor_time_constant * tau)
    validate(p)
    return Plant(p, tuple(float(g) for g in gains))
