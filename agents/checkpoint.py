"""Loading Stable-Baselines3 checkpoints as policies for the evaluation harness.

A checkpoint is the ``.zip`` that ``model.save`` writes; if a ``vecnormalize.pkl`` lies beside
it (observation-normalisation statistics), observations are normalised with it before
``predict``. The algorithm is read from the archive (PPO or SAC). A file that is not such an
archive, or whose spaces differ from the environment's, raises ``ValueError`` with the reason.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

ALGORITHMS = ("PPO", "SAC")


def _algorithm_of(path: Path) -> Any:
    import stable_baselines3 as sb3

    try:
        with zipfile.ZipFile(path) as z:
            data = z.read("data").decode("utf-8", errors="replace")
    except (zipfile.BadZipFile, KeyError, OSError) as e:
        raise ValueError(f"{path} is not a Stable-Baselines3 checkpoint ({e})") from None
    for name in ALGORITHMS:
        if f"stable_baselines3.{name.lower()}" in data:
            return getattr(sb3, name)
    raise ValueError(f"{path}: unknown algorithm; supported: {', '.join(ALGORITHMS)}")


class SB3Policy:
    """An SB3 model plus optional observation normalisation, with ``predict``."""

    def __init__(self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8) -> None:
        self.model, self.obs_rms, self.clip_obs, self.epsilon = model, obs_rms, clip_obs, epsilon

    def reset(self) -> None:
        pass

    def _normalise(self, obs: Any) -> Any:
        if self.obs_rms is None:
            return obs
        if isinstance(obs, dict):
            return {k: self._norm_one(v, self.obs_rms[k]) if k in self.obs_rms else v
                    for k, v in obs.items()}
        return self._norm_one(obs, self.obs_rms)

    def _norm_one(self, x: Any, rms: Any) -> Any:
        return np.clip((np.asarray(x) - rms.mean) / np.sqrt(rms.var + self.epsilon),
                       -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self.model.predict(self._normalise(observation), state=state,
                                  episode_start=episode_start, deterministic=deterministic)


def load_policy(path: str | Path, env: Any) -> SB3Policy:
    """Load ``path`` and check its spaces against ``env``'s."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist")
    algo = _algorithm_of(path)
    try:
        model = algo.load(path, device="cpu")
    except Exception as e:  # SB3 raises many kinds for a corrupt archive
        raise ValueError(f"{path}: cannot load the checkpoint ({type(e).__name__}: {e})") from None
    if model.observation_space != env.observation_space:
        raise ValueError(f"{path}: the checkpoint's observation space {model.observation_space} "
                         f"does not match the environment's {env.observation_space}")
    if model.action_space != env.action_space:
        raise ValueError(f"{path}: the checkpoint's action space {model.action_space} does not "
                         f"match the environment's {env.action_space}")
    obs_rms, clip = None, 10.0
    stats = path.with_name("vecnormalize.pkl")
    if stats.is_file():
        with open(stats, "rb") as f:
            vn = pickle.load(f)
        obs_rms, clip = vn.obs_rms, vn.clip_obs
    return SB3Policy(model, obs_rms, clip)
