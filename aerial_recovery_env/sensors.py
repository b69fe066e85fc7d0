"""Non-visual sensors (SPEC section 5). Plain NumPy; every draw from a Generator handed in.

* :class:`NavigationSensor`: the child flight controller's own GPS/IMU fusion output. The
  position error is a slow GPS drift (first-order Gauss-Markov, ``nav_bias_time``) plus a
  fast error correlated over 0.5 s (a fused estimate is smooth, not white); velocity, attitude
  and gyro errors are white.
* :class:`RadioLink`: the mother broadcasts its own GPS/IMU position and velocity at
  ``radio_rate_hz``; each message arrives ``radio_latency`` later or is lost with probability
  ``radio_loss``; faults on top: ``radio_jitter`` (an extra half-normal delay, delivery in
  order), loss bursts (start at ``radio_burst_rate`` per second, exponential length of mean
  ``radio_burst_duration``) and one total outage (``radio_outage_start``,
  ``radio_outage_duration``). The child sees the newest arrived message and its age (now
  minus the time the mother measured it).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import Scenario
from .rotations import quat_to_rot

FloatArray = NDArray[np.float64]

FAST_ERROR_TIME = 0.5
"""Correlation time (s) of the fast navigation position error."""


class GaussMarkov:
    """Vector first-order Gauss-Markov process with stationary std ``sigma`` and time ``tau``.

    Discretised exactly: ``x <- exp(-dt/tau) x + sigma sqrt(1 - exp(-2 dt/tau)) w``.
    Starts from its stationary distribution.
    """

    def __init__(self, rng: np.random.Generator, sigma: float, tau: float, dim: int = 3) -> None:
        self.rng, self.sigma, self.tau = rng, sigma, tau
        self.value = sigma * rng.standard_normal(dim)
        self._dt = -1.0
        self._phi = self._q = 0.0

    def step(self, dt: float, noise: FloatArray | None = None) -> FloatArray:
        """Advance by ``dt``; ``noise`` (standard normal, one per channel) if drawn already."""
        if dt != self._dt:
            self._phi = math.exp(-dt / self.tau)
            self._q = self.sigma * math.sqrt(1.0 - self._phi**2)
            self._dt = dt
        if noise is None:
            noise = self.rng.standard_normal(self.value.size)
        self.value = self._phi * self.value + self._q * noise
        return self.value


@dataclass(frozen=True)
class NavSolution:
    """The child's own navigation estimate (what its flight controller reports)."""

    position: FloatArray
    """m, W."""
    velocity: FloatArray
    """m/s, W."""
    rotation: FloatArray
    """R_WB estimate, (3, 3)."""
    body_rate: FloatArray
    """rad/s, body frame."""


class NavigationSensor:
    """Errors of the child's navigation solution."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.sc = scenario
        self.rng = rng
        self.bias = GaussMarkov(rng, scenario.nav_position_bias, scenario.nav_bias_time)
        self.fast = GaussMarkov(rng, scenario.nav_position_noise, FAST_ERROR_TIME)

    def measure(self, dt: float, p: FloatArray, v: FloatArray, r: FloatArray,
                omega_b: FloatArray) -> NavSolution:
        sc = self.sc
        n = self.rng.standard_normal(15)  # one draw for all channels: cheaper at 100 Hz
        p_err = self.bias.step(dt, n[0:3]) + self.fast.step(dt, n[3:6])
        v_err = sc.nav_velocity_noise * n[6:9]
        e = 0.5 * sc.nav_attitude_noise * n[9:12]
        # small rotation through its quaternion (cheaper than Rodrigues, same to O(e^3))
        r_err = quat_to_rot(np.array([e[0], e[1], e[2], 1.0]) / math.sqrt(1.0 + e @ e))
        w_err = sc.nav_rate_noise * n[12:15]
        return NavSolution(p + p_err, v + v_err, r @ r_err, omega_b + w_err)


@dataclass(frozen=True)
class RadioMessage:
    """One message from the mother: her own navigation estimate."""

    stamp: float
    """When the mother measured it (s, sim time)."""
    position: FloatArray
    """Mother CoG position (m, W)."""
    velocity: FloatArray
    """Mother CoG velocity (m/s, W)."""


class RadioLink:
    """Mother-to-child radio: periodic messages with latency and loss."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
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
