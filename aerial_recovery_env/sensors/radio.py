"""The mother-to-child radio link. Plain NumPy, every draw from the sensor's own generator.

The mother broadcasts her own GPS/IMU position and velocity at ``radio_rate_hz``; each
message arrives ``radio_latency`` later or is lost with probability ``radio_loss``; faults on
top: ``radio_jitter`` (an extra half-normal delay, delivery in order), loss bursts (start at
``radio_burst_rate`` per second, exponential length of mean ``radio_burst_duration``) and one
total outage (``radio_outage_start``, ``radio_outage_duration``). The child sees the newest
arrived message and its age (now minus the time the mother measured it).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import Scenario
from ..observation import NO_MESSAGE_AGE, ObsField
from ..truth import Truth
from .base import GaussMarkov, Sensor
from .navigation import FAST_ERROR_TIME

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RadioMessage:
    """One message from the mother: her own navigation estimate."""

    stamp: float
    """When the mother measured it (s, sim time)."""
    position: FloatArray
    """Mother CoG position (m, W)."""
    velocity: FloatArray
    """Mother CoG velocity (m/s, W)."""


class RadioLink(Sensor):
    """Mother-to-child radio: periodic messages with latency and loss."""

    name = "radio"
    stream = "radio"
    FIELDS = (
        ObsField("mother_relative_position", 3, 10.0, 100.0, "m",
                 "last radio message's mother CoG position minus own position, W"),
        ObsField("mother_velocity", 3, 10.0, 10.0, "m/s",
                 "last radio message's mother velocity, W"),
        ObsField("radio_age", 1, 1.0, NO_MESSAGE_AGE, "s",
                 "age of that message (10 before the first one)", nonneg=True),
    )

    def __init__(self, scenario: Scenario | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.t = 0.0
        self.latest: RadioMessage | None = None
        if scenario is not None and rng is not None:
            self._start(scenario, rng)

    def reset(self, scenario: Scenario, rng: np.random.Generator, truth: Truth) -> None:
        self._start(scenario, rng)

    def sense(self, truth: Truth) -> None:
        self.t = truth.time
        self.update(truth.time, truth.mother.position, truth.mother.velocity)

    def contribute(self, out: dict[str, Any]) -> None:
        """Reads the navigation ``position`` already in ``out`` (contributed before)."""
        msg = self.latest
        if msg is None:
            out["mother_relative_position"] = np.zeros(3)
            out["mother_velocity"] = np.zeros(3)
            out["radio_age"] = NO_MESSAGE_AGE
        else:
            out["mother_relative_position"] = msg.position - out["position"]
            out["mother_velocity"] = msg.velocity
            out["radio_age"] = self.t - msg.stamp

    def _start(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.t = 0.0
        self.sc = scenario
        self.rng = rng
        self.period = 1.0 / scenario.radio_rate_hz
        self.bias = GaussMarkov(rng, scenario.mother_gps_bias, scenario.nav_bias_time)
        self.fast = GaussMarkov(rng, scenario.mother_gps_noise, FAST_ERROR_TIME)
        # first send at a random phase of the period
        self.next_send = float(rng.uniform(0.0, self.period))
        self._in_flight: collections.deque[tuple[float, RadioMessage]] = collections.deque()
        self.latest: RadioMessage | None = None
        self.sent = 0
        self.lost = 0
        self._last_arrival = -math.inf
        self._burst_end = -math.inf

    def link_state(self) -> tuple[list[tuple[float, RadioMessage]], float]:
        """The messages in flight as ``(arrival, message)`` in order and the last arrival
        time: what :meth:`set_link_state` takes back (for :mod:`..batch`)."""
        return list(self._in_flight), self._last_arrival

    def set_link_state(self, in_flight: list[tuple[float, RadioMessage]],
                       last_arrival: float) -> None:
        self._in_flight = collections.deque(in_flight)
        self._last_arrival = last_arrival

    def update(self, t: float, mother_position: FloatArray, mother_velocity: FloatArray) -> None:
        """Send every message due by time ``t`` and deliver every one arrived by ``t``.

        Called once per control step with the mother's true state at ``t``; messages due
        between two calls are stamped at ``t`` (the mother's state changes little in one
        control step, and the radio period is at least one control step by default).
        """
        sc, rng = self.sc, self.rng
        while self.next_send <= t + 1e-12:
            p_err = self.bias.step(self.period) + self.fast.step(self.period)
            msg = RadioMessage(t, mother_position + p_err,
                               mother_velocity + sc.mother_velocity_noise * rng.standard_normal(3))
            self.sent += 1
            # draws for a fault happen only when it is configured, so the other settings'
            # episodes stay the same bit for bit
            lost = rng.random() < sc.radio_loss
            if sc.radio_burst_rate > 0.0:
                if t >= self._burst_end and rng.random() < -math.expm1(
                        -sc.radio_burst_rate * self.period):
                    self._burst_end = t + float(rng.exponential(sc.radio_burst_duration))
                lost = lost or t < self._burst_end
            if sc.radio_outage_duration > 0.0:
                start = sc.radio_outage_start
                lost = lost or start <= t < start + sc.radio_outage_duration
            if lost:
                self.lost += 1
            else:
                arrival = t + sc.radio_latency
                if sc.radio_jitter > 0.0:
                    arrival += abs(float(rng.normal(0.0, sc.radio_jitter)))
                # one link, one queue: a late message holds back those behind it
                arrival = max(arrival, self._last_arrival)
                self._last_arrival = arrival
                self._in_flight.append((arrival, msg))
            self.next_send += self.period
        while self._in_flight and self._in_flight[0][0] <= t + 1e-12:
            self.latest = self._in_flight.popleft()[1]
