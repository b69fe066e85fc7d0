"""Stable-Baselines3's ``VecEnv`` over a Gymnasium vector environment.

SB3 has its own vector API (``step_async``/``step_wait``, auto-reset inside the step with the
last observation in ``info["terminal_observation"]``, one info dict per environment);
Gymnasium's ``VectorEnv`` batches the infos and, in its ``same-step`` autoreset mode, puts
the last observation in ``info["final_obs"]``. :class:`SB3VectorEnv` translates, so an SB3
learner drives :class:`aerial_recovery_env.vector.AerialRecoveryVectorEnv` (or any
``same-step`` Gymnasium vector environment) in this process::

    venv = SB3VectorEnv(gymnasium.make_vec("AerialRecovery-v0", num_envs=16,
                                           vectorization_mode="vector_entry_point",
                                           autoreset_mode="SameStep"))
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


class SB3VectorEnv(VecEnv):
    """SB3 ``VecEnv`` view of a Gymnasium vector environment in ``same-step`` autoreset."""

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        mode = venv.metadata.get("autoreset_mode")
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.SAME_STEP.value):
            raise ValueError(f"SB3VectorEnv needs autoreset_mode='{AutoresetMode.SAME_STEP.value}' "
                             f"(SB3 resets within the step), got {mode!r}")
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._seed: int | None = None

    def reset(self) -> Any:
        obs, info = self.venv.reset(seed=self._seed)
        self._seed = None
        self.reset_infos = self._split(info)
        return obs

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next reset (environment i gets ``seed + i``)."""
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        obs, reward, term, trunc, info = self.venv.step(self._actions)
        infos = self._split(info.get("final_info", {}), like=info)
        final = info.get("final_obs")
        done = np.logical_or(term, trunc)
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = final[i]
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, np.asarray(reward, dtype=np.float32), done, infos

    def _split(self, info: dict, like: dict | None = None) -> list[dict]:
        """One dict per environment from Gymnasium's batched info (``_key`` masks); ``like``
        adds the step's own info where an episode did not end."""
        out: list[dict] = [{} for _ in range(self.num_envs)]
        for source in ([like] if like is not None else []) + [info]:
            for key, value in source.items():
                if key.startswith("_") or key in ("final_info", "final_obs"):
                    continue
                mask = source.get("_" + key)
                # a nested dict (e.g. the reward terms) is batched key by key
                parts = self._split(value) if isinstance(value, dict) else value
                for i in range(self.num_envs):
                    if mask is None or mask[i]:
                        out[i][key] = parts[i]
        return out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.venv.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self.venv.envs[i], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        from stable_baselines3.common import env_util

        return [env_util.is_wrapped(self.venv.envs[i], wrapper_class)
                for i in self._get_indices(indices)]
