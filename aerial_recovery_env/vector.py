"""``AerialRecovery-v0``'s vector entry point: N environments in one process.

    envs = gymnasium.make_vec("AerialRecovery-v0", num_envs=16,
                              vectorization_mode="vector_entry_point", scenario="hover")

What it is: the N environments (each exactly ``gymnasium.make("AerialRecovery-v0", ...)``)
with Gymnasium's vector API around them (batched observations, rewards and flags, the info
dict with its ``_key`` masks, autoreset in the chosen ``autoreset_mode``, by default the next
step after an episode ends), so that a learner makes one policy call for all N and no
process boundary is crossed. ``reset(seed=s)`` seeds environment i with ``s + i``: the same
episodes as N single environments on those seeds (``tests/test_env.py``).

How it steps them: in the next-step and same-step autoreset modes, for the environments it
makes itself (``num_envs`` and settings, not ``env_fns``), through the batched step
(:mod:`.batch`): one compiled call steps every environment's free flight, each environment's
own Python only where the step needs PyBullet (contact possible), an episode ends, or the
compiled step does not cover its settings (the camera, turbulence, ...). The same results
bit for bit as stepping them in turn (``tests/test_batch.py``); at N = 16, ``state``
observations without the camera, several times one environment's steps per second
(``benchmarks/vector.py``; design document, "Speed"). ``batched=False``, ``env_fns`` or the
disabled autoreset mode: the environments stepped in turn
(:meth:`AerialRecoveryVectorEnv.step_in_turn`), Gymnasium's ``SyncVectorEnv.step`` with the
infos batched once a step, key by key, instead of environment by environment
(:func:`batch_infos`; ``tests/test_vector.py``).

While the batch holds an environment's state ahead of it, the environment's public methods
(``truth()``, ``step``, ``reset``, ``render``, ``set_child_state``) and this class's
``call``, ``get_attr`` and ``set_attr`` bring it up to date first; read any other attribute
of ``envs[i]`` after :meth:`AerialRecoveryVectorEnv.sync`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

MAX_ENVS = 1024


class AerialRecoveryVectorEnv(SyncVectorEnv):
    """``num_envs`` environments of the same settings (``**kwargs``: those of
    ``gymnasium.make("AerialRecovery-v0", ...)``), or, with ``env_fns``, the environments
    those functions make (e.g. wrapped for training); see the module docstring."""

    def __init__(self, num_envs: int = 1, env_fns: Sequence[Callable[[], gym.Env]] | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 batched: bool = True, **kwargs: Any) -> None:
        from . import make_time_limited
        from .batch import BatchCore

        own = env_fns is None
        if own:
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
        self.batch: BatchCore | None = None
        """The batched step (:mod:`.batch`): with ``batched`` (the default), for the
        environments this class makes itself, autoreset at the next step or the same."""
        if (batched and own and self.autoreset_mode != AutoresetMode.DISABLED
                and isinstance(self._observations, np.ndarray)):
            self.batch = BatchCore([e.unwrapped for e in self.envs])

    def sync(self) -> None:
        """Bring every environment up to date with the batch's state of it (module
        docstring); a no-op without a batch."""
        for env in self.envs:
            if env.unwrapped.batch_sync is not None:
                env.unwrapped.batch_sync()

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        self.sync()
        return super().call(name, *args, **kwargs)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        self.sync()
        return super().get_attr(name)

    def set_attr(self, name: str, values: Any) -> None:
        self.sync()
        super().set_attr(name, values)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        """The batched step where there is one (:mod:`.batch`), else :meth:`step_in_turn`:
        the same results."""
        if self.batch is None:
            return self.step_in_turn(actions)
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {acts.shape}")
        bad = ~np.isfinite(acts).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"action of environment {i} must be finite; got {acts[i]} (NaN or "
                             "inf); each entry must lie in [-1, 1] (larger finite values are "
                             "clipped); no environment was stepped")
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        resetting = np.zeros_like(self._autoreset_envs) if same_step else \
            self._autoreset_envs.copy()
        obs = self._observations
        rewards, terminated, truncated, added = self.batch.step(acts, ~resetting, obs)
        if added is None:  # every environment stepped by the compiled step, none ended
            self._autoreset_envs = terminated | truncated
            return obs.copy(), rewards, terminated, truncated, self.batch.plain_infos()
        if same_step:  # an episode that ended is reset in the step, Gymnasium's way
            ended, steps = terminated | truncated, added
            added = []
            for i, info in steps:
                if ended[i]:
                    added.append((i, {"final_obs": obs[i].copy(), "final_info": info}))
                    obs[i], info = self.envs[i].reset()
                added.append((i, info))
        for i in np.flatnonzero(resetting):
            obs[i], info = self.envs[i].reset()
            added.append((int(i), info))
        added.sort(key=lambda x: x[0])
        self._autoreset_envs = terminated | truncated
        out = batch_infos(added, self.num_envs) if len(added) > 2 else None
        if out is None:
            out = {}
            for i, info in added:
                out = self._add_info(out, info, i)
        return obs.copy(), rewards, terminated, truncated, out

    def step_in_turn(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray,
                                                  dict]:
        """Gymnasium's ``SyncVectorEnv.step``, the infos it adds one by one collected instead
        (its ``_add_info`` shadowed on this instance for the call) and batched once at the
        end (:func:`batch_infos`)."""
        added: list[tuple[int, dict]] = []

        def collect(vector_infos: dict, env_info: dict, env_num: int) -> dict:
            added.append((env_num, env_info))
            return vector_infos

        self._add_info = collect
        try:
            obs, rewards, terminations, truncations, _ = super().step(actions)
        finally:
            del self._add_info          # Gymnasium's own again
        out = batch_infos(added, self.num_envs) if len(added) > 2 else None
        if out is None:   # (one or two infos: Gymnasium's own way is cheaper, and the same)
            out = {}
            for i, info in added:
                out = self._add_info(out, info, i)
        return obs, rewards, terminations, truncations, out


def batch_infos(added: Sequence[tuple[int, dict]], num_envs: int) -> dict | None:
    """What Gymnasium's ``VectorEnv._add_info`` makes of ``added`` (each ``(env index,
    info)``, in the order it would add them), made key by key instead of environment by
    environment: each key's array (created as Gymnasium creates it, from the first value's
    type; ``final_obs`` an object array), a nested dict batched the same way, and its
    ``_key`` mask, keys in the order Gymnasium inserts them; values assigned one by one in
    order, so casts and overwrites are its own. None where a key holds a dict for some
    environments and not for others, which only Gymnasium's own way defines."""
    by_key: dict[str, list[tuple[int, Any]]] = {}
    for i, info in added:
        for key, value in info.items():
            by_key.setdefault(key, []).append((i, value))
    nested = {}
    for key, items in by_key.items():
        flags = {isinstance(v, dict) for _, v in items}
        if key != "final_obs" and len(flags) > 1:
            return None
        nested[key] = key != "final_obs" and flags == {True}
    out: dict[str, Any] = {}
    for key, items in by_key.items():
        if nested[key]:
            array = batch_infos(items, num_envs)
            if array is None:
                return None
        else:
            array = _new_info_array(key, items[0][1], num_envs)
            for i, value in items:
                array[i] = value
        mask = np.zeros(num_envs, dtype=np.bool_)
        for i, _ in items:
            mask[i] = True
        out[key], out[f"_{key}"] = array, mask
    return out


def _new_info_array(key: str, value: Any, num_envs: int) -> np.ndarray:
    """The array Gymnasium's ``_add_info`` creates for a key first seen with ``value``."""
    if key == "final_obs":
        return np.full(num_envs, fill_value=None, dtype=object)
    if type(value) in [int, float, bool] or issubclass(type(value), np.number):
        return np.zeros(num_envs, dtype=type(value))
    if isinstance(value, np.ndarray):
        return np.zeros((num_envs, *value.shape), dtype=value.dtype)
    return np.full(num_envs, fill_value=None, dtype=object)
