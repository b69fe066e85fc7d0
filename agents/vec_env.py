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
from gymnasium.vector.utils import concatenate, create_empty_array
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


class _SeedsNextReset(VecEnv):
    """``seed(s)`` seeds the next reset: environment i (of the whole) gets ``s + i``."""

    _seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]


class SB3VectorEnv(_SeedsNextReset):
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
        # Gymnasium's own vector environment of environments in this process: stepped here
        # environment by environment as SB3's DummyVecEnv steps them, which gives the same
        # results without batching each step's infos only to split them again; except where
        # it has a batched step (aerial_recovery_env.batch), which is faster than either
        in_process = (isinstance(venv, gym.vector.SyncVectorEnv)
                      and getattr(venv, "batch", None) is None)
        self._envs = list(venv.envs) if in_process else None

    def reset(self) -> Any:
        obs, info = self.venv.reset(seed=self._seed)
        self._seed = None
        self.reset_infos = self._split(info)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        if self._envs is not None:
            return self._step_each(self._envs)
        obs, reward, term, trunc, info = self.venv.step(self._actions)
        infos = self._split(info.get("final_info", {}), like=info)
        final = info.get("final_obs")
        done = np.logical_or(term, trunc)
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = final[i]
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, np.asarray(reward, dtype=np.float32), done, infos

    def _step_each(self, envs: list[gym.Env]) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        assert self._actions is not None
        observations, infos = [], []
        reward = np.empty(self.num_envs, dtype=np.float32)
        done = np.empty(self.num_envs, dtype=bool)
        for i, (env, action) in enumerate(zip(envs, self._actions)):
            obs, r, term, trunc, info = env.step(action)
            reward[i], done[i] = r, term or trunc
            if done[i]:
                info = {**info, "terminal_observation": obs,
                        "TimeLimit.truncated": bool(trunc and not term)}
                obs, self.reset_infos[i] = env.reset()
            observations.append(obs)
            infos.append(info)
        space = self.observation_space
        return (concatenate(space, observations, create_empty_array(space, self.num_envs)),
                reward, done, infos)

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
        # through the wrappers (a Monitor around each), as SB3's DummyVecEnv reads them
        return [self.venv.envs[i].get_wrapper_attr(attr_name)
                for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.venv.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        return [self.venv.envs[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        from stable_baselines3.common import env_util

        return [env_util.is_wrapped(self.venv.envs[i], wrapper_class)
                for i in self._get_indices(indices)]


def _group_worker(remote: Any, parent: Any, make_group: Any) -> None:
    """One worker process: builds its group's in-process ``VecEnv`` and serves commands."""
    parent.close()
    venv = None
    try:
        venv = make_group.var()
        remote.send(("ok", None))
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                venv.step_async(data)
                out: Any = venv.step_wait()
            elif cmd == "reset":
                if data is not None:
                    venv.seed(data)
                out = (venv.reset(), venv.reset_infos)
            elif cmd == "attr":
                out = getattr(venv, data)
            elif cmd == "call":
                name, args, kwargs = data
                out = getattr(venv, name)(*args, **kwargs)
            elif cmd == "close":
                venv, closing = None, venv
                closing.close()
                remote.send(("ok", None))
                return
            else:  # pragma: no cover - the main side sends only the above
                raise RuntimeError(f"unknown command {cmd!r}")
            remote.send(("ok", out))
    except (EOFError, KeyboardInterrupt):  # the main process went away
        pass
    except Exception as exc:  # noqa: BLE001 - sent to the main process, which raises it
        import traceback

        remote.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    finally:
        if venv is not None:
            try:
                venv.close()
            except Exception:  # noqa: BLE001 - closing after an error
                pass


def _concat(parts: list[Any]) -> Any:
    """One batch from the groups' batches (arrays, or dicts of arrays for ``vision``)."""
    if isinstance(parts[0], dict):
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return np.concatenate(parts)


class GroupedVecEnv(_SeedsNextReset):
    """SB3 ``VecEnv`` over groups of environments, each group stepped in turn in its own
    worker process (``make_groups``: one function per group, each returning that group's
    in-process ``VecEnv``, e.g. :class:`SB3VectorEnv` over the vector entry point). One
    message per group per step crosses a process boundary, against one per environment in
    SB3's ``SubprocVecEnv``; with as many groups as cores the groups step in parallel.

    ``seed(s)``: environment i of the whole (group by group, in order) gets ``s + i``, as in
    one in-process vector environment, so the episodes are those of N single environments.
    """

    def __init__(self, make_groups: list[Any], start_method: str | None = None) -> None:
        import multiprocessing as mp

        from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper

        if not make_groups:
            raise ValueError("GroupedVecEnv needs at least one group")
        if start_method is None:
            start_method = ("forkserver" if "forkserver" in mp.get_all_start_methods()
                            else "spawn")
        ctx = mp.get_context(start_method)
        self.remotes, self.processes = [], []
        for make_group in make_groups:
            remote, work = ctx.Pipe()
            proc = ctx.Process(target=_group_worker,
                               args=(work, remote, CloudpickleWrapper(make_group)), daemon=True)
            proc.start()
            work.close()
            self.remotes.append(remote)
            self.processes.append(proc)
        self.closed = False
        for remote in self.remotes:
            self._answer(remote)
        sizes = [int(self._call(r, "attr", "num_envs")) for r in self.remotes]
        spaces = self._call(self.remotes[0], "attr", "observation_space")
        action_space = self._call(self.remotes[0], "attr", "action_space")
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        super().__init__(int(sum(sizes)), spaces, action_space)

    def _answer(self, remote: Any) -> Any:
        try:
            status, out = remote.recv()
        except EOFError:
            self.close()
            raise RuntimeError("a GroupedVecEnv worker process died (see its output above)"
                               ) from None
        if status == "error":
            self.close()
            raise RuntimeError(f"a GroupedVecEnv worker failed: {out}")
        return out

    def _call(self, remote: Any, cmd: str, data: Any) -> Any:
        remote.send((cmd, data))
        return self._answer(remote)

    def _groups(self, indices: Any) -> list[tuple[int, list[int]]]:
        """``(group, local indices)`` of the environments ``indices`` selects."""
        out: dict[int, list[int]] = {}
        for i in self._get_indices(indices):
            g = int(np.searchsorted(self.starts, i, side="right") - 1)
            out.setdefault(g, []).append(i - int(self.starts[g]))
        return sorted(out.items())

    def reset(self) -> Any:
        for g, remote in enumerate(self.remotes):
            remote.send(("reset", None if self._seed is None
                         else self._seed + int(self.starts[g])))
        results = [self._answer(r) for r in self.remotes]
        self._seed = None
        self.reset_infos = [info for _, infos in results for info in infos]
        return _concat([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        for g, remote in enumerate(self.remotes):
            remote.send(("step", actions[self.starts[g]:self.starts[g + 1]]))

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        results = [self._answer(r) for r in self.remotes]
        obs = _concat([res[0] for res in results])
        rew = np.concatenate([res[1] for res in results])
        done = np.concatenate([res[2] for res in results])
        infos = [info for res in results for info in res[3]]
        return obs, rew, done, infos

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for remote in self.remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass
        for proc in self.processes:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()

    def _routed(self, name: str, args: tuple, kwargs: dict, indices: Any) -> list[Any]:
        out: list[Any] = []
        for g, local in self._groups(indices):
            res = self._call(self.remotes[g], "call", (name, args, {**kwargs, "indices": local}))
            out += res if res is not None else []
        return out

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return self._routed("get_attr", (attr_name,), {}, indices)

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        self._routed("set_attr", (attr_name, value), {}, indices)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        return self._routed("env_method", (method_name, *method_args), method_kwargs, indices)

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return self._routed("env_is_wrapped", (wrapper_class,), {}, indices)
