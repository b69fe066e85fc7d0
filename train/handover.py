"""Scoring the end of the mission alone: the reference flies each episode until its state
machine first enters a phase, then the policy under test flies on from there
(``aerial-recovery evaluate --handover-phase land``).

With ``land`` every policy meets the touchdown from the states where the reference commands
it, the same states for every policy scored on the same seeds, so a comparison of
touchdowns is paired, not blurred by where each policy's own approach left it. While the
reference flies, a learned policy watches every observation (its adapter's filter,
history and disturbance observer follow the flight, as in a training jump-start,
:mod:`train.jumpstart`). An episode that ends before the phase is the reference's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from aerial_recovery_env.policy import DiagnosablePolicy, Policy, PolicyDiagnostics
from baselines.mission import PHASES
from baselines.reference import ReferencePolicy

HANDOVER_PHASES = PHASES[1:]
"""The phases a handover may follow, in scoring and in a training jump-start (not
``takeoff``, where every episode starts)."""


def check_handover(phase: str | None, policy: str | None = None) -> None:
    """A clear error for a phase no handover may follow, or for ``--policy reference``."""
    if phase is None:
        return
    if phase not in HANDOVER_PHASES:
        raise ValueError(f"--handover-phase must be one of {', '.join(HANDOVER_PHASES)}, got "
                         f"{phase!r}")
    if policy == "reference":
        raise ValueError("--handover-phase hands the reference's flight to another policy; "
                         "--policy reference flies the whole episode")


class HandoverPolicy:
    """The scenario's default reference until it first enters ``phase``, then ``policy``.

    The step at which the reference enters the phase is still its own; ``policy`` decides
    from the next one. ``handover_time`` is the episode time (s) of the last handover (NaN
    where the episode has not reached it)."""

    def __init__(self, policy: Policy, env: gym.Env, phase: str) -> None:
        check_handover(phase)
        self.policy, self.phase = policy, phase
        self.expert = ReferencePolicy.from_env(env)
        self._env = env.unwrapped
        self.handed = False
        self.handover_time = float("nan")

    def reset(self) -> None:
        self.handed, self.handover_time = False, float("nan")
        self.expert.reset()
        if hasattr(self.policy, "reset"):
            self.policy.reset()

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, Any]:
        if episode_start is not None and bool(np.atleast_1d(episode_start)[0]):
            self.reset()
        if self.handed:
            return self.policy.predict(observation, deterministic=deterministic)
        action, _ = self.expert.predict(observation, episode_start=episode_start)
        watch = getattr(self.policy, "watch", None)
        if watch is not None:
            watch(observation)
        if self.expert.pipeline(0).phase == self.phase:
            self.handed, self.handover_time = True, float(self._env.t) + self._env.control_dt
        return action, None

    def diagnostics(self) -> PolicyDiagnostics:
        """The policy's own report (its defaults for one without any)."""
        if isinstance(self.policy, DiagnosablePolicy):
            return self.policy.diagnostics()
        return PolicyDiagnostics()
