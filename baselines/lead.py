"""The commands in flight: where the child will be when a command sent now acts.

The link delivers each command ``link_latency`` late
(:attr:`~baselines.settings.PolicyConfig.link_latency`), so
the one sent now meets the state the commands already in flight have made. A predictor in
the manner of Smith's keeps the commands it sent over the last latency and flies the nominal
model through them from the measured state: each acts for its share of the window, its body
rates turning the attitude (the rate loop taken as exact) and its thrust, gravity and rotor
drag accelerating the child. The controller is then handed that state, against the reference
that far along (:meth:`~baselines.control.Reference.ahead`).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerial_recovery_env.rotations import axis_angle_to_rot

from .control import model_acceleration

FloatArray = NDArray[np.float64]


class CommandsInFlight:
    """The last ``ceil(latency / dt)`` commands sent and the state they lead to."""

    def __init__(self, latency: float, dt: float, mass: float,
                 drag: tuple[float, float, float]) -> None:
        self.latency, self.dt, self.mass, self.drag = latency, dt, mass, drag
        self.sent: deque[tuple[float, FloatArray]] = deque(maxlen=max(1, math.ceil(
            latency / dt - 1e-9)))

    def reset(self) -> None:
        self.sent.clear()

    def record(self, thrust: float, body_rate: FloatArray) -> None:
        self.sent.append((float(thrust), np.array(body_rate, dtype=float)))

    def ahead(self, p: FloatArray, v: FloatArray, r: FloatArray
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and attitude ``latency`` from now under the commands in flight
        (oldest first; the oldest acts for what is left of the window)."""
        n = len(self.sent)
        if n == 0:
            return p, v, r
        h = min(self.latency - (n - 1) * self.dt, self.dt)   # the oldest command's share
        for thrust, rate in self.sent:
            a = model_acceleration(r, v, thrust, self.mass, self.drag)
            p = p + h * v + 0.5 * h * h * a
            v = v + h * a
            r = r @ axis_angle_to_rot(rate * h)
            h = self.dt
        return p, v, r


def commands_in_flight(cfg: Any, dt: float) -> CommandsInFlight | None:
    """The predictor a :class:`~baselines.settings.PolicyConfig` asks for: None where its
    link has no latency or one under ``lead_min_latency`` (or that is None)."""
    if cfg.lead_min_latency is None or cfg.link_latency <= 0.0 \
            or cfg.link_latency < cfg.lead_min_latency:
        return None
    return CommandsInFlight(cfg.link_latency, dt, cfg.mass, cfg.drag)
