"""Fine-tuning a cloned student with PPO (``aerial-recovery train --algo ppo --init-from``).

The run takes the student's configuration, adapter, weights and observation statistics; the
statistics stay frozen (the inputs keep the scale the student was cloned with), and for the
first ``critic_warmup`` timesteps only the critic learns, so that the first policy updates
use advantages from a value function fitted to the student's own returns rather than a
random one.

Two further options (``--init-std``, ``--student-coef``): the actor's starting action noise,
and a pull towards the student (:class:`StudentAnchor`) that keeps PPO from undoing the
cloning while its critic is still poor.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np

from agents.checkpoint import AGENT_FILE, FrozenRunningMeanStd, read_agent_file
from agents.imitation import actor_parameters

__all__ = ["StudentAnchor", "actor_parameters", "check_fine_tuning", "frozen_statistics",
           "init_meta", "load_student_statistics", "set_action_noise", "start_from_student"]


def check_fine_tuning(s: Any) -> None:
    """The fine-tuning settings of a ``TrainSettings``: a clear error for a bad one."""
    if s.init_from is None:
        if s.init_std is not None or s.student_coef:
            raise ValueError("--init-std and --student-coef need --init-from")
    elif s.resume or s.algo != "ppo" or s.residual:
        raise ValueError("--init-from starts a new ppo run from a stand-alone student: "
                         "not with --resume, --residual or another --algo")
    if not isinstance(s.critic_warmup, int) or s.critic_warmup < 0:
        raise ValueError(f"--critic-warmup must be an integer >= 0, got {s.critic_warmup!r}")
    if s.init_std is not None and not (isinstance(s.init_std, (int, float))
                                       and 0.0 < s.init_std <= 1.0):
        raise ValueError(f"--init-std must be in (0, 1], got {s.init_std!r}")
    if not (isinstance(s.student_coef, (int, float)) and 0.0 <= s.student_coef <= 1e3):
        raise ValueError(f"--student-coef must be in [0, 1000], got {s.student_coef!r}")


def init_meta(path: str, observation: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--init-from: checkpoint {p} does not exist")
    meta = read_agent_file(p)
    if meta is None or "config" not in meta:
        raise ValueError(f"--init-from: no {AGENT_FILE} with a config beside {p} or one "
                         f"folder up")
    if meta["config"].get("observation") != observation:
        raise ValueError(f"--init-from: the checkpoint reads {meta['config'].get('observation')}"
                         f" observations, not {observation}")
    return meta


def frozen_statistics(rms: Any) -> Any:
    """Observation statistics that no longer update (the student's inputs keep the scale it
    was cloned with); a dict of them for ``vision``."""
    if isinstance(rms, dict):
        return {k: FrozenRunningMeanStd.of(v) for k, v in rms.items()}
    return FrozenRunningMeanStd.of(rms)


def load_student_statistics(path: Path, venv: Any, adapter: Any) -> Any:
    """The student's ``VecNormalize`` (saved at ``path``) around ``venv``, its observation
    statistics frozen. With a privileged critic (``adapter.privileged_critic``) the
    observation has more columns than the student read: the student's statistics cover its
    own, and the privileged ones, already scaled by their layout, pass unchanged (mean 0,
    variance 1)."""
    import pickle

    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    if not adapter.privileged_critic:
        out = VecNormalize.load(str(path), venv)
    else:
        with open(path, "rb") as f:
            student = pickle.load(f)
        rms = student.obs_rms
        if isinstance(rms, dict) or rms.mean.shape != (adapter.actor_size,):
            raise ValueError(f"--init-from: the student's statistics ({path}) do not fit "
                             f"its adapter's {adapter.actor_size} features")
        out = VecNormalize(venv, norm_obs=student.norm_obs, norm_reward=student.norm_reward,
                           clip_obs=student.clip_obs, clip_reward=student.clip_reward,
                           gamma=student.gamma, epsilon=student.epsilon)
        extra = adapter.feature_size - adapter.actor_size
        wide = RunningMeanStd(shape=(adapter.feature_size,))
        wide.mean = np.concatenate([rms.mean, np.zeros(extra)])
        wide.var = np.concatenate([rms.var, np.ones(extra)])
        wide.count = rms.count
        out.obs_rms, out.ret_rms = wide, student.ret_rms
    out.training = True
    out.obs_rms = frozen_statistics(out.obs_rms)
    return out


def start_from_student(model: Any, s: Any, cfg: dict[str, Any]) -> StudentAnchor | None:
    """Load the student's weights into the new PPO ``model`` (``s``: the run's
    ``TrainSettings``), set its action noise; the pull towards it, if asked for."""
    from agents.factory import algo_class

    init = algo_class("ppo").load(s.init_from, device="cpu")
    weights = init.policy.state_dict()
    if s.privileged_critic:
        from agents.asymmetric import widen_student_state

        weights = widen_student_state(weights, model.policy.state_dict())
    model.policy.load_state_dict(weights)
    if s.init_std is not None:
        set_action_noise(model.policy, s.init_std)
    if s.student_coef <= 0:
        return None
    hp = cfg["hyperparameters"]
    return StudentAnchor(model.policy, s.student_coef, int(hp.get("batch_size", 64)),
                         float(hp.get("max_grad_norm", 0.5)), s.seed)


def set_action_noise(policy: Any, std: float) -> None:
    """Start the actor's Gaussian at ``std`` (in the agent's action units, the range being
    +-1) on every axis, instead of the student's."""
    import torch

    with torch.no_grad():
        policy.log_std.fill_(math.log(std))


class StudentAnchor:
    """A pull of the actor towards the student it started from (kickstarting, Schmitt et
    al. 2018, with the teacher the frozen student): after each PPO update, one pass over that
    update's rollout in minibatches, minimising ``coef`` times the mean squared distance
    between the actor's mean action and the student's on the observations the actor met.
    For Gaussians of equal spread it is the KL divergence up to a factor, so PPO may move
    the actor where its advantages are, but pays for every departure from the student.

    SB3 empties its rollout buffer before the next rollout starts, so :meth:`remember` keeps
    the rollout's observations when it ends, and :meth:`pull` uses them after the update."""

    def __init__(self, policy: Any, coef: float, batch_size: int,
                 max_grad_norm: float = 0.5, seed: int = 0) -> None:
        self.teacher = copy.deepcopy(policy)
        self.teacher.set_training_mode(False)
        for p in self.teacher.parameters():
            p.requires_grad_(False)
        self.coef, self.batch_size, self.max_grad_norm = coef, batch_size, max_grad_norm
        self.rng = np.random.default_rng(seed)
        self.observations: Any = None
        self.losses: list[float] = []

    def remember(self, buffer: Any) -> None:
        """Keep the observations of the rollout that has just ended, flattened over time and
        environments."""
        def flat(x: np.ndarray) -> np.ndarray:
            return x.reshape((-1,) + x.shape[2:]).copy()

        obs = buffer.observations
        self.observations = ({k: flat(v) for k, v in obs.items()} if isinstance(obs, dict)
                             else flat(obs))

    def pull(self, policy: Any) -> None:
        """One pass over the remembered observations (after the update that used them)."""
        import torch

        obs, self.observations = self.observations, None
        if obs is None or not any(p.requires_grad for p in actor_parameters(policy)):
            return
        n = len(next(iter(obs.values()))) if isinstance(obs, dict) else len(obs)
        order = self.rng.permutation(n)
        policy.set_training_mode(True)
        total, batches = 0.0, 0
        for start in range(0, n, self.batch_size):
            idx = order[start:start + self.batch_size]
            batch = ({k: torch.as_tensor(v[idx], device=policy.device) for k, v in obs.items()}
                     if isinstance(obs, dict) else torch.as_tensor(obs[idx], device=policy.device))
            mean = policy.get_distribution(batch).distribution.mean
            with torch.no_grad():
                target = self.teacher.get_distribution(batch).distribution.mean
            loss = self.coef * ((mean - target) ** 2).mean()
            policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), self.max_grad_norm)
            policy.optimizer.step()
            total, batches = total + loss.item(), batches + 1
        self.losses.append(total / max(batches, 1))
