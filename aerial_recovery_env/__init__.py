"""Aerial recovery of a quadrotor: a Gymnasium environment backed by PyBullet.

``import aerial_recovery_env`` registers ``AerialRecovery-v0``::

    import gymnasium as gym
    import aerial_recovery_env  # noqa: F401

    env = gym.make("AerialRecovery-v0", scenario="circling", observation="state")
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from .config import SCENARIOS, QuadrotorParams, Scenario, make_scenario
from .env import ACTION_MODES, OBSERVATION_MODES, AerialRecoveryEnv
from .outcome import OUTCOMES
from .policy import Policy
from .truth import Truth

__all__ = [
    "ACTION_MODES", "OBSERVATION_MODES", "OUTCOMES", "SCENARIOS", "AerialRecoveryEnv",
    "Policy", "QuadrotorParams", "Scenario", "Truth", "make_scenario", "make_time_limited",
]
__version__ = "0.1.0"

ENV_ID = "AerialRecovery-v0"


def make_time_limited(**kwargs: Any) -> gym.Env:
    """The registered entry point: the environment inside a ``TimeLimit`` of the scenario's
    ``time_limit``. The limit depends on the scenario and its overrides, so it cannot be a
    fixed ``max_episode_steps`` in ``register``. (The bare environment also truncates at the
    same step, so constructing :class:`AerialRecoveryEnv` directly is safe too.)"""
    env = AerialRecoveryEnv(**kwargs)
    return gym.wrappers.TimeLimit(env, max_episode_steps=env.max_episode_steps)


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="aerial_recovery_env:make_time_limited",
                 vector_entry_point="aerial_recovery_env.vector:AerialRecoveryVectorEnv",
                 disable_env_checker=False)
