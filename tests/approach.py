"""The generator's test approach: a platform circling at 11.5 m/s on a 78 m radius, chased
from 30 m outside the circle (the jerk on its rate bound for seconds, then tracking)."""

from __future__ import annotations

import numpy as np

SPEED, RADIUS = 11.5, 78.0
START = np.array([RADIUS + 30.0, 0.0, 10.0])
"""Where the generator's model starts (m)."""


def circling_reference(cfg, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference's positions, velocities and accelerations over the horizon at ``step``
    (each (T, 3)) for the generator configuration ``cfg`` (its ``dt`` and ``horizon``)."""
    w = SPEED / RADIUS
    th = w * (step * cfg.dt + cfg.dt * np.arange(1, cfg.horizon + 1))
    ref_p = np.column_stack([RADIUS * np.cos(th), RADIUS * np.sin(th), np.full_like(th, 8)])
    ref_v = np.column_stack([-RADIUS * w * np.sin(th), RADIUS * w * np.cos(th), 0 * th])
    ref_a = np.column_stack([-w * w * ref_p[:, 0], -w * w * ref_p[:, 1], 0 * th])
    return ref_p, ref_v, ref_a


def relative_problem(gen, step: int) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """The reference at ``step`` (:func:`circling_reference`), and the generator ``gen``'s
    problem relative to its model's position as :class:`~baselines.condensed.CondensedQP`
    takes it: the start (3 axes, [p, v, a]) with zero positions and the reference (T, 3
    axes, 3 components)."""
    ref_p, ref_v, ref_a = circling_reference(gen.cfg, step)
    x0 = gen.state.copy()
    origin = x0[:, 0].copy()
    x0[:, 0] = 0.0
    return (ref_p, ref_v, ref_a), x0, np.stack([ref_p - origin, ref_v, ref_a], axis=-1)
