"""The training curriculum: from the terminal start over the platform to the full mission.

The start moves from ``<base>-terminal`` (at the safe height over the platform) through a
wider terminal start to the full mission ``<base>`` as the success rate of the last
``CURRICULUM_WINDOW`` training episodes reaches the threshold.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from aerial_recovery_env import SCENARIOS
from agents.adapter import AdapterConfig, AgentEnv

from .jumpstart import JumpStart, draw_handover

CURRICULUM_WINDOW = 100
"""Training episodes over which a stage's success rate is taken."""


def curriculum_stages(scenario: str) -> list[tuple[str, dict[str, Any]]]:
    """(scenario, overrides) of each stage, from the terminal start to the full mission."""
    base = scenario.removesuffix("-terminal")
    if f"{base}-terminal" not in SCENARIOS or base not in SCENARIOS:
        raise ValueError(f"the curriculum needs a scenario with a -terminal variant; "
                         f"{scenario!r} has none (choose hover or circling)")
    return [(f"{base}-terminal", {}),
            (f"{base}-terminal", {"start_jitter": 2.0, "child_start": (0.0, 0.0, 2.0),
                                  "time_limit": 45.0, "max_separation": 40.0}),
            (base, {})]


def curriculum_advance(successes: list[bool], window: int, threshold: float) -> bool:
    """Advance when the last ``window`` training episodes of the stage succeed at least at
    ``threshold``."""
    recent = successes[-window:]
    return len(recent) == window and float(np.mean(recent)) >= threshold


class CurriculumEnv(gym.Env):
    """An :class:`AgentEnv` whose scenario is the current curriculum stage, and whose
    episodes the reference may start (:mod:`train.jumpstart`, :meth:`set_jump_start`)."""

    def __init__(self, stages: list[tuple[str, dict[str, Any]]], observation: str,
                 overrides: dict[str, Any], adapter: AdapterConfig, stage: int = 0) -> None:
        self.stages, self.observation, self.overrides = stages, observation, overrides
        self.adapter_config = adapter
        self.stage = -1
        self.inner: AgentEnv | None = None
        self.jump = JumpStart()
        self.set_stage(stage)
        self.observation_space = self.inner.observation_space
        self.action_space = self.inner.action_space

    def set_stage(self, stage: int) -> None:
        stage = min(max(stage, 0), len(self.stages) - 1)
        if stage == self.stage:
            return
        if self.inner is not None:
            self.inner.close()
        name, extra = self.stages[stage]
        raw = gym.make("AerialRecovery-v0", scenario=name, observation=self.observation,
                       **{**extra, **self.overrides})
        self.inner = AgentEnv(raw, self.adapter_config)
        self.stage = stage

    def set_jump_start(self, horizon: float, phase: str | None = None) -> None:
        """Let the reference fly up to ``horizon`` seconds of each episode from now on
        (with ``phase``: until it enters that phase, then up to ``horizon`` seconds more)."""
        self.jump.horizon, self.jump.phase = float(horizon), phase

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        obs, info = self.inner.reset(seed=seed, options=options)
        handover = draw_handover(self.np_random, self.jump.horizon)
        if handover > 0.0 or self.jump.phase is not None:
            feats, ended = self.jump.fly(self.inner, self.inner.raw_obs, handover)
            if ended:  # over before the handover: the next episode, flown by the agent
                handover = 0.0
                obs, info = self.inner.reset(seed=int(self.np_random.integers(0, 2**31 - 1)),
                                             options=options)
            else:
                obs = feats
                if self.jump.phase is not None:  # the episode's time at the handover
                    handover = float(self.inner.env.unwrapped.t)
        return obs, {**info, "stage": self.stage, "handover_s": handover}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.inner.step(action)
        return obs, r, term, trunc, {**info, "stage": self.stage}

    def close(self) -> None:
        if self.inner is not None:
            self.inner.close()
