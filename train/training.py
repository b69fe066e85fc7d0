"""Training SB3 agents on ``AerialRecovery-v0``: vectorised envs, evaluation, checkpoints,
resume, curriculum.

Output folder (``--out DIR``)::

    agent.json                      the configuration, adapter, settings and training record
    best_model.zip (+ .vecnormalize.pkl)   best periodic evaluation so far
    final_model.zip (+ .vecnormalize.pkl)  at the end of training
    checkpoints/model_<steps>.zip (+ .vecnormalize.pkl, SAC: _replay.pkl)
    evaluations.csv                 the learning curve (one row per periodic evaluation)
    tb/                             TensorBoard logs

Periodic evaluations run ``eval_episodes`` episodes on the seeds ``EVAL_SEED ..`` (never the
seeds the README's tables use) of the current curriculum stage, with the training
overrides, deterministic actions and the current normalisation statistics. The best model
is the one of the latest stage with the highest success rate (ties: higher mean reward).

**Curriculum** (``curriculum=True``): the start moves from ``<base>-terminal`` (at the safe
height over the platform) through a wider terminal start to the full mission ``<base>`` as
the success rate of the last ``CURRICULUM_WINDOW`` training episodes reaches
``curriculum_threshold``.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import aerial_recovery_env  # noqa: F401  (registers the environment)
from agents.adapter import Adapter, AdapterConfig
from agents.checkpoint import AGENT_FILE, SB3Policy, read_agent_file, stats_path, versions
from agents.factory import (
    adapter_config,
    algo_class,
    default_config_path,
    load_config,
    make_model,
    pick_device,
)

from .curriculum import CURRICULUM_WINDOW, CurriculumEnv, curriculum_advance, curriculum_stages
from .evaluate import run_episode
from .finetune import (
    actor_parameters,
    init_meta,
    load_student_statistics,
    start_from_student,
)
from .jumpstart import horizon_at
from .train_settings import TrainSettings

__all__ = ["CURRICULUM_WINDOW", "EVAL_SEED", "TrainSettings", "curriculum_advance",
           "curriculum_stages", "train"]

EVAL_SEED = 1_000_000
"""First seed of the periodic evaluations during training."""


def _env_factory(stages: list, observation: str, overrides: dict, adapter: AdapterConfig,
                 stage: int) -> Any:
    def make() -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        return Monitor(CurriculumEnv(stages, observation, overrides, adapter, stage),
                       info_keywords=("is_success", "outcome"))
    return make


def _batched(fns: list) -> Any:
    """The environments of ``fns`` stepped in turn in this process, as an SB3 ``VecEnv``."""
    from aerial_recovery_env.vector import AerialRecoveryVectorEnv
    from agents.vec_env import SB3VectorEnv

    return SB3VectorEnv(AerialRecoveryVectorEnv(env_fns=fns, autoreset_mode="SameStep"))


def _stage_of(meta: dict[str, Any] | None) -> int:
    return int((meta or {}).get("record", {}).get("stage", 0))


class _Trainer:
    def __init__(self, s: TrainSettings) -> None:
        from stable_baselines3.common.vec_env import (
            DummyVecEnv,
            SubprocVecEnv,
            VecNormalize,
            VecTransposeImage,
        )

        self.s = s
        self.out = Path(s.out)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "checkpoints").mkdir(exist_ok=True)
        resume_meta = None
        if s.resume:
            rp = Path(s.resume)
            if not rp.is_file():
                raise ValueError(f"--resume: checkpoint {rp} does not exist")
            resume_meta = read_agent_file(rp)
            if resume_meta is None:
                raise ValueError(f"--resume: no {AGENT_FILE} beside {rp} or one folder up")
            self.cfg = resume_meta["config"]
            self.adapter = AdapterConfig.from_dict(resume_meta["adapter"])
            for key in ("algo", "observation", "residual"):
                if resume_meta["settings"][key] != getattr(s, key):
                    raise ValueError(f"--resume: the checkpoint was trained with {key}="
                                     f"{resume_meta['settings'][key]!r}, not {getattr(s, key)!r}")
        elif s.init_from:
            start = init_meta(s.init_from, s.observation)
            self.cfg = start["config"]
            self.adapter = AdapterConfig.from_dict(start["adapter"])
        else:
            path = s.config or default_config_path(s.algo, s.observation)
            self.cfg = load_config(path)
            if self.cfg["algo"] != s.algo or self.cfg["observation"] != s.observation:
                raise ValueError(f"config {path} is for {self.cfg['algo']}/"
                                 f"{self.cfg['observation']}, not {s.algo}/{s.observation}")
            self.adapter = adapter_config(self.cfg, s.residual)
        if s.privileged_critic:
            self.adapter = replace(self.adapter, privileged_critic=True)
            self.cfg = {**self.cfg, "adapter": self.adapter.to_dict()}
        self.overrides = {**self.cfg.get("train_overrides", {}), **s.overrides}
        self.stages = (curriculum_stages(s.scenario) if s.curriculum
                       else [(s.scenario, {})])
        self.stage = min(_stage_of(resume_meta), len(self.stages) - 1) if s.curriculum else 0
        fns = [_env_factory(self.stages, s.observation, self.overrides, self.adapter,
                            self.stage) for _ in range(s.envs)]
        if s.vector == "batched" and s.workers > 1:
            from agents.vec_env import GroupedVecEnv

            bounds = np.linspace(0, s.envs, s.workers + 1).round().astype(int)
            venv = GroupedVecEnv([functools.partial(_batched, fns[a:b])
                                  for a, b in zip(bounds[:-1], bounds[1:])])
        elif s.vector == "batched":
            venv = _batched(fns)
        else:
            venv = SubprocVecEnv(fns) if s.envs > 1 else DummyVecEnv(fns)
        venv.seed(s.seed)
        if s.observation == "vision":
            # channel-first images below the normaliser: SB3 would otherwise transpose above
            # it, and SAC's replay buffer reads the untransposed originals from VecNormalize
            venv = VecTransposeImage(venv)
        norm = self.cfg.get("normalize", {})
        keys = ["state"] if s.observation == "vision" else None
        if s.resume and stats_path(Path(s.resume)) is not None:
            self.venv = VecNormalize.load(str(stats_path(Path(s.resume))), venv)
            self.venv.training = True
        elif s.init_from and stats_path(Path(s.init_from)) is not None:
            self.venv = load_student_statistics(stats_path(Path(s.init_from)), venv,
                                                self.adapter)
        else:
            self.venv = VecNormalize(venv, norm_obs=bool(norm.get("observation", True)),
                                     norm_reward=bool(norm.get("reward", True)),
                                     clip_obs=float(norm.get("clip", 10.0)),
                                     gamma=float(self.cfg["hyperparameters"].get("gamma", 0.99)),
                                     norm_obs_keys=keys)
        tb = str(self.out / "tb")
        if s.resume:
            self.model = algo_class(s.algo).load(s.resume, env=self.venv,
                                                 device=pick_device(self.cfg, s.device),
                                                 tensorboard_log=tb)
            replay = Path(s.resume).with_name(Path(s.resume).stem + "_replay.pkl")
            if s.algo == "sac" and replay.is_file():
                self.model.load_replay_buffer(str(replay))
        else:
            self.model = make_model(self.cfg, self.venv, s.seed, s.device, tb)
        self.anchor = start_from_student(self.model, s, self.cfg) if s.init_from else None
        self.record: dict[str, Any] = dict((resume_meta or {}).get("record", {}))
        self.record.setdefault("wall_time_s", 0.0)
        self.record.setdefault("stage_changes", [])
        self.record["stage"] = self.stage
        self.best = (-1, -1.0, -math.inf)
        if resume_meta and "best" in self.record:
            b = self.record["best"]
            self.best = (b["stage"], b["success_rate"], b["mean_reward"])
        self._eval_env: gym.Env | None = None
        self._eval_stage = -1
        self._t0 = time.perf_counter()
        self._wall0 = float(self.record["wall_time_s"])
        self.successes: list[bool] = []
        self._horizon: float | None = None
        """The jump-start horizon last sent to the environments (None: none sent yet)."""

    # ---------------------------------------------------------------------------------
    def meta(self) -> dict[str, Any]:
        self.record["wall_time_s"] = self._wall0 + time.perf_counter() - self._t0
        self.record["timesteps"] = int(self.model.num_timesteps)
        self.record["stage"] = self.stage
        return {"config": self.cfg, "adapter": self.adapter.to_dict(),
                "settings": asdict(self.s), "command": sys.argv,
                "record": self.record, "versions": versions()}

    def save(self, path: Path, replay: bool = False) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.model.save(str(path))
        self.venv.save(str(path.with_name(f"{path.stem}.vecnormalize.pkl")))
        if replay and self.s.algo == "sac":
            self.model.save_replay_buffer(str(path.with_name(f"{path.stem}_replay.pkl")))
        (self.out / AGENT_FILE).write_text(json.dumps(self.meta(), indent=2))

    def evaluate(self) -> dict[str, Any]:
        s = self.s
        name, extra = self.stages[self.stage]
        if self._eval_stage != self.stage:
            if self._eval_env is not None:
                self._eval_env.close()
            self._eval_env = gym.make("AerialRecovery-v0", scenario=name,
                                      observation=s.observation, **{**extra, **self.overrides})
            self._eval_stage = self.stage
        policy = SB3Policy(self.model, Adapter(self.adapter, self._eval_env),
                           self.venv.obs_rms, self.venv.clip_obs)
        res = [run_episode(self._eval_env, policy, EVAL_SEED + k)
               for k in range(s.eval_episodes)]
        ok = [r for r in res if r.success]

        def med(xs: list[float]) -> float:
            return float(np.median(xs)) if xs else math.nan

        return {"timesteps": int(self.model.num_timesteps),
                "wall_time_s": self._wall0 + time.perf_counter() - self._t0,
                "stage": self.stage, "scenario": name,
                "success_rate": len(ok) / len(res),
                "mean_reward": float(np.mean([r.reward for r in res])),
                "landing_error_m": med([r.landing_error_m for r in ok]),
                "touchdown_speed_mps": med([r.touchdown_speed_mps for r in ok]),
                "outcomes": ";".join(sorted({r.outcome for r in res}))}

    def close(self) -> None:
        """Close the training and evaluation environments."""
        self.venv.close()
        if self._eval_env is not None:
            self._eval_env.close()

    def on_eval(self) -> dict[str, Any]:
        row = self.evaluate()
        path = self.out / "evaluations.csv"
        new = not path.is_file()
        with open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)
        logger = self.model.logger
        for k in ("success_rate", "mean_reward", "landing_error_m", "touchdown_speed_mps"):
            if not math.isnan(row[k]):
                logger.record(f"eval/{k}", row[k])
        logger.record("curriculum/stage", self.stage)
        key = (row["stage"], row["success_rate"], row["mean_reward"])
        if key > self.best:
            self.best = key
            self.record["best"] = {"stage": row["stage"], "success_rate": row["success_rate"],
                                   "mean_reward": row["mean_reward"],
                                   "timesteps": row["timesteps"]}
            self.save(self.out / "best_model.zip")
        return row

    def update_jump_start(self) -> None:
        """Send the environments the jump-start horizon of now (when it has moved)."""
        s = self.s
        steps = s.jump_start_steps or max(1, s.timesteps // 2)
        h = horizon_at(s.jump_start, steps, int(self.model.num_timesteps))
        first = s.jump_start_phase is not None and self._horizon is None
        last = 0.0 if self._horizon is None else self._horizon
        if first or (h != last and (abs(h - last) >= 0.1 or h == 0.0)):
            self.venv.env_method("set_jump_start", h, s.jump_start_phase)
            self._horizon = h
            self.record["jump_start_horizon_s"] = h

    def on_episodes(self, infos: list[dict], dones: np.ndarray) -> None:
        for done, info in zip(dones, infos):
            if done and "is_success" in info and info.get("stage", self.stage) == self.stage:
                self.successes.append(bool(info["is_success"]))
        if not self.s.curriculum or self.stage >= len(self.stages) - 1:
            return
        if curriculum_advance(self.successes, CURRICULUM_WINDOW, self.s.curriculum_threshold):
            self.stage += 1
            self.successes = []
            self.venv.env_method("set_stage", self.stage)
            self.record["stage_changes"].append({"timesteps": int(self.model.num_timesteps),
                                                 "stage": self.stage})


def _callback(tr: _Trainer, bar: Any) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    s = tr.s

    class _CB(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            n = tr.model.num_timesteps
            self.next_eval = (n // s.eval_freq + 1) * s.eval_freq
            self.next_ckpt = (n // s.checkpoint_freq + 1) * s.checkpoint_freq
            self.last = n

        def _on_rollout_start(self) -> None:
            if tr.anchor is not None:  # after each update, on the rollout it learnt from
                tr.anchor.pull(self.model.policy)
            tr.update_jump_start()

        def _on_rollout_end(self) -> None:
            if tr.anchor is not None:
                tr.anchor.remember(self.model.rollout_buffer)
            # the critic warm-up: the update that follows moves the actor only after it
            frozen = self.model.num_timesteps <= s.critic_warmup
            for p in actor_parameters(self.model.policy):
                p.requires_grad_(not frozen)

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            if bar is not None:  # SB3 finishes its last rollout past the total: stop at it
                bar.update(max(0, min(n, bar.total) - max(self.last, bar.n)))
            self.last = n
            tr.on_episodes(self.locals.get("infos", []), self.locals.get("dones", []))
            if n >= self.next_eval:
                self.next_eval += s.eval_freq
                row = tr.on_eval()
                if bar is not None:
                    bar.set_postfix(stage=row["stage"], success=f"{row['success_rate']:.2f}")
            if n >= self.next_ckpt:
                self.next_ckpt += s.checkpoint_freq
                tr.save(tr.out / "checkpoints" / f"model_{n}.zip", replay=True)
            return True

    return _CB()


def train(settings: TrainSettings) -> dict[str, Any]:
    """Train (or resume) an agent; returns the training record (also in ``agent.json``)."""
    settings.check()
    tr = _Trainer(settings)
    remaining = settings.timesteps - int(tr.model.num_timesteps)
    bar = None
    if settings.progress:
        from tqdm import tqdm

        bar = tqdm(total=settings.timesteps, initial=int(tr.model.num_timesteps),
                   desc=f"train {settings.algo} {settings.scenario}", unit="step",
                   file=sys.stderr, smoothing=0.05)
    try:
        if remaining > 0:
            tr.model.learn(total_timesteps=remaining, callback=_callback(tr, bar),
                           reset_num_timesteps=not settings.resume, tb_log_name="run")
        row = tr.on_eval()
        tr.save(tr.out / "final_model.zip", replay=True)
    finally:
        if bar is not None:
            bar.close()
        tr.close()
    tr.record["final_evaluation"] = row
    (tr.out / AGENT_FILE).write_text(json.dumps(tr.meta(), indent=2))
    from .plots import plot_learning_curve

    plot_learning_curve(tr.out / "evaluations.csv", tr.out / "learning_curve.png",
                        f"{settings.algo} {settings.observation} on {settings.scenario}"
                        f"{' (residual)' if settings.residual else ''}")
    return tr.record
