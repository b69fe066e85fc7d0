"""The reference pipeline's whole step in one compiled call (the active-set generator).

:func:`whole_step` chains, on the observation vector in SI units, what
:meth:`~baselines.reference.ReferencePipeline.step_vector` otherwise does in Python between
its compiled parts: the tracker's step (:func:`~baselines.tracker._track_kernel`), the
landing state machine (:mod:`baselines.machine`) with the land detector's support and
jolt, the choice of the prediction's window, the blind descent's platform velocity and
sink-hold speed, and then :func:`~baselines.fused.fused_step` from the estimate to the
action. The same operations in the same order, so the same actions to the bit
(``tests/test_command.py`` flies whole episodes through it and through the Python step).
It returns to Python (``info``'s code) where Python has more to do: before the filter has
started (:data:`HOVER`), once landed (:data:`LANDED`) and where the generator's weights are
to change before the solve (:data:`~baselines.fused.SWITCH`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, types
from numba.experimental import structref

from aerial_recovery_env import numerics
from aerial_recovery_env.config import GRAVITY
from aerial_recovery_env.kernel_cache import cache_with
from aerial_recovery_env.numerics import py_hypot, py_hypot3, py_pow

from . import command, control, fused, gust, kalman, machine, mission, qp, tracker
from .command import THRUST
from .control import _model_acceleration_kernel
from .fused import (
    ACTIVE,
    CLOSE_PHASE,
    CODE,
    DONE,
    ITERATIONS,
    LAST_THRUST,
    RESTARTED,
    SHIFTED,
    STATUS,
    SYNCED,
    fused_step,
)
from .machine import CLIMB, LAND, TAKEOFF, TRACK
from .mission import ABORT, HOLDING, OFFSET, PHASE
from .qp import RELAXED, SOLVED
from .tally import (
    FAILURES,
    LAST_CODE,
    LAST_ITERATIONS,
    PLAN_ROWS,
    RELAXED_COUNT,
    RESTARTS,
    SOLVES,
    STARTED,
)
from .tracker import FIX_TIME, HAS_RADIO, RADIO_AGE, RADIO_FRESH, _track_kernel

CACHE = cache_with(__file__, command.__file__, control.__file__, fused.__file__,
                   gust.__file__, kalman.__file__, machine.__file__, mission.__file__,
                   qp.__file__, tracker.__file__, numerics.__file__)

HOVER, LANDED, ABORTED = 2, 3, 4
""":func:`whole_step`'s codes (``info``'s first entry) beside :data:`~baselines.fused.DONE`
and :data:`~baselines.fused.SWITCH`: the filter has not started (Python holds the hover);
the land detector counts the child as landed (Python commands the idle); the step flew
and the state machine broke a landing off (Python keeps why)."""

(REST_HEIGHT, LEAD_SPEED, JOLT, RADIO_VELOCITY, HOLD, HEAVE, CLOSE_PHASES, MASS) = range(8)
"""Entries of the pipeline's settings for the kernel (``pp``): the resting height, the lead
speed, whether the jolt detector is set, whether the blind descent flies the radio's
velocity, whether the sink hold is set and counts the heave, whether the tracking weights
may fly, and the nominal mass."""

(BLIND, SINK, SPEED, HEIGHT, WINDOW, SLIDING, EST_V, EST_P) = (0, 1, 2, 3, 4, 5, 6, 9)
"""Entries of ``ws``, what the kernel leaves for Python: whether the descent is blind, its
sink rate, the estimated platform's horizontal speed, the height over it, the window
flown (0: the circling lead, 1: the hover lead), the sink hold's low-passed speed (in and
out), the platform velocity flown (3) and her estimated position (3, for the step's log)."""

WHOLE_LOG = object()
"""What a pipeline keeps as its step's log after a whole step: the log is read from the
step's arrays when asked for (``ReferencePipeline.log``)."""

SLIDING_TIME = 0.1
"""Time constant (s) of the sink hold's low-pass (the pipeline's)."""


@njit(cache=CACHE)
def _radio_velocity(x, st, radio_v, banked, height, lead2, out):
    """:meth:`~baselines.tracker.PlatformTracker.radio_platform_velocity` into ``out``;
    False where there is none."""
    if st[HAS_RADIO] == 0.0 or st[RADIO_AGE] > RADIO_FRESH:
        return False
    age = st[RADIO_AGE]
    for i in range(3):
        out[i] = radio_v[i]
    for i in range(2):
        out[i] += x[2, i] * age
    if banked:
        ax, ay, az = x[2, 0], x[2, 1], x[2, 2] + GRAVITY
        size = math.sqrt(ax * ax + ay * ay + az * az)
        h = height / size
        up0, up1 = h * ax, h * ay
        vx, vy = x[1, 0], x[1, 1]
        speed2 = vx * vx + vy * vy
        w = 0.0 if speed2 <= lead2 else (vx * x[2, 1] - vy * x[2, 0]) / speed2
        out[0] += -w * up1
        out[1] += w * up0
        out[2] += 0.0
    return True


@njit(cache=CACHE)
def whole_step(si, off, fields, t, dt, tags, banked, plat_height, lead2, numbers, x, cov, f, q,
               p0, var_rp, var_rv, floor, per_m, flags, st, radio_v, times, positions,
               rotations, count, mp, ms, js, pp, start_p, windows, ws, params, datum, turn,
               ref, turn_j, guard, gen, drag, state, u_prev, s, u_max, two_p, j_all, wts, lq,
               phi, c_mat, band, model, guess, n_guess, jt_work, r_work, tally, last,
               plan_rows, plan, has_v_hat, cstate, v_hat, d_hat, a_model, obs_drag, law,
               c_mass, min_lift, at_command, cref, action, info):
    """The pipeline's step on the SI observation ``si`` (``off``: the tracker's fields'
    offsets, ``fields``: the position's, velocity's, attitude's and body rate's), the
    tracker's, machine's (``mp``, ``ms``, the jolt meter's ``js``) and
    :func:`~baselines.fused.fused_step`'s arrays; ``windows`` (2, 4, T): the two leads'
    times, halves of their squares, sixths of their cubes and times less the lead."""
    info[:] = 0
    _track_kernel(si, off, t, dt, tags, banked, plat_height, lead2, numbers, x, cov, f, q, p0,
                  var_rp, var_rv, floor, per_m, flags, st, radio_v, times, positions,
                  rotations, count)
    if flags[0] == 0.0:
        info[CODE] = HOVER
        return
    for i in range(3):
        ws[EST_P + i] = x[0, i]
    o_p, o_v, o_r, o_rate = fields[0], fields[1], fields[2], fields[3]
    p = si[o_p:o_p + 3]
    v = si[o_v:o_v + 3]
    r = si[o_r:o_r + 9].reshape((3, 3))
    # the state machine (ReferencePipeline._fly)
    rel_xy = math.hypot(x[0, 0] - p[0], x[0, 1] - p[1])       # (np.hypot's, the C library's)
    height = p[2] - x[0, 2] - pp[REST_HEIGHT]
    since_fix = t - st[FIX_TIME]
    d0, d1, d2 = x[1, 0] - v[0], x[1, 1] - v[1], x[1, 2] - v[2]
    rel_speed = math.sqrt((d0 * d0 + d2 * d2) + d1 * d1)     # norm3's order
    est_std = math.sqrt(machine.py_max(cov[0, 0, 0], cov[1, 0, 0]))
    machine.advance(mp, ms, p, start_p, rel_xy, height, since_fix, rel_speed, est_std)
    phase = ms[PHASE]
    support = math.nan
    if phase == LAND:
        meas2 = 0.0
        if gen[LAST_THRUST] > 0.0:
            meas = np.empty(3)
            _model_acceleration_kernel(r, v, gen[LAST_THRUST] / pp[MASS], drag, meas)
            meas2 = meas[2]
        support = x[2, 2] - meas2
    if pp[JOLT] != 0.0 and phase == LAND:
        jolt = machine.jolt(js, si[o_rate:o_rate + 3])
    else:
        js[:] = 0.0
        jolt = 0.0
    if machine.touchdown(mp, ms, height, x[1, 2] - v[2], support, jolt):
        info[CODE] = LANDED
        return
    phase = ms[PHASE]
    vx, vy = x[1, 0], x[1, 1]
    speed = math.sqrt(vx * vx + vy * vy)                      # norm2's
    w = 0 if speed > pp[LEAD_SPEED] else 1
    # the blind descent's platform velocity and the sink hold's speed (_blind)
    est_v = ws[EST_V:EST_V + 3]
    for i in range(3):
        est_v[i] = x[1, i]
    blind = machine.blind(mp, ms, height)
    if blind and pp[RADIO_VELOCITY] != 0.0:
        _radio_velocity(x, st, radio_v, banked, plat_height, lead2, est_v)
    if pp[HOLD] != 0.0:
        dx, dy = est_v[0] - v[0], est_v[1] - v[1]
        rel = py_hypot3(dx, dy, est_v[2]) if pp[HEAVE] != 0.0 else py_hypot(dx, dy)
        sliding = ws[SLIDING]
        ws[SLIDING] = rel if math.isnan(sliding) else sliding + dt / SLIDING_TIME * (rel - sliding)
    sink = machine.blind_sink_rate(mp, height, ws[SLIDING]) if blind else 0.0
    ws[BLIND], ws[SINK], ws[SPEED], ws[HEIGHT], ws[WINDOW] = blind, sink, speed, height, w
    guard[CLOSE_PHASE] = pp[CLOSE_PHASES] != 0.0 and (phase == TRACK or phase == LAND
                                                      or phase == CLIMB)
    fused_step(0, x, est_v, windows[w, 0], windows[w, 1], windows[w, 2], windows[w, 3], params,
               int(phase), ms[HOLDING] != 0.0, ms[OFFSET], start_p, datum, blind, sink, turn,
               ref, turn_j, guard, p, v, r, gen, drag, state, u_prev, s, u_max, two_p, j_all, wts,
               lq, phi, c_mat, band, model, guess, n_guess, jt_work, r_work,
               plan_rows[:tally[PLAN_ROWS]], plan,
               speed, py_pow(speed, numbers[0]), height, phase == TAKEOFF, has_v_hat, cstate, v_hat,
               d_hat, a_model, obs_drag, law, c_mass, min_lift, at_command, cref, action, info)
    if info[CODE] == DONE:
        gen[LAST_THRUST] = cstate[THRUST]   # the thrust commanded, for the next step
        book(info, tally, last, plan, plan_rows)
        if ms[ABORT] != 0.0:
            info[CODE] = ABORTED


@njit(cache=CACHE)
def book(info, tally, last, plan, plan_rows):
    """:meth:`~baselines.mpc.MPCGenerator.account` on the generator's arrays
    (:attr:`~baselines.mpc.MPCGenerator.tally`, its plan's rows and the solver's
    :attr:`~baselines.condensed.CondensedQP.last`): the solve's outcome counted, the new
    plan kept where it solved, the last one forgotten where the model was restarted or
    resynchronised, or shifted where the fallback flew its next input."""
    status = info[STATUS]
    if info[RESTARTED] != 0:
        tally[RESTARTS] += 1
    if info[SYNCED] != 0 or info[RESTARTED] != 0:
        tally[PLAN_ROWS] = 0
    tally[STARTED] = 1
    last[0], last[1], last[2] = status, info[ITERATIONS], info[ACTIVE]
    tally[SOLVES] += 1
    tally[LAST_CODE], tally[LAST_ITERATIONS] = status, info[ITERATIONS]
    ok = True
    if status == RELAXED:
        tally[RELAXED_COUNT] += 1
    elif status != SOLVED:
        tally[FAILURES] += 1
        ok = False
    if ok:
        plan_rows[:, :] = plan
        tally[PLAN_ROWS] = plan.shape[0]
    elif info[SHIFTED] != 0:
        rows = tally[PLAN_ROWS]
        for k in range(rows - 1):
            plan_rows[k, :] = plan_rows[k + 1]
        tally[PLAN_ROWS] = rows - 1


PACKED = ("si", "off", "fields", "dt", "tags", "banked", "plat_height", "lead2", "numbers", "x",
          "cov", "f", "q", "p0", "var_rp", "var_rv", "floor", "per_m", "flags", "track_state",
          "radio_v", "times", "positions", "rotations", "count", "mp", "ms", "js", "pp", "start_p",
          "windows", "ws", "params", "datum", "turn", "turn_j", "guard", "gen", "drag", "state",
          "u_prev", "s", "u_max", "two_p", "j_all", "wts", "lq", "phi", "c_mat", "band", "model",
          "guess", "n_guess", "jt_work", "r_work", "cstate", "obs_drag", "law", "cref", "info",
          "ref", "tally", "last", "plan_rows", "plan", "v_hat", "d_hat", "a_model")
""":func:`whole_step`'s arguments that stay the same array from step to step (until the
pipeline's reset, a change of the generator's weights or a step in Python), held in one
:class:`Pack` and handed to the kernel as one argument: Numba's dispatcher checks and
unboxes each argument of a call (a kernel of 60 array arguments cost 2.3 us a call to
dispatch on this machine, one structref argument 0.6 us), and the pipeline's whole step
came down from 0.037-0.038 to 0.035 ms with it (``benchmarks/pipeline.py``, two runs each)."""


@structref.register
class PackType(types.StructRef):
    """Numba's type of a :class:`Pack`."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Pack(structref.StructRefProxy):
    """The arrays of :data:`PACKED` as one object for the kernels (made by :func:`pack`)."""


structref.define_proxy(Pack, PackType, list(PACKED))


@njit(cache=CACHE)
def pack(si, off, fields, dt, tags, banked, plat_height, lead2, numbers, x, cov, f, q, p0, var_rp,
         var_rv, floor, per_m, flags, track_state, radio_v, times, positions, rotations, count,
         mp, ms, js, pp, start_p, windows, ws, params, datum, turn, turn_j, guard, gen, drag, state,
         u_prev, s, u_max, two_p, j_all, wts, lq, phi, c_mat, band, model, guess, n_guess,
         jt_work, r_work, cstate, obs_drag, law, cref, info, ref, tally, last, plan_rows, plan,
         v_hat, d_hat, a_model):
    """A :class:`Pack` of :data:`PACKED` (compiled, so that it is cached: the proxy's own
    constructor compiles at each start)."""
    return Pack(si, off, fields, dt, tags, banked, plat_height, lead2, numbers, x, cov, f, q, p0,
                var_rp, var_rv, floor, per_m, flags, track_state, radio_v, times, positions,
                rotations, count, mp, ms, js, pp, start_p, windows, ws, params, datum, turn,
                turn_j, guard, gen, drag, state, u_prev, s, u_max, two_p, j_all, wts, lq, phi,
                c_mat, band, model, guess, n_guess, jt_work, r_work, cstate, obs_drag, law, cref,
                info, ref, tally, last, plan_rows, plan, v_hat, d_hat, a_model)


@njit(cache=CACHE)
def packed_step(pk, obs, scale, t, has_v_hat, c_mass, min_lift, at_command, action):
    """:func:`whole_step` on the observation vector ``obs`` (float32, each entry widened
    exactly as NumPy widens it, or float64) times ``scale`` (in SI
    units, into the pack's ``si``: ``ObsLayout.si``'s product, or ones for a vector in SI
    units already) with the arrays of a :class:`Pack`; the action into ``action``."""
    si = pk.si
    for i in range(si.shape[0]):
        si[i] = obs[i] * scale[i]
    whole_step(si, pk.off, pk.fields, t, pk.dt, pk.tags, pk.banked, pk.plat_height, pk.lead2,
               pk.numbers, pk.x, pk.cov, pk.f, pk.q, pk.p0, pk.var_rp, pk.var_rv, pk.floor,
               pk.per_m, pk.flags, pk.track_state, pk.radio_v, pk.times, pk.positions,
               pk.rotations, pk.count, pk.mp, pk.ms, pk.js, pk.pp, pk.start_p, pk.windows,
               pk.ws, pk.params, pk.datum, pk.turn, pk.ref, pk.turn_j, pk.guard, pk.gen,
               pk.drag, pk.state, pk.u_prev, pk.s, pk.u_max, pk.two_p, pk.j_all, pk.wts,
               pk.lq, pk.phi, pk.c_mat, pk.band, pk.model, pk.guess, pk.n_guess,
               pk.jt_work, pk.r_work, pk.tally, pk.last, pk.plan_rows, pk.plan, has_v_hat,
               pk.cstate, pk.v_hat, pk.d_hat, pk.a_model, pk.obs_drag, pk.law, c_mass,
               min_lift, at_command, pk.cref, action, pk.info)


class WholeSettings:
    """What :func:`whole_step` reads of a pipeline's settings, packed once: the machine's
    (:func:`baselines.machine.params`), the pipeline's own (``pp``) and the two leads'
    windows stacked, and the array ``ws`` it leaves its values in."""

    def __init__(self, cfg: Any, windows: list[tuple]) -> None:
        self.mp = machine.params(cfg)
        pp = np.zeros(MASS + 1)
        pp[REST_HEIGHT], pp[LEAD_SPEED] = cfg.rest_height, cfg.lead_speed
        pp[JOLT] = cfg.land_detect_jolt is not None
        pp[RADIO_VELOCITY], pp[HOLD] = cfg.blind_radio_velocity, cfg.sink_hold_speed > 0.0
        pp[HEAVE], pp[CLOSE_PHASES] = cfg.sink_hold_heave, cfg.track_q is not None
        pp[MASS] = cfg.mass
        self.pp = pp
        self.windows = np.stack([np.stack([w[0], *w[1], w[2]]) for w in windows])
        self.ws = np.zeros(EST_P + 3)
