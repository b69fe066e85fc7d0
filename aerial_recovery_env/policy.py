"""What the evaluation harness asks of a policy, as typing protocols.

Any object with Stable-Baselines3's ``predict`` is a :class:`Policy`: the reference pipeline,
a loaded SB3 model, a scripted baseline. Optionally it has ``reset()`` (called at each
episode's start) and ``diagnostics()`` (:class:`PolicyDiagnostics` of the episode so far,
for the harness's metrics and plots).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@runtime_checkable
class Policy(Protocol):
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """The action for ``observation`` (and SB3's recurrent state, unused here)."""
        ...


@runtime_checkable
class ResettablePolicy(Policy, Protocol):
    def reset(self) -> None:
        """Forget the last episode."""
        ...


@dataclass(frozen=True)
class PolicyDiagnostics:
    """What a policy can report about its current episode (defaults: it has no notion)."""

    attempts: int = 1
    """Landing attempts begun (a success on the first counts as a first-attempt success)."""
    solver_failures: int = 0
    """Steps whose optimiser did not converge (the reference's MPC)."""
    phase: str = ""
    """Mission phase now (the reference's state machine)."""
    reference_position: NDArray[np.float64] | None = None
    """Position (m, W, in the child's navigation frame) the policy tells its tracker to fly."""
    tracked: bool | None = None
    """Whether it acquired the platform (the reference's ``track`` phase); None: no notion."""
    aborts: tuple[str, ...] = ()
    """Why each landing it began was broken off (the reference's ``tag_lost``, ``drifted``)."""


@runtime_checkable
class DiagnosablePolicy(Policy, Protocol):
    def diagnostics(self) -> PolicyDiagnostics:
        ...
