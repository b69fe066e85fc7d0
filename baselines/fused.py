"""The reference pipeline's step after its state machine in one compiled call.

:func:`fused_step` chains, for the active-set generator, what
:meth:`~baselines.reference.ReferencePipeline._compiled_step` otherwise does in three calls
and the Python between them: :func:`~baselines.command.plan_step` (the reference over the
horizon), the tracking guard and the generator's horizontal restart
(:meth:`~baselines.mpc.MPCGenerator.restart_if_off`, :class:`~baselines.mission.TrackGuard`),
the generator's step (:meth:`~baselines.mpc.MPCGenerator.step`: the resynchronisation, the
solve, the fallback on the last good plan) and :func:`~baselines.command.command_step`.
The same operations in the same order, so the same actions to the bit
(``tests/test_command.py``). Where the tracking weights are to change, the call returns
before the solve (:data:`SWITCH`): the pipeline refactors the problem in Python
(:meth:`~baselines.mpc.MPCGenerator.set_weights`) and calls again from the solve on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from aerial_recovery_env import numerics
from aerial_recovery_env.kernel_cache import cache_with
from aerial_recovery_env.numerics import py_hypot

from . import command, control, gust, kalman, qp
from .command import CompiledStep, command_step, plan_step
from .control import _model_acceleration_kernel
from .mission import PHASES
from .mpc import MPCGenerator
from .qp import RELAXED, SOLVED, _advance_kernel, generator_step

CACHE = cache_with(__file__, command.__file__, control.__file__, gust.__file__,
                   kalman.__file__, qp.__file__, numerics.__file__)

DONE, SWITCH = 0, 1
""":func:`fused_step`'s codes: the action is written; the weights must change first."""

(CODE, STATUS, ITERATIONS, ACTIVE, SYNCED, RESTARTED, SHIFTED, CLOSE) = range(8)
"""Entries of ``info`` (int64), what the pipeline's Python accounts for after the call: the
code, the solve's status, iterations and active bounds, whether the model was
resynchronised on the vehicle or restarted on the reference (its last plan then
forgotten), whether the fallback shifted the last plan, and whether the tracking weights
fly."""

(CLOSE_PHASE, HAS_GUARD, ARMED, TRIPPED, CLOSE_WEIGHTS, GUARD_LIMIT, RESYNC_LIMIT) = range(7)
"""Entries of ``guard``: whether the phase may fly the tracking weights, whether a guard is
set, its armed and tripped flags (in and out), whether the tracking weights fly (in), the
guard's limit and the restart's (``track_resync``; NaN: none) (m)."""

(RESYNC, ANCHOR, V_MAX, A_MAX, AHEAD, TOL, MAX_ITER, STARTED, JERK_REF, LAST_THRUST,
 MASS, Z_PLAN) = range(12)
"""Entries of ``gen``: the generator's resynchronisation and anchor distances (m; NaN: no
anchor), its speed and acceleration bounds, its horizon's length (s), the solver's
tolerance and iteration limit, whether the model has started (in and out), whether the
input cost reads the turn's jerk, the last thrust commanded (N), the nominal mass (kg)
and the height planned over (m; stage 0 leaves it for stage 1)."""


@njit(cache=CACHE)
def _clip(x, bound):
    """``np.clip(x, -bound, bound)`` of one float (NaN passes)."""
    return -bound if x < -bound else bound if x > bound else x


@njit(cache=CACHE)
def fused_step(stage, x, est_v, taus, half, sixth, ahead, params, phase, holding, offset,
               start_p, datum, blind, sink, turn, ref, turn_j, guard, p, v, r, gen, drag,
               state, u_prev, s, u_max, two_p, j_all, wts, lq, phi, c_mat, band, model,
               guess, n_guess, jt_work, r_work, plan_prev, plan, speed, speed2, height,
               takeoff, has_v_hat, cstate, v_hat, d_hat, a_model, obs_drag, law, c_mass,
               min_lift, at_command, cref, action, info):
    """The step from the platform's estimate to the action (``stage`` 0), or from the solve
    on (``stage`` 1, after :data:`SWITCH`); ``info`` says what happened. The arguments are
    :func:`~baselines.command.plan_step`'s, :func:`~baselines.command.command_step`'s and
    the generator's state and problem (``plan_prev``: its last good plan, (0, 3) where it
    has none; ``plan``: scratch for the new one)."""
    dt = params[1]
    if stage == 0:
        info[:] = 0
        z_plan = plan_step(x, est_v, taus, half, sixth, ahead, params, phase, holding, offset,
                           start_p, datum, blind, sink, state[2, 0], turn, ref, turn_j)
        gen[Z_PLAN] = z_plan
        close = guard[CLOSE_PHASE] != 0.0
        if close and guard[HAS_GUARD] != 0.0:
            limit = guard[RESYNC_LIMIT] if guard[ARMED] != 0.0 else math.nan
            gap = _restart_if_off(ref, limit, dt, turn, turn_j, p, gen, state, u_prev, u_max,
                                  info)
            if gap < guard[GUARD_LIMIT] / 3.0:
                guard[ARMED], guard[TRIPPED] = 1.0, 0.0
            elif guard[ARMED] != 0.0 and gap > guard[GUARD_LIMIT]:
                guard[TRIPPED] = 1.0
            close = guard[TRIPPED] == 0.0
        else:
            guard[ARMED], guard[TRIPPED] = 0.0, 0.0
        info[CLOSE] = 1 if close else 0
        if close != (guard[CLOSE_WEIGHTS] != 0.0):
            info[CODE] = SWITCH
            return
    z_plan = gen[Z_PLAN]
    info[CODE] = DONE
    # MPCGenerator.step: resynchronise (or anchor) the model on the vehicle, then solve
    d0, d1, d2 = state[0, 0] - p[0], state[1, 0] - p[1], state[2, 0] - p[2]
    gap = math.sqrt((d0 * d0 + d2 * d2) + d1 * d1)      # norm3's order
    if gen[STARTED] == 0.0 or gap > gen[RESYNC]:
        meas = np.zeros(3)
        if gen[LAST_THRUST] > 0.0 and not takeoff:
            _model_acceleration_kernel(r, v, gen[LAST_THRUST] / gen[MASS], drag, meas)
        for i in range(3):
            state[i, 0] = p[i]
            state[i, 1] = _clip(v[i], gen[V_MAX])
            state[i, 2] = _clip(meas[i], gen[A_MAX])
            u_prev[i] = 0.0
        gen[STARTED] = 1.0
        info[SYNCED] = 1
    elif not math.isnan(gen[ANCHOR]) and gap > gen[ANCHOR]:
        for i in range(3):
            state[i, 0] = p[i]
            state[i, 1] = _clip(v[i], gen[V_MAX])
    jerk_term = np.zeros(3)
    if gen[JERK_REF] != 0.0 and turn:
        for i in range(3):
            jerk_term[i] = two_p[i] * turn_j[i]
    x_next = np.empty((3, 3))
    u_next = np.empty(3)
    status, iterations, active = generator_step(
        j_all, wts, lq, phi, c_mat, band, model, state, ref[0], ref[1], ref[2], u_prev,
        u_max, s, gen[V_MAX], gen[A_MAX], gen[TOL], int(gen[MAX_ITER]), plan, guess, n_guess,
        jt_work, r_work, jerk_term, x_next, u_next)
    info[STATUS], info[ITERATIONS], info[ACTIVE] = status, iterations, active
    if not (status == SOLVED or status == RELAXED):
        # the last good plan, shifted (never a failed solution), or the jerk held
        if plan_prev.shape[0] > 1 and info[SYNCED] == 0 and info[RESTARTED] == 0:
            u = plan_prev[1].copy()
            info[SHIFTED] = 1
        else:
            u = u_prev.copy()
        _advance_kernel(state, u_prev, u, s, u_max, gen[V_MAX], gen[A_MAX], model[:3],
                        model[3], x_next, u_next)
    state[:] = x_next
    u_prev[:] = u_next
    command_step(x_next[:, 0], x_next[:, 1], x_next[:, 2], u_next, p, v, r, x[0], est_v, x[2],
                 speed, speed2, height, takeoff, blind, z_plan, sink, has_v_hat, params,
                 cstate, v_hat, d_hat, a_model, obs_drag, law, c_mass, min_lift, at_command,
                 cref, action)


@njit(cache=CACHE)
def _restart_if_off(ref, limit, dt, turn, turn_j, vehicle, gen, state, u_prev, u_max, info):
    """:meth:`~baselines.mpc.MPCGenerator.restart_if_off` on the reference's first point
    (``limit`` NaN: never restart); the gap (m)."""
    position, velocity, acceleration = ref[0, 0], ref[1, 0], ref[2, 0]
    ex = state[0, 0] + dt * state[0, 1] - position[0]
    ey = state[1, 0] + dt * state[1, 1] - position[1]
    gap = py_hypot(ex, ey)
    if math.isnan(limit):
        return gap
    ahead = gen[AHEAD]
    if py_hypot(ex + ahead * (state[0, 1] - velocity[0]),
                ey + ahead * (state[1, 1] - velocity[1])) <= limit and gap <= limit:
        return gap
    if py_hypot(vehicle[0] - position[0], vehicle[1] - position[1]) > 0.5 * gen[RESYNC]:
        return gap
    for i in range(2):
        state[i, 0] = position[i] - dt * velocity[i]
        state[i, 1] = _clip(velocity[i], gen[V_MAX])
        state[i, 2] = _clip(acceleration[i], gen[A_MAX])
        u_prev[i] = 0.0 if not turn else _clip(turn_j[i], u_max[i])
    info[RESTARTED] = 1
    return 0.0


class FusedStep:
    """:func:`fused_step` for one pipeline whose generator is the active-set one: the
    generator's settings packed once; each call hands the kernel the pipeline's state and
    books what it did (:meth:`~baselines.mpc.MPCGenerator.account`)."""

    def __init__(self, cfg: Any, compiled: CompiledStep, mpc: MPCGenerator) -> None:
        self.compiled, self.mpc = compiled, mpc
        c = mpc.cfg
        gen = np.zeros(Z_PLAN + 1)
        gen[RESYNC], gen[V_MAX], gen[A_MAX] = c.resync_distance, c.v_max, c.a_max
        gen[ANCHOR] = math.nan if c.anchor_distance is None else c.anchor_distance
        gen[AHEAD], gen[TOL], gen[MAX_ITER] = c.horizon * c.dt, c.active_set_tol, c.max_iter
        gen[JERK_REF], gen[MASS] = c.jerk_reference, cfg.mass
        self.gen = gen
        self.drag = np.asarray(cfg.drag, dtype=float)
        self.guard = np.zeros(RESYNC_LIMIT + 1)
        self.guard[HAS_GUARD] = cfg.track_guard is not None
        self.guard[GUARD_LIMIT] = cfg.track_guard or 0.0
        self.guard[RESYNC_LIMIT] = math.nan if cfg.track_resync is None else cfg.track_resync
        self.close_phases = cfg.track_q is not None
        self.info = np.zeros(CLOSE + 1, dtype=np.int64)
        self.no_plan = np.zeros((0, 3))
        """The last plan where the generator has none."""
        self.ref_p = np.zeros((0, 3))
        self.solved = False

    @classmethod
    def of(cls, cfg: Any, compiled: CompiledStep | None, mpc: MPCGenerator) -> FusedStep | None:
        """None where there is no compiled step or the generator is not the active-set one."""
        if compiled is None or mpc.problem() is None:
            return None
        return cls(cfg, compiled, mpc)

    def __call__(self, x: np.ndarray, est_v: np.ndarray, window: tuple, phase: str,
                 holding: bool, offset: float, start_p: np.ndarray, blind: bool, sink: float,
                 p: np.ndarray, v: np.ndarray, r: np.ndarray, speed: float, height: float,
                 guard: Any, last_thrust: float, close_weights: bool, yaw: float,
                 switch: Callable[[bool], None]) -> np.ndarray:
        """The action; ``guard``: the pipeline's :class:`~baselines.mission.TrackGuard`
        (its flags read and written back); ``switch(close)``: the pipeline's change of
        weights, called where they are to change before the solve."""
        work = self.enter(guard, last_thrust, close_weights, yaw)
        self.guard[CLOSE_PHASE] = self.close_phases and phase in ("track", "land", "climb")
        stage = 0
        while True:
            self.run(stage, work, x, est_v, window, PHASES.index(phase), holding, offset,
                     start_p, blind, sink, p, v, r, speed, height)
            if self.info[CODE] != SWITCH:
                break
            switch(bool(self.info[CLOSE]))
            stage = 1
        self.leave(guard, r, v, work)
        return work[2]

    def enter(self, guard: Any, last_thrust: float, close_weights: bool, yaw: float) -> tuple:
        """Before a step: the pipeline's guard flags, weights and thrust into the kernel's
        arrays, the features' state in (:meth:`~baselines.command.CompiledStep.hand_in`), and
        the step's own arrays: the reference, the plan, the action, the observer's arrays
        and the heave datum."""
        cs, g, gen = self.compiled, self.guard, self.gen
        g[ARMED], g[TRIPPED], g[CLOSE_WEIGHTS] = guard.armed, guard.tripped, close_weights
        gen[STARTED], gen[LAST_THRUST] = self.mpc.started, last_thrust
        t = self.mpc.cfg.horizon
        return (np.empty((3, t, 3)), np.zeros((t, 3)), np.empty(4, dtype=np.float32),
                *cs.hand_in(yaw), cs.datum)

    def run(self, stage: int, work: tuple, x: np.ndarray, est_v: np.ndarray, window: tuple,
            phase: int, holding: bool, offset: float, start_p: np.ndarray, blind: bool,
            sink: float, p: np.ndarray, v: np.ndarray, r: np.ndarray, speed: float,
            height: float) -> None:
        """:func:`fused_step` from ``stage`` (``phase``: its index in :data:`PHASES`); what it
        did is in :attr:`info`."""
        cs, mpc = self.compiled, self.mpc
        ref, plan, action, has, v_hat, d_hat, a_model, datum = work
        taus, (half, sixth), ahead = window
        (j_all, wts, lq, phi, c_mat, band, model, guess, n_guess, jt_work, r_work, two_p,
         s, u_max, plan_prev) = mpc.problem()
        c = cs.controller
        fused_step(stage, x, est_v, taus, half, sixth, ahead, cs.params, phase, holding, offset,
                   start_p, datum, blind, sink, cs.turn, ref, cs.turn_j, self.guard, p, v, r,
                   self.gen, self.drag, mpc.state, mpc.u_prev, s, u_max, two_p, j_all, wts,
                   lq, phi, c_mat, band, model, guess, n_guess, jt_work, r_work,
                   self.no_plan if plan_prev is None else plan_prev, plan, speed, speed**2,
                   height, phase == PHASES.index("takeoff"), has, cs.state, v_hat, d_hat,
                   a_model, cs.obs_drag, c.law, float(c.mass), c.min_lift, c.drag_at_command,
                   cs.ref, action, self.info)

    def leave(self, guard: Any, r: np.ndarray, v: np.ndarray, work: tuple) -> None:
        """After a step that flew: the guard's flags and the observer's attitude and
        velocity back, and the solve booked (:meth:`book`)."""
        cs = self.compiled
        guard.armed, guard.tripped = self.guard_flags()
        cs.hand_back(r, v)
        self.book(work)

    def guard_flags(self) -> tuple[bool, bool]:
        """The tracking guard's armed and tripped flags as the kernel left them."""
        return bool(self.guard[ARMED]), bool(self.guard[TRIPPED])

    def book(self, work: tuple) -> None:
        """The step's solve booked (:meth:`~baselines.mpc.MPCGenerator.account`), its
        reference and outcome kept for the log."""
        info = self.info
        ref, plan = work[0], work[1]
        self.mpc.account(int(info[STATUS]), int(info[ITERATIONS]), int(info[ACTIVE]), plan,
                         bool(info[SYNCED] or info[RESTARTED]), bool(info[SHIFTED]),
                         bool(info[RESTARTED]))
        self.ref_p = ref[0]
        """The reference's positions over the horizon at the last step."""
        self.solved = self.flew()
        """Whether the last step's solve flew."""

    def flew(self) -> bool:
        """Whether the last step's solve flew (its plan, not the fallback)."""
        return bool(self.info[STATUS] == SOLVED or self.info[STATUS] == RELAXED)
