"""The last action: what the onboard computer knows it commanded (no noise, no stream)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import Scenario
from ..observation import ObsField
from ..truth import Truth
from .base import Sensor


class LastAction(Sensor):
    """The previous action as the environment applied it (clipped)."""

    name = "last_action"
    FIELDS = (ObsField("last_action", 4, 1.0, 1.0, "", "the previous action, as clipped"),)

    def reset(self, scenario: Scenario, rng: np.random.Generator, truth: Truth) -> None:
        self.action = truth.action

    def sense(self, truth: Truth) -> None:
        self.action = truth.action

    def contribute(self, out: dict[str, Any]) -> None:
        out["last_action"] = self.action
