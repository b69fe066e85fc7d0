"""The mother UAV's prescribed motion (SPEC section 4). Plain NumPy, no PyBullet.

The mother is not pushed by the child: it follows a trajectory that is a function of time,
drawn once per episode from the episode's generator.

* **hover**: the CoG holds ``mother_position`` with a slow wander, a sum of two sinusoids per
  axis with random frequencies around ``1 / mother_wander_period`` and random phases, and the
  same kind of wander in roll, pitch and yaw about a random heading.
* **cruise**: straight and level at ``mother_speed`` along ``mother_heading`` from the
  horizontal point of ``mother_position`` at ``mother_altitude``, altitude and attitude
  wander on top.
* **circling**: a coordinated turn about the W origin at ``mother_speed`` on
  ``mother_radius`` at ``mother_altitude``, starting at a random angle. The bank is
  ``atan(v^2 / (g r))`` into the turn (about 9.8 deg at 11.5 m/s on 78 m), the nose along the
  velocity, and a small altitude and attitude wander on top.

The platform frame P has its origin ``platform_height`` above the CoG along the mother's z axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import GRAVITY, Scenario
from .rotations import euler_to_quat, euler_to_rot

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MotherState:
    """Kinematic state of the mother at one instant (all in W)."""

    position: FloatArray
    """CoG position (m)."""
    velocity: FloatArray
    """CoG velocity (m/s)."""
    acceleration: FloatArray
    """CoG acceleration (m/s^2)."""
    rotation: FloatArray
    """R_WM, shape (3, 3)."""
    quaternion: tuple[float, float, float, float]
    """R_WM as a quaternion (x, y, z, w)."""
    angular_velocity: FloatArray
    """omega in W (rad/s)."""
    platform_offset: float
    """Landing surface above the CoG along the mother's z axis (m)."""
    platform_position: FloatArray
    """Centre of the landing surface in W (m)."""
    platform_velocity: FloatArray
    """Velocity of the landing-surface centre in W (m/s)."""

    @classmethod
    def build(cls, position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
              euler: tuple[float, float, float], angular_velocity: FloatArray,
              platform_offset: float) -> MotherState:
        """State from Z-Y-X Euler angles ``(roll, pitch, yaw)`` (rad)."""
        rotation = euler_to_rot(*euler)
        arm = platform_offset * rotation[:, 2]
        return cls(position, velocity, acceleration, rotation, euler_to_quat(*euler),
                   angular_velocity, platform_offset, position + arm,
                   velocity + _cross(angular_velocity, arm))

    def shifted(self, dp: FloatArray, dv: FloatArray, da: FloatArray) -> MotherState:
        """The same attitude, displaced by ``dp`` (m) moving at ``dv`` (m/s), ``da``."""
        return MotherState(self.position + dp, self.velocity + dv, self.acceleration + da,
                           self.rotation, self.quaternion, self.angular_velocity,
                           self.platform_offset, self.platform_position + dp,
                           self.platform_velocity + dv)

    def point_velocity(self, point_w: FloatArray) -> FloatArray:
        """Velocity (W) of the mother's material point now at ``point_w`` (W)."""
        return self.velocity + _cross(self.angular_velocity, point_w - self.position)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    # np.cross costs ~15 us on 3-vectors; this is called every control step
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


class _Wander:
    """Sum of sinusoids per channel: value, first and second derivative at time t."""

    def __init__(self, rng: np.random.Generator, channels: int, amplitude: float,
                 period: float, terms: int = 2) -> None:
        base = 2.0 * math.pi / period
        self.freq = base * rng.uniform(0.5, 1.5, size=(channels, terms))
        self.phase = rng.uniform(0.0, 2.0 * math.pi, size=(channels, terms))
        # split the amplitude so the sum's peak is about ``amplitude``
        self.amp = amplitude / terms * rng.uniform(0.7, 1.3, size=(channels, terms))

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        # plain floats: a dozen sines are cheaper than NumPy's per-call overhead
        val, rate, acc = [], [], []
        for amps, freqs, phases in zip(self.amp.tolist(), self.freq.tolist(),
                                       self.phase.tolist()):
            v = r = a = 0.0
            for am, fr, ph in zip(amps, freqs, phases):
                s, c = math.sin(fr * t + ph), math.cos(fr * t + ph)
                v += am * s
                r += am * fr * c
                a -= am * fr * fr * s
            val.append(v)
            rate.append(r)
            acc.append(a)
        return np.array(val), np.array(rate), np.array(acc)


class MotherTrajectory:
    """The mother's motion for one episode, a deterministic function of time."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.mode = scenario.mother_mode
        # channels 0-2: position (m), 3-5: roll, pitch, yaw (rad)
        self._wander = _Wander(rng, 6, 1.0, scenario.mother_wander_period)
        self._wander.amp[:3] *= scenario.mother_wander_position
        self._wander.amp[3:] *= scenario.mother_wander_attitude
        if self.mode == "circling":
            self.angle0 = float(rng.uniform(0.0, 2.0 * math.pi))
            self.heading0 = 0.0
        elif self.mode == "cruise":
            self.angle0 = 0.0
            self.heading0 = scenario.mother_heading
        else:
            self.angle0 = 0.0
            self.heading0 = float(rng.uniform(-math.pi, math.pi))


    def state(self, t: float) -> MotherState:
        """Mother state at time ``t`` (s)."""
        sc = self.scenario
        w, w_rate, w_acc = self._wander(t)
        dp, dv, da = w[:3], w_rate[:3], w_acc[:3]
        if self.mode == "circling":
            omega = sc.mother_direction * sc.mother_speed / sc.mother_radius
            th = self.angle0 + omega * t
            ct, st = math.cos(th), math.sin(th)
            r = sc.mother_radius
            # keep the horizontal wander small against the circle: altitude wander only
            p = np.array([r * ct, r * st, sc.mother_altitude + dp[2]])
            v = np.array([-r * omega * st, r * omega * ct, dv[2]])
            a = np.array([-r * omega**2 * ct, -r * omega**2 * st, da[2]])
            heading = th + sc.mother_direction * math.pi / 2.0
            # a left (anticlockwise) turn banks left: negative roll in FLU
            bank = -sc.mother_direction * math.atan(sc.mother_speed**2 / (GRAVITY * r))
        elif self.mode == "cruise":
            ch, sh = math.cos(self.heading0), math.sin(self.heading0)
            x0, y0, _ = sc.mother_position
            s = sc.mother_speed * t
            p = np.array([x0 + s * ch, y0 + s * sh, sc.mother_altitude + dp[2]])
            v = np.array([sc.mother_speed * ch, sc.mother_speed * sh, dv[2]])
            a = np.array([0.0, 0.0, da[2]])
            heading, bank = self.heading0, 0.0
        else:
            p = np.asarray(sc.mother_position, dtype=float) + dp
            v, a = dv, da
            heading, bank = self.heading0, 0.0
        att, att_rate = w[3:], w_rate[3:]
        roll, pitch, yaw = bank + att[0], att[1], heading + att[2]
        yaw_rate = att_rate[2] + (sc.mother_direction * sc.mother_speed / sc.mother_radius
                                  if self.mode == "circling" else 0.0)
        # Z-Y-X Euler rates to the angular velocity in W:
        # omega = yaw' z_W + pitch' (Rz y_W) + roll' x_B, x_B = (cy cp, sy cp, -sp)
        cy, sy = math.cos(yaw), math.sin(yaw)
        cp, sp = math.cos(pitch), math.sin(pitch)
        rr, pr = float(att_rate[0]), float(att_rate[1])
        omega_w = np.array([-pr * sy + rr * cy * cp, pr * cy + rr * sy * cp,
                            yaw_rate - rr * sp])
        return MotherState.build(p, v, a, (float(roll), float(pitch), float(yaw)), omega_w,
                                 sc.platform_height)
