"""The end of the reference pipeline's step in one compiled call.

From the generator's output to the action, :class:`~baselines.reference.ReferencePipeline`
does what this kernel does for the usual configuration (an SE(3) controller, no lead of
the commands in flight, any of the three gust features): the yaw reference, the features'
``shape`` and ``correct`` hooks (:mod:`baselines.gust`), the SE(3) law, the disturbance
observer's record of the command, and the action's encoding. It is the same arithmetic,
operation by operation in the same order, as the Python it stands for (each piece calls
the kernel that piece calls, or writes out the NumPy expression element by element), so
the actions are the same to the bit: ``tests/test_command.py`` flies whole episodes both
ways. Where the configuration is another, the pipeline runs the Python hooks.

The features' state lives in their own arrays (the disturbance observer's velocity and
disturbance estimates and its model acceleration, the direct touchdown's blend time is
handed in and out), so that either path can take over from the other at any step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from aerial_recovery_env import numerics
from aerial_recovery_env.kernel_cache import cache_with
from aerial_recovery_env.numerics import py_pow

from . import control, gust, kalman
from .control import SE3Controller, _model_acceleration_kernel, _se3_kernel
from .gust import DirectTouchdown, DisturbanceObserver, HeaveFeedforward, _observer_kernel
from .kalman import _window_kernel
from .mission import PHASES, blind_sink_rate

CACHE = cache_with(__file__, control.__file__, gust.__file__, kalman.__file__,
                   numerics.__file__)

HEAVE, DIRECT, OBSERVER = 1, 2, 4
"""The feature bits of :data:`FLAGS` (``params``' last entry)."""

(LEAD_SPEED, DT, BLEND, FREEZE, GAIN_V, GAIN_D, LIMIT, OBS_MASS, MAX_THRUST, RATE_X, RATE_Y,
 RATE_Z, LEAD_SPEED2, TWO, REST_HEIGHT, FINAL_HEIGHT, DESCENT, FINAL_DESCENT, TOUCHDOWN,
 TAKEOFF_HEIGHT, FLAGS) = range(21)
"""Entries of the kernels' ``params``: the lead speed (m/s), the control step (s), the direct
touchdown's blend (s), the observer's freeze height (m), its gains ``2 w dt`` and ``w^2 dt``,
its bound (m/s^2), the nominal mass (kg) its model reads, the action's full thrust (N) and
body rates (rad/s), the lead speed squared (as CPython's ``**`` gives it), 2 (the exponent
:func:`~aerial_recovery_env.numerics.py_pow` reads), the mission's resting height, final
height (m), descent rates (m/s), touchdown target and take-off height (m), and the features
present."""

TAKEOFF, LAND = PHASES.index("takeoff"), PHASES.index("land")

YAW, YAW_RATE, DIRECT_TIME, THRUST = range(4)
"""Entries of ``state``: the yaw reference (rad, kept from step to step), its rate (rad/s, out),
the direct touchdown's time below the blind height (s, in and out) and the thrust commanded
(N, out)."""


@njit(cache=CACHE)
def plan_step(x, est_v, taus, half, sixth, ahead, params, phase, holding, offset, start_p,
              datum, blind, sink, gen_z, turn, ref, turn_j):
    """The reference the generator chases over its horizon into ``ref`` (3, T, 3: position,
    velocity, acceleration at each step of the window), and the turn's jerk into
    ``turn_j`` where ``turn`` is set: what the pipeline's step does from the platform's
    estimate to the generator's call. Returns the height the generator plans over.

    ``x`` (4, 3): the filter's state; ``est_v``: its velocity as the blind descent reads it;
    ``taus``, ``half``, ``sixth``: the window's times and their powers, ``ahead`` the
    times less the lead; ``phase``, ``holding``, ``offset``: the mission's; ``start_p``:
    where the flight started; ``datum`` (2,): whether the heave feedforward's datum is set
    and the datum (set here at its first step); ``blind``, ``sink``: the blind descent and
    its sink rate; ``gen_z``: the generator's model height."""
    _window_kernel(x[0], x[1], x[2], x[3], taus, half, sixth, ref)
    t = taus.shape[0]
    z_plan, vz_plan = x[0, 2], est_v[2]
    if int(params[FLAGS]) & HEAVE:
        if datum[0] == 0.0:
            datum[0], datum[1] = 1.0, x[0, 2]
        for k in range(t):
            ref[0, k, 2] = datum[1]
            ref[1, k, 2] = 0.0
            ref[2, k, 2] = 0.0
        z_plan, vz_plan = datum[1], 0.0
    # the height offset over the horizon (Mission.offset_profile), then its rate
    landing = phase == LAND and not holding
    rest = params[REST_HEIGHT]
    if landing:
        fh, rate, final = params[FINAL_HEIGHT], params[DESCENT], params[FINAL_DESCENT]
        t_fast = max(0.0, offset - fh) / rate
        for k in range(t):
            tau = ahead[k]
            prof = offset - rate * tau if tau < t_fast else min(offset, fh) - final * (
                tau - t_fast)
            ref[0, k, 2] += rest + max(prof, params[TOUCHDOWN])
    else:
        for k in range(t):
            ref[0, k, 2] += rest + offset
    if phase == TAKEOFF:
        top = max(ref[0, 0, 2], start_p[2] + params[TAKEOFF_HEIGHT])
        for k in range(t):
            for i in range(2):
                ref[0, k, i] = start_p[i]
                ref[1, k, i] = 0.0
                ref[2, k, i] = 0.0
            ref[0, k, 2] = top
    rate_z = 0.0   # Mission.offset_rate (a + 0.0, as NumPy's, turns a -0.0 into 0.0)
    if landing and offset > params[TOUCHDOWN]:
        rate_z = -(params[DESCENT] if offset > params[FINAL_HEIGHT] else params[FINAL_DESCENT])
    for k in range(t):
        ref[1, k, 2] += rate_z
    if blind:
        total = 0.0
        for k in range(t):
            ref[1, k, 2] = vz_plan - sink
            ref[2, k, 2] = 0.0
            total += ref[1, k, 2]
            ref[0, k, 2] = gen_z + total * params[DT]
    if turn:
        vx, vy = x[1, 0], x[1, 1]
        speed2 = vx * vx + vy * vy
        w = 0.0 if speed2 <= params[LEAD_SPEED2] else (vx * x[2, 1] - vy * x[2, 0]) / speed2
        w2 = py_pow(w, params[TWO])
        turn_j[0] = -w2 * x[1, 0]
        turn_j[1] = -w2 * x[1, 1]
        turn_j[2] = 0.0
    return z_plan


@njit(cache=CACHE)
def command_step(gen_p, gen_v, gen_a, jerk, p, v, r, est_p, est_v, a, speed, speed2, height,
                 takeoff, blind, z_plan, sink, has_v_hat, params, state, v_hat, d_hat, a_model,
                 obs_drag, law, mass, min_lift, at_command, ref, action):
    """The pipeline's step from the generator's output (its model's next position,
    velocity, acceleration and jerk) to the action (float32, into ``action``); the
    tracking reference it flew into ``ref`` (rows position, velocity, acceleration, jerk).

    ``p``, ``v``, ``r``: the child's state; ``est_p``, ``est_v``, ``a``: the platform's
    estimate (``est_v`` as the blind descent reads it); ``speed``: the estimated horizontal
    speed, and ``speed2`` its square as CPython's ``speed**2`` gives it (the C library's
    ``pow``, which is not always ``speed * speed``: LLVM would make it that); ``height``:
    over the platform's resting height; ``takeoff``, ``blind``: the mission's phase;
    ``z_plan``: the height the generator planned over; ``sink``: the blind descent's sink
    rate (read only there); ``has_v_hat``: whether the observer has a velocity estimate
    yet (``v_hat`` is written either way). ``law`` (4, 3): the SE(3) controller's drag and
    its position, velocity and attitude gains; ``mass``, ``min_lift``, ``at_command``: its
    other settings."""
    flags = int(params[FLAGS])
    if speed > params[LEAD_SPEED]:
        state[YAW] = math.atan2(est_v[1], est_v[0])
        state[YAW_RATE] = (est_v[0] * a[1] - est_v[1] * a[0]) / max(speed2, 1e-6)
    else:
        state[YAW_RATE] = 0.0
    for i in range(3):
        ref[0, i] = gen_p[i]
        ref[1, i] = gen_v[i]
        ref[2, i] = gen_a[i]
        ref[3, i] = jerk[i]
    if flags & HEAVE and not takeoff:
        # the generator planned over the datum ``z_plan``: the platform's height and heave
        # go back in (NumPy's sum with [0, 0, dz]: x + 0.0 turns a -0.0 into 0.0)
        ref[0, 0] += 0.0
        ref[0, 1] += 0.0
        ref[0, 2] += est_p[2] - z_plan
        ref[1, 0] += 0.0
        ref[1, 1] += 0.0
        ref[1, 2] += est_v[2]
    if flags & DIRECT:
        if not blind:
            state[DIRECT_TIME] = 0.0
        else:
            state[DIRECT_TIME] += params[DT]
            blend = params[BLEND]
            w = min(1.0, state[DIRECT_TIME] / blend) if blend > 0 else 1.0
            for i in range(2):
                ref[0, i] += w * (est_p[i] - ref[0, i])
                ref[1, i] += w * (est_v[i] - ref[1, i])
                ref[2, i] += w * (a[i] - ref[2, i])
            ref[0, 2] = p[2]
            ref[1, 2] = est_v[2] - sink
            ref[2, 2] = 0.0
    if flags & OBSERVER:
        if has_v_hat and (not takeoff and height > params[FREEZE]):
            _observer_kernel(v_hat, d_hat, a_model, v, params[DT], params[GAIN_V],
                             params[GAIN_D], params[LIMIT])
        else:
            for i in range(3):
                v_hat[i] = v[i]
        for i in range(3):
            ref[2, i] = ref[2, i] - d_hat[i]
    out = np.empty(4)
    _se3_kernel(p, v, r, ref[0], ref[1], ref[2], ref[3], state[YAW], state[YAW_RATE],
                law[0], law[1], law[2], law[3], mass, min_lift, at_command, out)
    thrust = out[0]
    state[THRUST] = thrust
    if flags & OBSERVER:
        _model_acceleration_kernel(r, v, thrust / params[OBS_MASS], obs_drag, a_model)
    units = (2.0 * thrust / params[MAX_THRUST] - 1.0, out[1] / params[RATE_X],
             out[2] / params[RATE_Y], out[3] / params[RATE_Z])
    for i in range(4):
        x = units[i]
        action[i] = np.float32(-1.0 if x < -1.0 else 1.0 if x > 1.0 else x)



class CompiledStep:
    """:func:`plan_step` and :func:`command_step` for one pipeline: its settings packed
    once, the features' state handed in and out. Build it with :meth:`of`, which gives None
    where the pipeline's configuration is not the one the kernels cover (another
    controller, commands in flight to lead, a feature of another kind)."""

    def __init__(self, cfg: Any, controller: SE3Controller, features: list) -> None:
        self.controller = controller
        kinds = {type(f): f for f in features}
        self.heave: HeaveFeedforward | None = kinds.get(HeaveFeedforward)
        self.direct: DirectTouchdown | None = kinds.get(DirectTouchdown)
        self.observer: DisturbanceObserver | None = kinds.get(DisturbanceObserver)
        self.cfg = cfg
        params = np.zeros(FLAGS + 1)
        params[LEAD_SPEED] = cfg.lead_speed
        params[DT] = 1.0 / cfg.control_hz
        params[MAX_THRUST] = cfg.max_thrust
        params[RATE_X:RATE_Z + 1] = cfg.max_body_rate
        params[LEAD_SPEED2] = cfg.lead_speed**2
        params[TWO] = 2.0
        params[REST_HEIGHT], params[FINAL_HEIGHT] = cfg.rest_height, cfg.final_height
        params[DESCENT], params[FINAL_DESCENT] = cfg.descent_rate, cfg.final_descent_rate
        params[TOUCHDOWN], params[TAKEOFF_HEIGHT] = cfg.touchdown_target, cfg.takeoff_height
        self.turn = cfg.mpc.jerk_reference or cfg.track_resync is not None
        """Whether the generator reads the turn's jerk."""
        self.datum = np.zeros(2)
        self.turn_j = np.zeros(3)
        flags = HEAVE if HeaveFeedforward in kinds else 0
        if self.direct is not None:
            flags |= DIRECT
            params[BLEND] = self.direct.blend
        self.obs_drag = np.zeros(3)
        ob = self.observer
        if ob is not None:
            flags |= OBSERVER
            # the gains as the observer's own update computes them
            params[GAIN_V], params[GAIN_D] = 2.0 * ob.w * ob.dt, ob.w * ob.w * ob.dt
            params[FREEZE], params[LIMIT], params[OBS_MASS] = (ob.freeze_height,
                                                               float(ob.limit), ob.mass)
            self.obs_drag = np.asarray(ob.drag, dtype=float)
        params[FLAGS] = flags
        self.params = params
        self.state = np.zeros(THRUST + 1)
        # the features' state where the kernels keep it: the Python reads the same numbers
        if self.direct is not None:
            self.direct.bind(self.state[DIRECT_TIME:DIRECT_TIME + 1])
        if self.heave is not None:
            self.heave.bind(self.datum)
        self.ref = np.empty((4, 3))
        """The reference the last step tracked: position, velocity, acceleration, jerk."""
        self.spare = np.zeros(3)
        """The observer's arrays where there is none."""

    @classmethod
    def of(cls, cfg: Any, controller: Any, features: list, flight: Any) -> CompiledStep | None:
        if type(controller) is not SE3Controller or flight is not None:
            return None
        kinds = [type(f) for f in features]
        if len(set(kinds)) != len(kinds) or not set(kinds) <= {HeaveFeedforward,
                                                               DirectTouchdown,
                                                               DisturbanceObserver}:
            return None
        return cls(cfg, controller, features)

    def plan(self, x: np.ndarray, est_v: np.ndarray, window: tuple, phase: str,
             holding: bool, offset: float, start_p: np.ndarray, blind: bool, sink: float,
             gen_z: float) -> tuple[np.ndarray, float, np.ndarray | None]:
        """:func:`plan_step`: the reference over the horizon (3, T, 3), the height planned
        over and the turn's jerk (None where the generator does not read it)."""
        taus, (half, sixth), ahead = window
        ref = np.empty((3, taus.shape[0], 3))
        z_plan = plan_step(x, est_v, taus, half, sixth, ahead, self.params, PHASES.index(phase),
                           holding, offset, start_p, self.datum, blind, sink, gen_z,
                           self.turn, ref, self.turn_j)
        return ref, z_plan, self.turn_j.copy() if self.turn else None

    def command(self, out: Any, p: np.ndarray, v: np.ndarray, r: np.ndarray,
                est_p: np.ndarray, est_v: np.ndarray, a: np.ndarray, speed: float,
                height: float, takeoff: bool, blind: bool, z_plan: float, sliding: float,
                yaw: float) -> np.ndarray:
        """:func:`command_step`: the action for the generator's output ``out``;
        :attr:`state` holds the yaw, its rate and the thrust after it (``yaw``: the yaw
        reference before it)."""
        sink = (blind_sink_rate(self.cfg, height, sliding)
                if self.direct is not None and blind else 0.0)
        has, v_hat, d_hat, a_model = self.hand_in(yaw)
        c = self.controller
        action = np.empty(4, dtype=np.float32)
        command_step(out.position, out.velocity, out.acceleration, out.jerk, p, v, r, est_p,
                     est_v, a, speed, speed**2, height, takeoff, blind, z_plan, sink, has,
                     self.params, self.state, v_hat, d_hat, a_model, self.obs_drag, c.law,
                     float(c.mass), c.min_lift, c.drag_at_command, self.ref, action)
        self.hand_back(r, v)
        return action

    def hand_in(self, yaw: float) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
        """Before :func:`command_step`: the yaw into :attr:`state`; whether the observer has
        a velocity estimate and its arrays (a spare where there is none). (The heave datum
        and the direct touchdown's time are kept in the kernels' arrays: ``bind``.)"""
        self.state[YAW] = yaw
        ob = self.observer
        if ob is None:
            return False, self.spare, self.spare, self.spare
        has = ob.v_hat is not None
        if not has:
            ob.v_hat = np.empty(3)
        return has, ob.v_hat, ob.d_hat, ob.a_model

    def hand_back(self, r: np.ndarray, v: np.ndarray) -> None:
        """After it: the attitude and velocity the observer's command was given at."""
        if self.observer is not None:
            self.observer.flown_from = (r, v)
