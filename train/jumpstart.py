"""The jump-start (Uchendu et al., "Jump-Start Reinforcement Learning", ICML 2023), with the
reference pipeline as the guide: in training, the reference flies the first part of each
episode, for a duration drawn uniformly from ``[0, horizon]`` seconds, and hands over to the
agent. The horizon falls linearly from ``jump_start`` to zero over ``jump_start_steps`` agent
timesteps, so the agent first meets the end of the mission, from the states the reference
brings it to, then ever earlier parts, until it flies whole episodes alone (as every
periodic evaluation does).

With a phase (``jump_start_phase``, one of the state machine's
:data:`~baselines.mission.PHASES`) the reference flies each episode until it first enters
that phase, and on for the drawn duration: ``land`` trains the agent on touchdowns from
the states where the reference commands the landing, many per hour of training where a
whole mission gives one. The horizon falls as above, to a handover at the phase itself.

While the reference flies, the adapter observes every control step, so the agent takes over
with the filter, the history and the last action of the whole flight; the reward of those
steps is not the agent's and is not counted. An episode that ends before the handover is
dropped and the next one starts without a jump-start.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.adapter import AgentEnv
from baselines.reference import ReferencePolicy


def horizon_at(start: float, steps: int, timesteps: int) -> float:
    """The jump-start horizon (s) after ``timesteps`` agent decisions: ``start`` falling
    linearly to zero at ``steps``."""
    if start <= 0.0 or steps <= 0:
        return 0.0
    return start * max(0.0, 1.0 - timesteps / steps)


class JumpStart:
    """The reference flying the start of an :class:`AgentEnv`'s episodes."""

    def __init__(self) -> None:
        self.horizon = 0.0
        self.phase: str | None = None
        """The reference's phase the drawn duration counts from (None: the reset)."""
        self._expert: ReferencePolicy | None = None
        self._for: AgentEnv | None = None

    def fly(self, env: AgentEnv, obs: Any, seconds: float) -> tuple[Any, bool]:
        """Fly the reference from the reset observation ``obs`` (the adapter has observed
        it) until ``seconds`` of the episode have passed (with :attr:`phase`: ``seconds``
        after the reference first entered it); returns the agent's features at the
        handover and whether the episode ended before it."""
        if self._for is not env:  # a new stage's environment: a reference for it
            self._expert, self._for = ReferencePolicy.from_env(env.env), env
        expert, raw = self._expert, env.env.unwrapped
        assert expert is not None
        feats, first = None, True
        until = seconds if self.phase is None else math.inf
        while raw.t < until:
            action = expert.predict(obs, episode_start=[first])[0]
            first = False
            obs, _, term, trunc, _ = env.env.step(action)
            feats = env.features(obs)
            if term or trunc:
                return feats, True
            if until == math.inf and expert.pipeline(0).phase == self.phase:
                until = raw.t + seconds
        return feats, False


def draw_handover(rng: np.random.Generator, horizon: float) -> float:
    """The handover time (s) of one episode."""
    return float(rng.uniform(0.0, horizon)) if horizon > 0.0 else 0.0
