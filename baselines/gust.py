"""The gust settings' pieces: each a feature the pipeline composes, off in the paper's.

A feature sees each step through :class:`StepContext` and may act at four points of the
pipeline's step (every hook is optional):

* ``plan(ctx, ref_p, ref_v, ref_a)``: the height the generator plans over; returns
  ``(z_plan, vz_plan)`` or None to keep the platform's;
* ``shape(ctx, position, velocity, acceleration)``: the generator's output before tracking;
  returns the three arrays;
* ``correct(ctx, reference)``: the tracking controller's reference; returns one;
* ``after(ctx, command)``: the command that went out.

:func:`features_for` builds the list a :class:`~baselines.settings.PolicyConfig` asks for,
in the order they act: :class:`HeaveFeedforward`, :class:`DirectTouchdown`,
:class:`DisturbanceObserver`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .control import Command, Reference, model_acceleration
from .mission import blind_sink_rate
from .settings import PolicyConfig
from .stored import stored

FloatArray = NDArray[np.float64]


@dataclass
class StepContext:
    """What a feature may read of the pipeline's step (nav frame, SI)."""

    p: FloatArray
    v: FloatArray
    r: FloatArray
    est_p: FloatArray
    """Platform position estimate."""
    est_v: FloatArray
    est_a: FloatArray
    height: float
    """Own height over the platform (m over the resting height)."""
    phase: str
    blind: bool
    """Landing below the blind height."""
    z_plan: float = 0.0
    """The height the generator planned over this step."""
    sliding: float = 0.0
    """The speed the sink hold judges, low-passed (m/s): the estimated horizontal speed
    relative to the platform (and her vertical speed, :func:`~baselines.mission.hold_speed`)."""


class Feature:
    """Base class: every hook leaves the step as it is."""

    def reset(self) -> None:
        pass

    def plan(self, ctx: StepContext, ref_p: FloatArray, ref_v: FloatArray,
             ref_a: FloatArray) -> tuple[float, float] | None:
        return None

    def shape(self, ctx: StepContext, pos: FloatArray, vel: FloatArray, acc: FloatArray
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
        return pos, vel, acc

    def correct(self, ctx: StepContext, ref: Reference) -> Reference:
        return ref

    def after(self, ctx: StepContext, cmd: Command) -> None:
        pass


class HeaveFeedforward(Feature):
    """Feed the platform's estimated vertical motion forward to the tracking controller past
    the generator, which plans the height over a fixed datum (her first estimated height);
    see :attr:`PolicyConfig.heave_feedforward` for why."""

    def __init__(self, cfg: PolicyConfig) -> None:
        self.store = np.zeros(2)
        """Whether the datum is set, and its value (m): where the compiled step
        (:class:`baselines.command.CompiledStep`, :meth:`bind`) keeps it too."""
        self.reset()

    def bind(self, store: FloatArray) -> None:
        """Keep the datum in ``store`` (2,) from now on (its value carried over)."""
        store[:] = self.store
        self.store = store

    @property
    def datum(self) -> float | None:
        """The height (m) the generator plans over: her first estimated height (None
        before the first step)."""
        return float(self.store[1]) if self.store[0] else None

    @datum.setter
    def datum(self, value: float | None) -> None:
        self.store[0] = value is not None
        self.store[1] = 0.0 if value is None else value

    def reset(self) -> None:
        self.datum = None

    def plan(self, ctx, ref_p, ref_v, ref_a):
        if self.datum is None:
            self.datum = float(ctx.est_p[2])
        ref_p[:, 2] = self.datum
        ref_v[:, 2] = 0.0
        ref_a[:, 2] = 0.0
        return self.datum, 0.0

    def shape(self, ctx, pos, vel, acc):
        if ctx.phase == "takeoff":
            return pos, vel, acc  # the climb is to a height over the ground, not over her
        pos = pos + np.array([0.0, 0.0, ctx.est_p[2] - ctx.z_plan])
        vel = vel + np.array([0.0, 0.0, ctx.est_v[2]])
        return pos, vel, acc


class DirectTouchdown(Feature):
    """Below the blind height in the landing, fly the platform estimate instead of the
    generator (:attr:`PolicyConfig.direct_touchdown`)."""

    time = stored("store", 0, float, "Seconds flown below the blind height in this landing.")

    def __init__(self, cfg: PolicyConfig) -> None:
        self.cfg = cfg
        self.blend = cfg.direct_blend
        self.dt = 1.0 / cfg.control_hz
        self.store = np.zeros(1)
        """The time (s) below the blind height: where the compiled step keeps it too
        (:meth:`bind`)."""
        self.reset()

    def bind(self, store: FloatArray) -> None:
        """Keep the time in ``store`` (1,) from now on (its value carried over)."""
        store[:] = self.store
        self.store = store

    def reset(self) -> None:
        self.time = 0.0

    def shape(self, ctx, pos, vel, acc):
        if not ctx.blind:
            self.time = 0.0
            return pos, vel, acc
        self.time += self.dt
        w = min(1.0, self.time / self.blend) if self.blend > 0 else 1.0
        est_p, est_v, a = ctx.est_p, ctx.est_v, ctx.est_a
        pos[:2] += w * (est_p[:2] - pos[:2])
        vel[:2] += w * (est_v[:2] - vel[:2])
        acc[:2] += w * (a[:2] - acc[:2])
        pos[2] = ctx.p[2]  # the rate alone: the relative height is not trusted here
        vel[2] = est_v[2] - blind_sink_rate(self.cfg, ctx.height, ctx.sliding)
        acc[2] = 0.0
        return pos, vel, acc


class DisturbanceObserver(Feature):
    """External acceleration (m/s^2, W) the model does not explain (wind, gusts, the
    mother's downwash, a mass or drag error), from a velocity observer per axis::

        v_hat' = a_model + d_hat + 2 w (v - v_hat),   d_hat' = w^2 (v - v_hat)

    (``w = disturbance_bandwidth``, both poles at ``-w``; Euler at the control rate), with
    ``a_model`` the model's acceleration under the last thrust command; the estimate is taken
    off the tracking controller's reference acceleration. Unlike a low-passed difference of
    velocities it rolls the navigation velocity's white noise off as 1/s: with 0.05 m/s of
    noise a step the estimate's noise is 0.03 m/s^2 at w = 5 rad/s and 0.08 at 10, against
    0.25 and 0.51 for the first-order low-pass of the velocity difference at the same
    bandwidth (``tests/test_reference.py``). Held (and the velocity estimate reset) below
    ``disturbance_freeze_height`` and during take-off."""

    def __init__(self, cfg: PolicyConfig) -> None:
        self.w = cfg.disturbance_bandwidth
        self.limit = cfg.disturbance_limit
        self.freeze_height = cfg.disturbance_freeze_height
        self.mass, self.drag = cfg.mass, cfg.drag
        self.dt = 1.0 / cfg.control_hz
        self.reset()

    def reset(self) -> None:
        self.v_hat: FloatArray | None = None
        self.d_hat = np.zeros(3)
        self.a_model = np.zeros(3)
        """The model's acceleration (m/s^2, W) under the last thrust, from the attitude and
        velocity it was commanded at: what the next :meth:`update` integrates."""
        self.flown_from: tuple[FloatArray, FloatArray] | None = None
        """The attitude and velocity the last command was given at (None before one)."""

    def update(self, v: FloatArray, active: bool) -> FloatArray:
        """One control step's estimate from the navigation velocity ``v`` (W), the model's
        acceleration under the last thrust (:meth:`flown`) taken as what moved the child;
        ``active`` False holds it and restarts the velocity observer at ``v``."""
        w, dt = self.w, self.dt
        if self.v_hat is not None and active:
            _observer_kernel(self.v_hat, self.d_hat, self.a_model,
                             np.asarray(v, dtype=np.float64), dt, 2.0 * w * dt, w * w * dt,
                             float(self.limit))
        else:
            self.v_hat = v.copy()
        return self.d_hat

    def flown(self, r: FloatArray, v: FloatArray, thrust: float) -> None:
        """The step just commanded: attitude ``r``, velocity ``v`` and thrust (N) at its
        start, whose model acceleration the next :meth:`update` integrates."""
        self.a_model = model_acceleration(r, v, thrust, self.mass, self.drag)
        self.flown_from = (r, v)

    def correct(self, ctx, ref):
        d_hat = self.update(ctx.v, ctx.phase != "takeoff" and ctx.height > self.freeze_height)
        return Reference(ref.position, ref.velocity, ref.acceleration - d_hat, ref.jerk,
                         ref.yaw, ref.yaw_rate)

    def after(self, ctx, cmd):
        self.flown(ctx.r, ctx.v, cmd.thrust)

    def executed(self, thrust: float) -> None:
        """The thrust (N) that actually flew the last step (the labelling mode)."""
        if self.flown_from is not None:
            self.flown(*self.flown_from, thrust)

    def follow(self, r: FloatArray, v: FloatArray, thrust: float, active: bool) -> FloatArray:
        """One step of an observer that reads what flew rather than what it commanded (a
        student's features): the last step flew under ``thrust`` (N) from the attitude and
        velocity of the previous call, and the child is now at ``r``, ``v``."""
        self.executed(thrust)
        d_hat = self.update(v, active)
        self.flown_from = (r, v)
        return d_hat


@njit(cache=True)
def _observer_kernel(v_hat: FloatArray, d_hat: FloatArray, a_prev: FloatArray, v: FloatArray,
                     dt: float, gain_v: float, gain_d: float, limit: float) -> None:
    """One Euler step of :class:`DisturbanceObserver` in place, each element's operations
    as NumPy's expressions made them (``gain_v = 2 w dt``, ``gain_d = w^2 dt``)."""
    for i in range(3):
        v_hat[i] += (a_prev[i] + d_hat[i]) * dt
        e = v[i] - v_hat[i]
        v_hat[i] += gain_v * e
        d = d_hat[i] + gain_d * e
        d_hat[i] = -limit if d < -limit else limit if d > limit else d   # NaN stays, as clip


def features_for(cfg: PolicyConfig) -> list[Feature]:
    """The features ``cfg`` switches on, in the order they act."""
    out: list[Any] = []
    if cfg.heave_feedforward:
        out.append(HeaveFeedforward(cfg))
    if cfg.direct_touchdown:
        out.append(DirectTouchdown(cfg))
    if cfg.disturbance_bandwidth > 0.0:
        out.append(DisturbanceObserver(cfg))
    return out
