"""The settings of one training run (``aerial-recovery train``), checked before anything
is built."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from aerial_recovery_env import SCENARIOS, make_scenario

from .curriculum import curriculum_stages
from .finetune import check_fine_tuning
from .handover import HANDOVER_PHASES

VECTOR_MODES = ("subproc", "batched")


@dataclass
class TrainSettings:
    algo: str = "ppo"
    scenario: str = "hover-terminal"
    observation: str = "state"
    residual: bool = False
    timesteps: int = 1_000_000
    """Agent decisions (SB3 timesteps) in total, including those of a resumed run."""
    envs: int = 4
    vector: str = "subproc"
    """``subproc``: one process per environment (SB3's SubprocVecEnv; in this process when
    ``envs`` is 1); ``batched``: all of them in this process
    (:class:`aerial_recovery_env.vector.AerialRecoveryVectorEnv` through
    :class:`agents.vec_env.SB3VectorEnv`), or, with ``workers`` above 1, split into that many
    groups, each stepped in turn in its own process (:class:`agents.vec_env.GroupedVecEnv`)."""
    workers: int = 1
    """Processes for ``vector="batched"`` (1: this process); at most ``envs``."""
    seed: int = 0
    out: str = "runs/train"
    config: str | None = None
    resume: str | None = None
    init_from: str | None = None
    """A checkpoint (e.g. a BC/DAgger student) whose configuration, adapter, weights and
    observation normalisation a new PPO run starts from; the normalisation stays frozen."""
    critic_warmup: int = 0
    """Timesteps at the start during which only the critic learns (the actor is frozen)."""
    init_std: float | None = None
    """The actor's starting action noise (std, range +-1); None: the student's."""
    student_coef: float = 0.0
    """Weight of the pull towards the student (``train.finetune.StudentAnchor``)."""
    privileged_critic: bool = False
    """PPO: an asymmetric actor-critic whose critic also reads the environment's true state
    (:mod:`agents.asymmetric`; ``state`` observations)."""
    jump_start: float = 0.0
    """Seconds of each training episode the reference may fly before the agent takes over
    (the horizon at the start; :mod:`train.jumpstart`); 0: off."""
    jump_start_steps: int | None = None
    """Agent timesteps over which the horizon falls to zero (None: half of ``timesteps``)."""
    jump_start_phase: str | None = None
    """The reference's phase the jump-start counts from (``land``: it flies each episode
    until it commands the landing, then up to the horizon more); None: from the reset."""
    curriculum: bool = False
    curriculum_threshold: float = 0.8
    eval_freq: int = 50_000
    eval_episodes: int = 20
    checkpoint_freq: int = 200_000
    device: str = "auto"
    progress: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose one of "
                             f"{', '.join(SCENARIOS)}")
        for name, lo in (("timesteps", 1), ("envs", 1), ("eval_freq", 1), ("eval_episodes", 1),
                         ("checkpoint_freq", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or v < lo:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= {lo}, "
                                 f"got {v!r}")
        if self.envs > 64:
            raise ValueError(f"--envs must be in [1, 64], got {self.envs}")
        if self.vector not in VECTOR_MODES:
            raise ValueError(f"--vector must be one of {', '.join(VECTOR_MODES)}, got "
                             f"{self.vector!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) \
                or not 1 <= self.workers <= self.envs:
            raise ValueError(f"--workers must be an integer in [1, --envs={self.envs}], got "
                             f"{self.workers!r}")
        if self.workers > 1 and self.vector != "batched":
            raise ValueError(f"--workers {self.workers} needs --vector batched (--vector "
                             f"{self.vector} runs one process per environment already)")
        if not 0.0 < self.curriculum_threshold <= 1.0:
            raise ValueError(f"--curriculum-threshold must be in (0, 1], got "
                             f"{self.curriculum_threshold}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"--device must be auto, cpu or cuda, got {self.device!r}")
        if self.curriculum:
            curriculum_stages(self.scenario)
        check_fine_tuning(self)
        if self.privileged_critic and (self.algo != "ppo" or self.observation != "state"
                                       or self.resume):
            raise ValueError("--privileged-critic is for a new ppo run on state observations "
                             "(a resumed run keeps its checkpoint's critic)")
        if not (isinstance(self.jump_start, (int, float)) and 0.0 <= self.jump_start <= 600.0):
            raise ValueError(f"--jump-start must be seconds in [0, 600], got "
                             f"{self.jump_start!r}")
        if self.jump_start_steps is not None and not (
                isinstance(self.jump_start_steps, int) and self.jump_start_steps >= 1):
            raise ValueError(f"--jump-start-steps must be an integer >= 1, got "
                             f"{self.jump_start_steps!r}")
        if self.jump_start_phase is not None and self.jump_start_phase not in HANDOVER_PHASES:
            raise ValueError(f"--jump-start-phase must be one of {', '.join(HANDOVER_PHASES)}, "
                             f"got {self.jump_start_phase!r}")
        if (self.jump_start or self.jump_start_phase) and self.residual:
            raise ValueError("--jump-start: a residual agent already flies with the reference")
        make_scenario(self.scenario, **self.overrides)
