"""Loading Stable-Baselines3 checkpoints as policies for the evaluation harness.

A checkpoint is the ``.zip`` that ``model.save`` writes. Beside it (or in the folder above,
for ``checkpoints/``) lies ``agent.json``: the agent configuration it was trained with,
whose ``adapter`` section rebuilds the observation features and action mapping
(:mod:`agents.adapter`). Observation-normalisation statistics are read from
``<stem>.vecnormalize.pkl`` (or ``vecnormalize.pkl``) beside the archive. The algorithm is
read from the archive (PPO or SAC). A file that is not such an archive, a malformed
``agent.json``, or spaces that differ from what the environment gives raise ``ValueError``
with the reason.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from .adapter import Adapter, AdapterConfig

AGENT_FILE = "agent.json"


def _algorithm_of(path: Path) -> Any:
    """PPO or SAC, from the hyperparameters stored in the archive's ``data``."""
    import stable_baselines3 as sb3

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data").decode("utf-8", errors="replace"))
    except (zipfile.BadZipFile, KeyError, OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} is not a Stable-Baselines3 checkpoint ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} is not a Stable-Baselines3 checkpoint (no model data)")
    if "clip_range" in data and "n_epochs" in data:
        return sb3.PPO
    if "replay_buffer_class" in data and "target_entropy" in data:
        return sb3.SAC
    raise ValueError(f"{path}: unknown algorithm; supported: PPO, SAC")


def stats_path(path: Path) -> Path | None:
    """The normalisation statistics that belong to checkpoint ``path``, if any."""
    for p in (path.with_name(f"{path.stem}.vecnormalize.pkl"),
              path.with_name("vecnormalize.pkl")):
        if p.is_file():
            return p
    return None


def versions() -> dict[str, str]:
    """The library versions a training run records in its ``agent.json``."""
    import platform

    import stable_baselines3
    import torch

    return {"python": platform.python_version(),
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__, "numpy": np.__version__}


def read_agent_file(path: Path) -> dict[str, Any] | None:
    """``agent.json`` beside checkpoint ``path`` or one folder up; None if there is none."""
    for p in (path.parent / AGENT_FILE, path.parent.parent / AGENT_FILE):
        if p.is_file():
            try:
                meta = json.loads(p.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{p} is not valid JSON: {e}") from None
            if not isinstance(meta, dict) or not isinstance(meta.get("adapter"), dict):
                raise ValueError(f"{p} has no 'adapter' section")
            return meta
    return None


class SB3Policy:
    """An SB3 model with its adapter and observation normalisation, with ``predict``.

    Stateful (the adapter's filter and action repeat): one policy per environment, fed
    every observation of the episode in order, single observations only.
    """

    def __init__(self, model: Any, adapter: Adapter | None = None, obs_rms: Any = None,
                 clip_obs: float = 10.0, epsilon: float = 1e-8) -> None:
        self.model, self.adapter = model, adapter
        self.obs_rms, self.clip_obs, self.epsilon = obs_rms, clip_obs, epsilon
        self._k = 0

    def reset(self) -> None:
        self._k = 0
        if self.adapter is not None:
            self.adapter.reset()

    def watch(self, observation: Any) -> None:
        """Another policy flies this step (a handover's reference, :mod:`train.handover`):
        the adapter observes it, so its filter and history follow the flight, and the next
        :meth:`predict` decides afresh."""
        if self.adapter is not None:
            self.adapter.observe(observation)
        self._k = 0

    def normalise(self, obs: Any) -> Any:
        """The observation as the model saw it in training (the saved VecNormalize
        statistics applied; unchanged without them)."""
        if self.obs_rms is None:
            return obs
        if isinstance(obs, dict):
            rms = self.obs_rms if isinstance(self.obs_rms, dict) else {"state": self.obs_rms}
            return {k: self._norm_one(v, rms[k]) if k in rms else v for k, v in obs.items()}
        return self._norm_one(obs, self.obs_rms)

    def _norm_one(self, x: Any, rms: Any) -> Any:
        return np.clip((np.asarray(x) - rms.mean) / np.sqrt(rms.var + self.epsilon),
                       -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if self.adapter is None:
            return self.model.predict(self.normalise(observation), state=state,
                                      episode_start=episode_start, deterministic=deterministic)
        if episode_start is not None and bool(np.atleast_1d(episode_start)[0]):
            self.reset()
        ad = self.adapter
        feats = ad.observe(observation)
        decide = self._k % ad.config.action_repeat == 0
        agent_action = None
        if decide:
            agent_action, _ = self.model.predict(self.normalise(feats),
                                                 deterministic=deterministic)
        self._k += 1
        return ad.action(agent_action, decide=decide), None


try:
    from stable_baselines3.common.running_mean_std import RunningMeanStd as _RMS
except ImportError:  # pragma: no cover  (the rl extra is not installed)
    _RMS = object


class FrozenRunningMeanStd(_RMS):  # type: ignore[misc,valid-type]
    """Normalisation statistics that ignore updates (a fine-tuned student keeps the input
    scale it was cloned with); pickles like SB3's own."""

    @classmethod
    def of(cls, rms: Any) -> FrozenRunningMeanStd:
        out = cls(shape=rms.mean.shape)
        out.mean, out.var, out.count = rms.mean.copy(), rms.var.copy(), rms.count
        return out

    def update(self, arr: Any) -> None:
        return None


def _same_space(model_space: gym.Space, space: gym.Space) -> bool:
    """Equal spaces, allowing SB3's channel-first transposition of image entries."""
    if isinstance(space, gym.spaces.Dict) and isinstance(model_space, gym.spaces.Dict):
        if set(space.spaces) != set(model_space.spaces):
            return False
        return all(_same_space(model_space[k], space[k]) for k in space.spaces)
    if model_space == space:
        return True
    shape = getattr(space, "shape", None)
    if isinstance(space, gym.spaces.Box) and shape is not None and len(shape) == 3:
        h, w, c = shape
        return getattr(model_space, "shape", None) == (c, h, w)
    return False


def load_policy(path: str | Path, env: gym.Env, model: Any = None) -> SB3Policy:
    """Load checkpoint ``path`` (or wrap an in-memory ``model``) for ``env``."""
    path = Path(path)
    if model is None:
        if not path.is_file():
            raise ValueError(f"checkpoint {path} does not exist")
        algo = _algorithm_of(path)
        try:
            model = algo.load(path, device="cpu")
        except Exception as e:  # SB3 raises many kinds for a corrupt archive
            raise ValueError(f"{path}: cannot load the checkpoint ({type(e).__name__}: {e})"
                             ) from None
    meta = read_agent_file(path)
    adapter = None
    expected_obs, expected_act = env.observation_space, env.action_space
    if meta is not None:
        try:
            adapter = Adapter(AdapterConfig.from_dict(meta["adapter"]), env)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: bad agent.json adapter section ({e})") from None
        expected_obs, expected_act = adapter.observation_space, adapter.action_space
    if not _same_space(model.observation_space, expected_obs):
        raise ValueError(f"{path}: the checkpoint's observation space {model.observation_space} "
                         f"does not match the environment's {expected_obs}")
    if model.action_space != expected_act:
        raise ValueError(f"{path}: the checkpoint's action space {model.action_space} does not "
                         f"match the environment's {expected_act}")
    obs_rms, clip = None, 10.0
    stats = stats_path(path)
    if stats is not None:
        try:
            with open(stats, "rb") as f:
                vn = pickle.load(f)
            obs_rms, clip = vn.obs_rms, vn.clip_obs
        except Exception as e:  # a truncated or foreign pickle
            raise ValueError(f"{stats}: cannot read the normalisation statistics "
                             f"({type(e).__name__}: {e})") from None
    return SB3Policy(model, adapter, obs_rms, clip)
