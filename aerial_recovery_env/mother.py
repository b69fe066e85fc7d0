"""The mother UAV's prescribed motion (design document, "The mother"). Plain NumPy, no PyBullet.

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
from numba import njit
from numpy.typing import NDArray

from .config import GRAVITY, MOTHER_MODES, Scenario
from .rotations import euler_frame, euler_frame_into, frame_quaternion, quat_turned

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
    def from_euler_rates(cls, position: FloatArray, velocity: FloatArray,
                         acceleration: FloatArray, euler: tuple[float, float, float],
                         euler_rates: tuple[float, float, float],
                         platform_offset: float) -> MotherState:
        """State from Z-Y-X Euler angles (rad) and their rates (rad/s): one compiled call
        (:func:`.rotations.euler_frame`)."""
        frame = euler_frame(*euler, *euler_rates, platform_offset, position, velocity)
        return cls.from_frame(position, velocity, acceleration, frame, platform_offset)

    @classmethod
    def from_frame(cls, position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
                   frame: FloatArray, platform_offset: float) -> MotherState:
        """State from an :func:`.rotations.euler_frame` output (views into it, no copies)."""
        return cls(position, velocity, acceleration, frame[:9].reshape(3, 3),
                   frame_quaternion(frame), frame[13:16], platform_offset, frame[16:19],
                   frame[19:22])

    def shifted(self, dp: FloatArray, dv: FloatArray, da: FloatArray) -> MotherState:
        """The same attitude, displaced by ``dp`` (m) moving at ``dv`` (m/s), ``da``."""
        return MotherState(self.position + dp, self.velocity + dv, self.acceleration + da,
                           self.rotation, self.quaternion, self.angular_velocity,
                           self.platform_offset, self.platform_position + dp,
                           self.platform_velocity + dv)

    def coasted(self, t: float) -> tuple[FloatArray, tuple[float, ...], FloatArray, FloatArray]:
        """Position, quaternion, velocity and angular velocity after coasting ``t`` seconds
        at this velocity and angular velocity (as the simulator moves her within a control
        step)."""
        return (self.position + self.velocity * t,
                quat_turned(self.quaternion, self.angular_velocity, t), self.velocity,
                self.angular_velocity)

    def point_velocity(self, point_w: FloatArray) -> FloatArray:
        """Velocity (W) of the mother's material point now at ``point_w`` (W)."""
        return self.velocity + _cross(self.angular_velocity.tolist(),
                                      (point_w - self.position).tolist())


def _cross(a: FloatArray | list[float], b: FloatArray | list[float]) -> FloatArray:
    # np.cross costs ~15 us on 3-vectors; this is called every control step (lists of
    # floats are faster still than indexing arrays)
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
        out = np.empty((3, self.amp.shape[0]))
        _wander_kernel(float(t), self.amp, self.freq, self.phase, out)
        return out[0], out[1], out[2]


@njit(cache=True)
def _wander_kernel(t: float, amp: FloatArray, freq: FloatArray, phase: FloatArray,
                   out: FloatArray) -> None:
    """Per channel: the sum of ``amp sin(freq t + phase)`` and its first two derivatives
    into ``out`` (3, channels), summed term by term in order."""
    for c in range(amp.shape[0]):
        v = r = a = 0.0
        for k in range(amp.shape[1]):
            am, fr = amp[c, k], freq[c, k]
            x = fr * t + phase[c, k]
            s = math.sin(x)
            v += am * s
            r += am * fr * math.cos(x)
            a -= am * fr * fr * s
        out[0, c], out[1, c], out[2, c] = v, r, a


class MotherMotion:
    """The path of one kind of mother motion (the registry's entries).

    Built once per episode, after the wander has drawn its phases, from the episode's
    ``scenario`` and generator; :meth:`path` gives at time ``t`` her CoG position, velocity and
    acceleration (W), heading and bank (rad) and the yaw rate (rad/s) the path itself turns
    at, given the wander's position, rate and acceleration ``dp, dv, da``.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario

    def path(self, t: float, dp: FloatArray, dv: FloatArray, da: FloatArray
             ) -> tuple[FloatArray, FloatArray, FloatArray, float, float, float]:
        raise NotImplementedError


class HoverMotion(MotherMotion):
    """Holding ``mother_position`` (with the wander), nose towards a random heading."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        super().__init__(scenario, rng)
        self.heading0 = float(rng.uniform(-math.pi, math.pi))

    def path(self, t, dp, dv, da):
        p = np.asarray(self.scenario.mother_position, dtype=float) + dp
        return p, dv, da, self.heading0, 0.0, 0.0

    def kernel_params(self) -> tuple[int, list[float]]:
        return 0, [*map(float, self.scenario.mother_position), self.heading0]


class CirclingMotion(MotherMotion):
    """A banked, coordinated turn at ``mother_speed`` on ``mother_radius`` about the origin,
    from a random angle; altitude wander only."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        super().__init__(scenario, rng)
        self.angle0 = float(rng.uniform(0.0, 2.0 * math.pi))

    def path(self, t, dp, dv, da):
        sc = self.scenario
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
        return p, v, a, heading, bank, sc.mother_direction * sc.mother_speed / sc.mother_radius

    def kernel_params(self) -> tuple[int, list[float]]:
        # the constants of path's expressions, each evaluated as path evaluates it
        sc, r = self.scenario, self.scenario.mother_radius
        omega = sc.mother_direction * sc.mother_speed / sc.mother_radius
        return 1, [self.angle0, omega, r, sc.mother_altitude, -r * omega, r * omega,
                   -r * omega**2, sc.mother_direction * math.pi / 2.0,
                   -sc.mother_direction * math.atan(sc.mother_speed**2 / (GRAVITY * r))]


class CruiseMotion(MotherMotion):
    """Straight and level from ``mother_position`` along ``mother_heading``."""

    def path(self, t, dp, dv, da):
        sc = self.scenario
        h = sc.mother_heading
        ch, sh = math.cos(h), math.sin(h)
        x0, y0, _ = sc.mother_position
        s = sc.mother_speed * t
        p = np.array([x0 + s * ch, y0 + s * sh, sc.mother_altitude + dp[2]])
        v = np.array([sc.mother_speed * ch, sc.mother_speed * sh, dv[2]])
        a = np.array([0.0, 0.0, da[2]])
        return p, v, a, h, 0.0, 0.0

    def kernel_params(self) -> tuple[int, list[float]]:
        sc, h = self.scenario, self.scenario.mother_heading
        return 2, [sc.mother_position[0], sc.mother_position[1], math.cos(h), math.sin(h),
                   sc.mother_speed, sc.mother_altitude, h]


MOTHER_MOTIONS: dict[str, type[MotherMotion]] = {
    "hover": HoverMotion, "circling": CirclingMotion, "cruise": CruiseMotion}
"""Mother motions by ``Scenario.mother_mode``."""


def register_mother_motion(name: str, cls: type[MotherMotion]) -> None:
    """Make ``mother_mode=name`` fly ``cls`` (and allow it in scenarios)."""
    if not issubclass(cls, MotherMotion):
        raise TypeError(f"{cls!r} is not a MotherMotion")
    MOTHER_MOTIONS[name] = cls
    if name not in MOTHER_MODES:
        MOTHER_MODES.append(name)


class MotherTrajectory:
    """The mother's motion for one episode, a deterministic function of time."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.mode = scenario.mother_mode
        # channels 0-2: position (m), 3-5: roll, pitch, yaw (rad)
        self._wander = _Wander(rng, 6, 1.0, scenario.mother_wander_period)
        self._wander.amp[:3] *= scenario.mother_wander_position
        self._wander.amp[3:] *= scenario.mother_wander_attitude
        self.motion = MOTHER_MOTIONS[self.mode](scenario, rng)
        # the built-in motions' paths also run compiled (:func:`_state_kernel`)
        kind = type(self.motion)
        self._kernel = None
        if kind in (HoverMotion, CirclingMotion, CruiseMotion):
            mode, prm = self.motion.kernel_params()
            wd = self._wander  # one array for the kernel: one argument is cheaper than six
            self._kernel = np.concatenate([[mode, wd.amp.shape[1]],
                                           wd.amp.ravel(), wd.freq.ravel(), wd.phase.ravel(),
                                           prm])

    @property
    def packed(self) -> FloatArray | None:
        """A built-in motion's parameters as its compiled state takes them (None for a
        motion registered by a user)."""
        return self._kernel

    def state(self, t: float) -> MotherState:
        """Mother state at time ``t`` (s)."""
        if self._kernel is not None:  # a built-in motion: compiled, the same numbers
            out = np.empty(31)
            # two compiled calls: Numba's cache would not see a change to the second's file
            angles = _state_kernel(float(t), self._kernel, out)
            euler_frame_into(*angles, self.scenario.platform_height, out[0:3], out[3:6],
                             out[9:31])
            return MotherState.from_frame(out[0:3], out[3:6], out[6:9], out[9:31],
                                          self.scenario.platform_height)
        return self.path_state(t)

    def path_state(self, t: float) -> MotherState:
        """Mother state at time ``t`` (s) through the motion's :meth:`MotherMotion.path` (any
        motion; :meth:`state` gives the built-in ones' the same, bit for bit, compiled)."""
        sc = self.scenario
        w, w_rate, w_acc = self._wander(t)
        p, v, a, heading, bank, path_yaw_rate = self.motion.path(t, w[:3], w_rate[:3],
                                                                 w_acc[:3])
        att, att_rate = w[3:], w_rate[3:]
        roll, pitch, yaw = bank + att[0], att[1], heading + att[2]
        # Z-Y-X Euler rates: the angular velocity in W is
        # yaw' z_W + pitch' (Rz y_W) + roll' x_B (:func:`.rotations.euler_frame`)
        return MotherState.from_euler_rates(
            p, v, a, (float(roll), float(pitch), float(yaw)),
            (float(att_rate[0]), float(att_rate[1]), float(att_rate[2] + path_yaw_rate)),
            sc.platform_height)


@njit(cache=True)
def _state_kernel(t: float, packed: FloatArray, out: FloatArray
                  ) -> tuple[float, float, float, float, float, float]:
    """:meth:`MotherTrajectory.path_state` of a built-in motion in the same operations in the
    same order, up to :func:`.rotations.euler_frame`: position, velocity and acceleration
    into ``out[0:9]``; returns the Euler angles and rates. ``packed``: the mode (0 hover, 1
    circling, 2 cruise), the wander's terms per channel, its amplitudes, frequencies and
    phases (6 channels), then the motion's ``kernel_params``."""
    mode, terms = int(packed[0]), int(packed[1])
    size = 6 * terms
    amp = packed[2:2 + size].reshape(6, terms)
    freq = packed[2 + size:2 + 2 * size].reshape(6, terms)
    phase = packed[2 + 2 * size:2 + 3 * size].reshape(6, terms)
    prm = packed[2 + 3 * size:]
    w = np.empty((3, 6))
    _wander_kernel(t, amp, freq, phase, w)
    if mode == 0:
        out[0], out[1], out[2] = prm[0] + w[0, 0], prm[1] + w[0, 1], prm[2] + w[0, 2]
        out[3], out[4], out[5] = w[1, 0], w[1, 1], w[1, 2]
        out[6], out[7], out[8] = w[2, 0], w[2, 1], w[2, 2]
        heading, bank, path_rate = prm[3], 0.0, 0.0
    elif mode == 1:
        th = prm[0] + prm[1] * t
        ct, st = math.cos(th), math.sin(th)
        out[0], out[1], out[2] = prm[2] * ct, prm[2] * st, prm[3] + w[0, 2]
        out[3], out[4], out[5] = prm[4] * st, prm[5] * ct, w[1, 2]
        out[6], out[7], out[8] = prm[6] * ct, prm[6] * st, w[2, 2]
        heading, bank, path_rate = th + prm[7], prm[8], prm[1]
    else:
        d = prm[4] * t
        out[0], out[1], out[2] = prm[0] + d * prm[2], prm[1] + d * prm[3], prm[5] + w[0, 2]
        out[3], out[4], out[5] = prm[4] * prm[2], prm[4] * prm[3], w[1, 2]
        out[6], out[7], out[8] = 0.0, 0.0, w[2, 2]
        heading, bank, path_rate = prm[6], 0.0, 0.0
    return bank + w[0, 3], w[0, 4], heading + w[0, 5], w[1, 3], w[1, 4], w[1, 5] + path_rate
