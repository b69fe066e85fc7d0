"""``AerialRecovery-v0``'s vector entry point: N environments in one process.

    envs = gymnasium.make_vec("AerialRecovery-v0", num_envs=16,
                              vectorization_mode="vector_entry_point", scenario="hover")

What it is: the N environments (each exactly ``gymnasium.make("AerialRecovery-v0", ...)``)
stepped in turn in this process, with Gymnasium's vector API around them (batched
observations, rewards and flags, the info dict with its ``_key`` masks, autoreset in the
chosen ``autoreset_mode``, by default the next step after an episode ends), so that a
learner makes one policy call for all N and no process boundary is crossed. ``reset(seed=s)``
seeds environment i with ``s + i``: the same episodes as N single environments on those
seeds (``tests/test_env.py``). What it is not (yet): the environments' work is not batched
across them; each still runs its own step, so N of them give N times one environment's
steps in N times its time (``benchmarks/vector.py`` measures it; design document, "Speed").
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
from gymnasium.vector import AutoresetMode, SyncVectorEnv

MAX_ENVS = 1024


class AerialRecoveryVectorEnv(SyncVectorEnv):
    """``num_envs`` environments of the same settings (``**kwargs``: those of
    ``gymnasium.make("AerialRecovery-v0", ...)``), or, with ``env_fns``, the environments
    those functions make (e.g. wrapped for training); see the module docstring."""

    def __init__(self, num_envs: int = 1, env_fns: Sequence[Callable[[], gym.Env]] | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 **kwargs: Any) -> None:
        from . import make_time_limited

        if env_fns is None:
            if isinstance(num_envs, bool) or not isinstance(num_envs, int) \
                    or not 1 <= num_envs <= MAX_ENVS:
                raise ValueError(f"num_envs must be an integer in [1, {MAX_ENVS}], got "
                                 f"{num_envs!r}")
            kwargs.pop("max_episode_steps", None)  # the scenario's time_limit sets it
            env_fns = [functools.partial(make_time_limited, **kwargs) for _ in range(num_envs)]
        elif kwargs:
            raise ValueError(f"pass either env_fns or environment settings, not both "
                             f"(got {sorted(kwargs)})")
        super().__init__(list(env_fns), copy=True, autoreset_mode=autoreset_mode)
