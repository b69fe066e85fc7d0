"""The paper's pipeline as a policy: filter, prediction, MPC, tracking, landing state machine.

:class:`ReferencePolicy` has Stable-Baselines3's ``predict`` signature, so the same
``evaluate_policy`` (and this project's evaluation harness) scores it and a learned agent alike.
Built from the environment's documented static configuration
(:meth:`~baselines.settings.PolicyConfig.from_env`), it reads nothing but the observation,
decoded through the environment's published layout: no ground truth, no simulator.

Every 100 Hz step (the paper's rates), :class:`ReferencePipeline` composes:

1. :class:`~baselines.tracker.PlatformTracker`: the filter fed each new radio message and tag fix;
2. the prediction of the platform over the MPC horizon by eqs 24-26
   (:func:`~baselines.kalman.predict_window`), the window shifted into the future by a lead
   chosen from the estimated platform speed (hover or circling; see
   :attr:`~baselines.settings.PolicyConfig.lead_circling` for why ours is 0 s), raised by the
   state machine's height offset (:class:`~baselines.mission.Mission`);
3. the MPC generator step (:class:`~baselines.mpc.MPCGenerator`; its own model state is the
   reference);
4. the tracking controller (:data:`~baselines.control.CONTROLLERS`) -> ``ctbr`` action, on a
   slow link handed the state its command will meet (:mod:`baselines.lead`).

The gust settings' features (:mod:`baselines.gust`) act at named points of that step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerial_recovery_env.actions import CtbrScaling
from aerial_recovery_env.observation import ObsLayout
from aerial_recovery_env.policy import PolicyDiagnostics
from aerial_recovery_env.sensors import STATE_LAYOUT

from .command import THRUST, YAW, YAW_RATE, CompiledStep
from .control import Reference, SE3Controller, make_controller, model_acceleration, tune_se3
from .fused import CLOSE, CODE, DONE, FusedStep
from .fused import CLOSE_WEIGHTS as GUARD_CLOSE
from .fused import LAST_THRUST as GEN_THRUST
from .gust import StepContext, features_for
from .kalman import predict_window, window_powers
from .lead import commands_in_flight
from .mission import (
    ABORT,
    ABORTS,
    PHASES,
    JoltMeter,
    Mission,
    TrackGuard,
    blind_sink_rate,
    hold_speed,
)
from .mpc import MPCGenerator, norm2, norm3
from .presets import GUST_SETTINGS, PRESETS, windy
from .settings import PolicyConfig
from .tracker import FIELDS as TRACKER_FIELDS
from .tracker import PlatformTracker
from .whole import (
    ABORTED,
    BLIND,
    EST_P,
    EST_V,
    HEIGHT,
    HOVER,
    LANDED,
    SINK,
    SLIDING,
    SPEED,
    WHOLE_LOG,
    WINDOW,
    WholeSettings,
    pack,
    packed_step,
)

FloatArray = NDArray[np.float64]

SE3_ONLY = {"horizontal_gains": None, "min_lift": None, "drag_at_command": False}
"""The SE(3) law's settings and the values that leave another law as it is."""

SLIDING_TIME = 0.1
"""Low-pass time (s) of the relative horizontal speed the blind descent's hold reads
(:attr:`PolicyConfig.sink_hold_speed`)."""

__all__ = ["GUST_SETTINGS", "PHASES", "PRESETS", "PolicyConfig", "ReferencePipeline",
           "ReferencePolicy", "StepLog", "labeller", "windy"]


@dataclass(frozen=True)
class ObservationFields:
    """Where :meth:`ReferencePipeline.step_vector` finds its fields in an observation vector:
    slices of the pipeline's own and the tracker's offsets
    (:data:`~baselines.tracker.FIELDS`)."""

    position: slice
    velocity: slice
    rotation: slice
    body_rate: slice
    last_action: slice
    tracker: NDArray[np.int64]
    kernel: NDArray[np.int64]
    """The position's, velocity's, attitude's and body rate's offsets (the whole step's)."""

    @classmethod
    def of(cls, layout: ObsLayout) -> ObservationFields | None:
        """The layout's fields; None where it lacks one (then the pipeline decodes)."""
        sl = layout.slices
        if not all(name in sl for name in (*TRACKER_FIELDS, "velocity", "body_rate",
                                           "last_action")):
            return None
        offsets = np.array([sl[name].start for name in TRACKER_FIELDS], dtype=np.int64)
        own = np.array([sl[name].start for name in ("position", "velocity", "rotation",
                                                    "body_rate")], dtype=np.int64)
        return cls(sl["position"], sl["velocity"], sl["rotation"], sl["body_rate"],
                   sl["last_action"], offsets, own)


@dataclass
class StepLog:
    """What one step of the pipeline did, for plots and tests."""

    phase: str
    platform_estimate: FloatArray
    reference: Reference
    mpc_solved: bool
    target: FloatArray | None = None
    """The desired point the generator chases (first of the window), nav frame."""


class ReferencePipeline:
    """The pipeline for one environment. ``controller``: a name in
    :data:`~baselines.control.CONTROLLERS` or a controller instance."""

    def __init__(self, cfg: PolicyConfig, controller: Any = "se3_drag") -> None:
        self.cfg = cfg
        self.dt = 1.0 / cfg.control_hz
        self.tracker = PlatformTracker(cfg)
        self.kf = self.tracker.kf
        self.mpc = MPCGenerator(cfg.mpc)
        self.controller = make_controller(controller, cfg.mass, cfg.drag)
        tune_se3(self.controller, cfg.horizontal_gains, cfg.min_lift, cfg.drag_at_command or None)
        self.mission = Mission(cfg)
        self.features = features_for(cfg)
        self.scaling = CtbrScaling(cfg.max_thrust, cfg.max_body_rate)
        self.flight = commands_in_flight(cfg, self.dt)
        """The commands in flight (:mod:`baselines.lead`); None where there is no lead."""
        self.compiled = CompiledStep.of(cfg, self.controller, self.features, self.flight)
        """The step from the platform's estimate on, compiled (:mod:`baselines.command`);
        None where the configuration is not the one it covers. While :attr:`controller` is
        not the one it was built with, the Python step runs."""
        self.fused = FusedStep.of(cfg, self.compiled, self.mpc)
        """With the active-set generator, the compiled step from the estimate to the action
        in one call (:mod:`baselines.fused`); None otherwise."""
        self._windows: dict[float, tuple[FloatArray, tuple[FloatArray, FloatArray],
                                         FloatArray]] = {}
        self.whole = (WholeSettings(cfg, [self._window(cfg.lead_circling),
                                          self._window(cfg.lead_hover)])
                      if self.fused is not None and not cfg.follow_executed else None)
        """With a fused step (and not the labelling mode, whose features hear of the thrust
        that flew between steps), the settings of the whole step in one call
        (:mod:`baselines.whole`); None otherwise."""
        self.reset()

    def reset(self) -> None:
        self.tracker.reset()
        self.mpc.reset()
        self.controller.reset()
        self.mission.reset()
        if self.flight is not None:
            self.flight.reset()
        for f in self.features:
            f.reset()
        self.t = 0.0
        self._start_p: FloatArray | None = None
        self._last_thrust = 0.0
        self._jolt = JoltMeter()
        self._sliding = math.nan
        self._yaw = 0.0
        self._close_weights = False
        """Whether the generator flies ``track_q`` (the MPC's reset restores Table 2's)."""
        self._guard = TrackGuard(self.cfg.track_guard or 0.0)
        self._log: StepLog | None = None
        self._compiled_log: tuple | None = None   # the compiled step's log, built when read
        self._pack: Any = None      # the whole step's arrays (baselines.whole.Pack)
        self._in_kernel = False     # whether the whole step's arrays hold the step's state
        self._has_v_hat = False     # (then) whether the observer has its velocity estimate
        self._si = self._ref = np.zeros(0)   # the whole step's SI vector and reference
        self._scale_of: Any = None  # the layout whose SI scale is self._scale
        self._scale = self._ones = np.ones(0)

    @property
    def log(self) -> StepLog | None:
        """What the last step through the generator did (None before one)."""
        if self._compiled_log is WHOLE_LOG:     # the whole step's: read from its arrays
            self._compiled_log = (self.mission.phase, self.whole.ws[EST_P:EST_P + 3].copy(),
                                  self.fused.flew(), self._ref[0], self.compiled)
        if self._compiled_log is not None:
            phase, est_p, solved, ref_p, compiled = self._compiled_log
            ref = compiled.ref.copy()
            st = compiled.state
            self._log = StepLog(phase, est_p, Reference(*ref, float(st[YAW]),
                                                        float(st[YAW_RATE])), solved,
                                ref_p[0].copy())
            self._compiled_log = None
        return self._log

    @property
    def phase(self) -> str:
        return self.mission.phase

    @property
    def attempts(self) -> int:
        return self.mission.attempts

    def diagnostics(self) -> PolicyDiagnostics:
        log = self.log
        return PolicyDiagnostics(
            attempts=self.mission.attempts, solver_failures=self.mpc.failures,
            phase=self.mission.phase,
            reference_position=None if log is None else log.reference.position.copy(),
            tracked=self.mission.tracked, aborts=tuple(self.mission.aborts))

    # ------------------------------------------------------------------------------------
    def step(self, o: dict[str, FloatArray]) -> NDArray[np.float32]:
        """The action for a decoded ``state`` observation (:meth:`ObsLayout.decode`)."""
        self._leave_kernel()
        p, v = o["position"], o["velocity"]
        r = o["rotation"].reshape(3, 3)
        self._begin(p, r, o["last_action"])
        self.tracker.step(o, self.t)
        return self._fly(p, v, r, o["body_rate"])

    def step_observation(self, obs: FloatArray, layout: ObsLayout,
                         fields: ObservationFields) -> NDArray[np.float32]:
        """:meth:`step_vector` on the observation vector as the environment scales it
        (float32 as it comes, or float64): in SI units inside the whole step's call where it
        flies (each float32 entry widened exactly there, as NumPy widens it), by
        :meth:`ObsLayout.si` on it widened to float64 otherwise."""
        if self._whole_flies():
            layout.check_size(obs)
            if self._scale_of is not layout:
                self._scale_of, self._scale = layout, layout.si_scale()
            return self._whole_step(obs, fields, self._scale)
        return self.step_vector(layout.si(np.asarray(obs, dtype=np.float64)), fields)

    def _whole_flies(self) -> bool:
        """Whether this step is the whole step's (:meth:`_whole_step`): there is one, the
        episode's first step is done and the controller is the one it was built with."""
        if self._in_kernel:             # (the rest held at the last step)
            return self.compiled.controller is self.controller
        return (self.whole is not None and self._start_p is not None
                and self.compiled is not None and self.compiled.controller is self.controller)

    def step_vector(self, si: FloatArray, fields: ObservationFields) -> NDArray[np.float32]:
        """:meth:`step` on the observation vector in SI units (:meth:`ObsLayout.si`) whose
        fields ``fields`` locates: the tracker's step compiled
        (:meth:`~baselines.tracker.PlatformTracker.step_vector`), no dictionary built; from
        the second step on, the whole step in one compiled call where there is one
        (:meth:`_whole_step`)."""
        if self._whole_flies():
            if self._ones.shape[0] != si.shape[0]:
                self._ones = np.ones(si.shape[0])
            return self._whole_step(si, fields, self._ones)
        self._leave_kernel()
        p, v = si[fields.position], si[fields.velocity]
        r = si[fields.rotation].reshape(3, 3)
        self._begin(p, r, si[fields.last_action])
        self.tracker.step_vector(si, self.t, fields.tracker)
        return self._fly(p, v, r, si[fields.body_rate])

    def _begin(self, p: FloatArray, r: FloatArray, last_action: FloatArray) -> None:
        """The first step's start; in the labelling mode, the thrust that flew."""
        cfg, mission = self.cfg, self.mission
        if self._start_p is None:
            self._start_p = p.copy()
            self._yaw = math.atan2(r[1, 0], r[0, 0])
            mission.start(p)
        if cfg.follow_executed and self.t > 0.0:
            thrust = self.scaling.decode(last_action)[0]
            self._last_thrust = thrust
            for f in self.features:
                if hasattr(f, "executed"):
                    f.executed(thrust)

    def _fly(self, p: FloatArray, v: FloatArray, r: FloatArray,
             body_rate: FloatArray) -> NDArray[np.float32]:
        """The step after the tracker's."""
        cfg, dt, mission = self.cfg, self.dt, self.mission
        self._pack = None               # (a step in Python may make arrays anew)
        if not self.kf.initialised:
            self.t += dt
            return self._hover_action()
        # --- state machine ---
        est_p, est_v = self.kf.position, self.kf.velocity
        rel_xy = float(np.hypot(est_p[0] - p[0], est_p[1] - p[1]))
        height = p[2] - est_p[2] - cfg.rest_height
        since_fix = self.t - self.tracker.last_fix_time
        mission.advance(p, self._start_p, rel_xy, height, since_fix,
                        norm3(est_v - v), self.kf.horizontal_std)
        # the land detector's support: only the landing reads it
        support = (float(self.kf.acceleration[2] - self._measured_acceleration(r, v)[2])
                   if mission.phase == "land" else math.nan)
        # the jolt, only where the detector may read it (the landing; fresh at each attempt)
        if cfg.land_detect_jolt is not None and mission.phase == "land":
            jolt = self._jolt(body_rate)
        else:
            self._jolt.reset()
            jolt = 0.0
        if mission.touchdown(height, float(est_v[2] - v[2]), support, jolt):
            return self._idle_action(body_rate if cfg.idle_follows_rate else np.zeros(3))
        # --- reference: predicted platform, lead window, height offset ---
        speed = norm2(est_v)
        lead = cfg.lead_circling if speed > cfg.lead_speed else cfg.lead_hover
        window = self._window(lead)
        compiled = self.compiled
        if compiled is not None and compiled.controller is self.controller:
            return self._compiled_step(p, v, r, est_p, est_v, height, speed, window, compiled)
        taus, powers, ahead = window
        a = self.kf.acceleration
        ref_p, ref_v, ref_a = predict_window(est_p, est_v, a, self.kf.jerk, taus, powers)
        blind, est_v = self._blind(height, est_v, v)
        ctx = StepContext(p, v, r, est_p, est_v, a, height, mission.phase, blind,
                          sliding=self._sliding)
        # the height the generator plans over, and its rate: the platform's (the paper), or
        # what a feature puts in its place
        z_plan, vz_plan = est_p[2], est_v[2]
        for f in self.features:
            planned = f.plan(ctx, ref_p, ref_v, ref_a)
            if planned is not None:
                z_plan, vz_plan = planned
        ctx.z_plan = z_plan
        ref_p[:, 2] += cfg.rest_height + mission.offset_profile(ahead)
        if mission.phase == "takeoff":
            ref_p[:, :2] = self._start_p[:2]
            ref_v[:, :2] = 0.0
            ref_a[:, :2] = 0.0
            ref_p[:, 2] = max(ref_p[0, 2], self._start_p[2] + cfg.takeoff_height)
        ref_v[:, 2] += mission.offset_rate()
        if blind:
            # blind final descent: the tag is out of view and the relative height rests on
            # two GPS fixes' fast errors, so sink at a constant rate relative to the
            # platform instead of chasing a height (the reference starts where the
            # generator is, so only the sink rate is tracked)
            ref_v[:, 2] = vz_plan - blind_sink_rate(cfg, height, self._sliding)
            ref_a[:, 2] = 0.0
            ref_p[:, 2] = self.mpc.state[2, 0] + np.cumsum(ref_v[:, 2]) * dt
        # the turn's jerk, once a step, for the generator's cost and its restart
        turn_j = (self.tracker.turn_jerk()
                  if cfg.mpc.jerk_reference or cfg.track_resync is not None else None)
        self._choose_weights(ref_p, ref_v, ref_a, turn_j, p)
        out = self.mpc.step(ref_p, ref_v, ref_a, p, v,
                            lambda: self._measured_acceleration(r, v), turn_j)
        if speed > cfg.lead_speed:
            self._yaw = math.atan2(est_v[1], est_v[0])
            yaw_rate = float((est_v[0] * a[1] - est_v[1] * a[0]) / max(speed**2, 1e-6))
        else:
            yaw_rate = 0.0
        ref_pos, ref_vel, ref_acc = out.position, out.velocity, out.acceleration
        for f in self.features:
            ref_pos, ref_vel, ref_acc = f.shape(ctx, ref_pos, ref_vel, ref_acc)
        ref = Reference(ref_pos, ref_vel, ref_acc, out.jerk, self._yaw, yaw_rate)
        if self.flight is not None and mission.phase != "takeoff":  # when the command acts
            ref = ref.ahead(cfg.link_latency)
            p, v, r = self.flight.ahead(p, v, r)
        for f in self.features:
            ref = f.correct(ctx, ref)
        cmd = self.controller(p, v, r, ref, dt)
        if self.flight is not None:
            self.flight.record(cmd.thrust, cmd.body_rate)
        self._last_thrust = cmd.thrust
        for f in self.features:
            f.after(ctx, cmd)
        self._log, self._compiled_log = (StepLog(mission.phase, est_p, ref, out.solved,
                                             ref_p[0].copy()), None)
        self.t += dt
        return self.scaling.encode(cmd.thrust, cmd.body_rate)

    def _compiled_step(self, p: FloatArray, v: FloatArray, r: FloatArray, est_p: FloatArray,
                       est_v: FloatArray, height: float, speed: float, window: tuple,
                       compiled: CompiledStep) -> NDArray[np.float32]:
        """The rest of :meth:`step` from the platform's estimate on, the same operations in
        the same order, through the compiled kernels (:mod:`baselines.command`)."""
        cfg, dt, mission = self.cfg, self.dt, self.mission
        x = self.kf.x
        blind, est_v = self._blind(height, est_v, v)
        sink = blind_sink_rate(cfg, height, self._sliding) if blind else 0.0
        fused = self.fused
        if fused is not None:   # one call (the active-set generator)
            action = fused(x, est_v, window, mission.phase, mission.holding, mission.offset,
                           self._start_p, blind, sink, p, v, r, speed, height, self._guard,
                           self._last_thrust, self._close_weights, self._yaw,
                           self._switch_weights)
            solved, ref_p = fused.solved, fused.ref_p
        else:                   # the generator's own step between two (OSQP)
            ref, z_plan, turn_j = compiled.plan(x, est_v, window, mission.phase,
                                                mission.holding, mission.offset, self._start_p,
                                                blind, sink, float(self.mpc.state[2, 0]))
            ref_p, ref_v, ref_a = ref[0], ref[1], ref[2]
            self._choose_weights(ref_p, ref_v, ref_a, turn_j, p)
            out = self.mpc.step(ref_p, ref_v, ref_a, p, v,
                                lambda: self._measured_acceleration(r, v), turn_j)
            action = compiled.command(out, p, v, r, est_p, est_v, x[2], speed, height,
                                      mission.phase == "takeoff", blind, z_plan, self._sliding,
                                      self._yaw)
            solved = out.solved
        self._yaw = float(compiled.state[YAW])
        self._last_thrust = float(compiled.state[THRUST])
        self._compiled_log = (mission.phase, est_p, solved, ref_p, compiled)
        self.t += dt
        return action

    def _whole_step(self, vec: FloatArray, fields: ObservationFields,
                    scale: FloatArray) -> NDArray[np.float32]:
        """:meth:`step_vector` through :func:`~baselines.whole.packed_step` on the
        observation vector ``vec`` times ``scale`` (its SI units): the same operations in the
        same order; Python does what the kernel returns for. From one
        whole step to the next, the kernel's arrays hold the step's state (the guard's
        flags, the yaw, the thrust, the sink hold's speed): the pipeline's own copies of them
        are brought up to date only where Python steps (:meth:`_leave_kernel`)."""
        fs, cs = self.fused, self.compiled
        action = np.empty(4, dtype=np.float32)
        if self._in_kernel:
            has = self._has_v_hat
        else:
            # Python's copies of the step's state into the kernel's arrays; the observer's
            # arrays made (hand_in), whose first use the kernel learns of from has
            work = fs.enter(self._guard, self._last_thrust, self._close_weights, self._yaw)
            self.whole.ws[SLIDING] = self._sliding
            has = work[3]
            self._has_v_hat = cs.observer is not None
            if self._pack is not None and cs.observer is not None and not has:
                self._pack = None       # (a new velocity estimate's array)
        if self._pack is None:      # (made again after a reset or a change of weights)
            self._pack = self._make_pack(vec.shape[0], fields)
        c = cs.controller
        packed_step(self._pack, vec, scale, self.t, has, float(c.mass), c.min_lift,
                    c.drag_at_command, action)
        self._in_kernel = True
        code = fs.info[CODE]
        if code != DONE:
            return self._after_kernel(code, fields, action, has)
        self._compiled_log = WHOLE_LOG
        self.t += self.dt
        return action

    def _make_pack(self, size: int, fields: ObservationFields) -> Any:
        """The whole step's :class:`~baselines.whole.Pack` of the pipeline's arrays as they
        are now (with the step's own: its SI vector, reference and plan)."""
        fs, cs, mpc, wh = self.fused, self.compiled, self.mpc, self.whole
        (j_all, wts, lq, phi, c_mat, band, model, guess, n_guess, jt_work, r_work, two_p, s,
         u_max, _) = mpc.problem()
        _, v_hat, d_hat, a_model = cs.hand_in(float(cs.state[YAW]))   # (they exist by now)
        t = self.cfg.mpc.horizon
        self._si, self._ref, plan = np.empty(size), np.empty((3, t, 3)), np.zeros((t, 3))
        return pack(self._si, fields.tracker, fields.kernel, *self.tracker.kernel_arrays(),
                    wh.mp, self.mission.state, self._jolt.state, wh.pp, self._start_p,
                    wh.windows, wh.ws, cs.params, cs.datum, cs.turn, cs.turn_j, fs.guard,
                    fs.gen, fs.drag, mpc.state, mpc.u_prev, s, u_max, two_p, j_all, wts, lq,
                    phi, c_mat, band, model, guess, n_guess, jt_work, r_work, cs.state,
                    cs.obs_drag, cs.controller.law, cs.ref, fs.info, self._ref, mpc.tally,
                    mpc.solver_last(), mpc.plan_rows, plan, v_hat, d_hat, a_model)

    def _after_kernel(self, code: int, fields: ObservationFields, action: NDArray[np.float32],
                      has: bool) -> NDArray[np.float32]:
        """What Python does where the whole step returned before its end: the hover before
        the filter starts, the idle once landed, or the change of weights and the solve
        after it (``has``: whether the observer had its velocity estimate at the step's
        start)."""
        fs, cs, mission, si, ws = self.fused, self.compiled, self.mission, self._si, self.whole.ws
        if code == ABORTED:         # the step flew; the state machine broke a landing off
            mission.aborts.append(ABORTS[int(mission.state[ABORT])])
            self._compiled_log = WHOLE_LOG
            self.t += self.dt
            return action
        if code == HOVER or code == LANDED:
            if not has and cs.observer is not None:   # (as before the step: none yet)
                cs.observer.v_hat = None
                self._pack = None
            self._leave_kernel()
        if code == HOVER:
            self.t += self.dt
            return self._hover_action()
        if mission.state[ABORT]:
            mission.aborts.append(ABORTS[int(mission.state[ABORT])])
        if code == LANDED:
            return self._idle_action(si[fields.body_rate] if self.cfg.idle_follows_rate
                                     else np.zeros(3))
        # SWITCH: the weights change before the solve; the rest of the step from the solve
        self._switch_weights(bool(fs.info[CLOSE]))
        fs.guard[GUARD_CLOSE] = self._close_weights
        cfg = self.cfg
        window = self._window(cfg.lead_circling if ws[WINDOW] == 0 else cfg.lead_hover)
        _, v_hat, d_hat, a_model = cs.hand_in(float(cs.state[YAW]))   # (made by now)
        work = (self._ref, np.zeros((cfg.mpc.horizon, 3)), action, has, v_hat, d_hat,
                a_model, cs.datum)
        fs.run(1, work, self.kf.x, ws[EST_V:EST_V + 3].copy(), window,
               PHASES.index(mission.phase), mission.holding, mission.offset, self._start_p,
               bool(ws[BLIND]), float(ws[SINK]), si[fields.position], si[fields.velocity],
               si[fields.rotation].reshape(3, 3), float(ws[SPEED]), float(ws[HEIGHT]))
        fs.gen[GEN_THRUST] = cs.state[THRUST]
        fs.book(work)
        self._compiled_log = WHOLE_LOG
        self.t += self.dt
        return action

    def _leave_kernel(self) -> None:
        """Bring the pipeline's own copies of the step's state up to date from the whole
        step's arrays (:meth:`_whole_step`), before a step in Python (the features keep
        theirs in the compiled step's arrays: :meth:`~baselines.gust.HeaveFeedforward.bind`)."""
        if not self._in_kernel:
            return
        fs, cs = self.fused, self.compiled
        self._in_kernel = False
        self._guard.armed, self._guard.tripped = fs.guard_flags()
        self._yaw = float(cs.state[YAW])
        self._last_thrust = float(cs.state[THRUST])
        self._sliding = float(self.whole.ws[SLIDING])

    def _blind(self, height: float, est_v: FloatArray, v: FloatArray) -> tuple[bool, FloatArray]:
        """Whether the descent is blind, and the platform velocity it flies: the newest
        radio message's where the settings say so; the sink hold's speed low-passed."""
        cfg = self.cfg
        blind = self.mission.blind(height)
        if blind and cfg.blind_radio_velocity:
            radio_v = self.tracker.radio_platform_velocity()
            if radio_v is not None:
                est_v = radio_v
        if cfg.sink_hold_speed > 0.0:  # only the hold reads it
            rel = hold_speed(cfg, est_v, v)
            self._sliding = (rel if math.isnan(self._sliding) else
                             self._sliding + self.dt / SLIDING_TIME * (rel - self._sliding))
        return blind, est_v

    def _choose_weights(self, ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray,
                        turn_j: FloatArray | None, p: FloatArray) -> None:
        """The generator's weights for this step: the tracking weights in the tracking
        phases while the guard allows them (the model restarted on the reference where it
        is off), Table 2's otherwise."""
        cfg, mission = self.cfg, self.mission
        close = cfg.track_q is not None and mission.phase in ("track", "land", "climb")
        if close and cfg.track_guard is not None:
            close = self._guard.allows(self.mpc.restart_if_off(
                ref_p[0], ref_v[0], ref_a[0], cfg.track_resync if self._guard.armed else None,
                self.dt, turn_j, p))
        else:
            self._guard.reset()
        if close != self._close_weights:
            self._switch_weights(close)

    def _switch_weights(self, close: bool) -> None:
        """Fly the tracking weights (``close``) or Table 2's from this step's solve on."""
        cfg = self.cfg
        self._pack = None               # (the solver's arrays are made anew)
        self._close_weights = close
        self.mpc.set_weights(*((cfg.track_q, cfg.track_q) if close
                               else (cfg.mpc.q, cfg.mpc.q_final)))

    def _window(self, lead: float) -> tuple[FloatArray, tuple[FloatArray, FloatArray],
                                            FloatArray]:
        """The prediction's times for ``lead`` (s): ``lead + dt k`` for k = 1..horizon,
        their powers (:func:`~baselines.kalman.window_powers`) and the times less the lead,
        computed once a lead (read-only: every step shares them)."""
        if lead not in self._windows:
            taus = lead + self.dt * np.arange(1, self.cfg.mpc.horizon + 1)
            made = (taus, window_powers(taus), taus - lead)
            for arr in (made[0], *made[1], made[2]):
                arr.setflags(write=False)
            self._windows[lead] = made
        return self._windows[lead]

    def _measured_acceleration(self, r: FloatArray, v: FloatArray) -> FloatArray:
        """The vehicle's acceleration from its attitude and last thrust command (what the
        MPC model starts from when it (re)synchronises); zero on the ground."""
        if self._last_thrust <= 0.0 or self.mission.phase == "takeoff":
            return np.zeros(3)
        return model_acceleration(r, v, self._last_thrust, self.cfg.mass, self.cfg.drag)

    def _idle_action(self, rate: FloatArray) -> NDArray[np.float32]:
        """Landed: no collective and ``rate`` commanded, for the rest of the episode
        (:attr:`PolicyConfig.idle_follows_rate`)."""
        self._last_thrust = 0.0
        self.t += self.dt
        return self.scaling.encode(0.0, rate)

    def _hover_action(self) -> NDArray[np.float32]:
        """Before the first radio message: level out and hold the weight (zero thrust on
        the ground, where the take-off has not started)."""
        if self.mission.phase == "takeoff":
            return self.scaling.encode(0.0, np.zeros(3))
        self._last_thrust = self.cfg.mass * 9.81
        return self.scaling.encode(self._last_thrust, np.zeros(3))


class ReferencePolicy:
    """The paper's classical pipeline with SB3's ``predict`` interface.

    ``controller``: a name in :data:`~baselines.control.CONTROLLERS` (``se3_drag``, the
    default, ``se3`` or ``pid``) or a controller instance (each pipeline of a batch then gets
    a copy). Works on single or batched ``state`` (or ``vision``: its ``state`` part)
    observations; with a batch, each index keeps its own pipeline and ``episode_start``
    resets it.
    """

    def __init__(self, config: PolicyConfig | None = None, controller: Any = "se3_drag",
                 layout: ObsLayout = STATE_LAYOUT) -> None:
        make_controller(controller, 1.0, (0.0, 0.0, 0.0))  # fail here on a bad name
        self.config = config or PolicyConfig()
        self.controller = controller
        self.layout = layout
        self._fields = ObservationFields.of(layout)
        self._pipes: list[ReferencePipeline] = []

    @property
    def controller_name(self) -> str:
        return self.controller if isinstance(self.controller, str) else \
            type(self.controller).__name__

    @classmethod
    def from_env(cls, env: Any, controller: Any = "se3_drag", preset: str | None = None,
                 **overrides: Any) -> ReferencePolicy:
        u = env.unwrapped
        if u.observation_mode == "privileged":
            raise ValueError("the reference policy reads the 'state' or 'vision' observation, "
                             "not 'privileged'")
        if u.action_mode != "ctbr":
            raise ValueError("the reference policy acts through action='ctbr'")
        config = PolicyConfig.from_env(env, preset=preset, **overrides)
        if not isinstance(make_controller(controller, 1.0, (0.0, 0.0, 0.0)), SE3Controller):
            # the preset's SE(3) gains, lift bound and drag inversion: another law keeps its own
            config = replace(config, **{k: v for k, v in SE3_ONLY.items() if k not in overrides})
        return cls(config, controller, u.layout)

    def reset(self) -> None:
        for p in self._pipes:
            p.reset()

    def pipeline(self, index: int = 0) -> ReferencePipeline:
        return self._pipes[index]

    def diagnostics(self, index: int = 0) -> PolicyDiagnostics:
        """The episode so far of pipeline ``index`` (defaults before the first step)."""
        if index >= len(self._pipes):
            return PolicyDiagnostics()
        return self._pipes[index].diagnostics()

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], None]:
        obs = observation["state"] if isinstance(observation, dict) else observation
        if type(obs) is not np.ndarray or obs.dtype != np.float32:   # (float32 as it comes:
            obs = np.asarray(obs, dtype=np.float64)                   # :meth:`_act` widens it)
        if obs.ndim == 1 and episode_start is None and self._pipes:   # (one observation)
            return self._act(self._pipes[0], obs), None
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        while len(self._pipes) < len(batch):
            self._pipes.append(ReferencePipeline(self.config, self.controller))
        if episode_start is not None:
            for i, start in enumerate(np.atleast_1d(episode_start)):
                if start:
                    self._pipes[i].reset()
        if single:  # (each step's action is a new array already)
            return self._act(self._pipes[0], obs), None
        return np.stack([self._act(self._pipes[i], batch[i]) for i in range(len(batch))]), None

    def _act(self, pipe: ReferencePipeline, obs: FloatArray) -> NDArray[np.float32]:
        """One pipeline's action: on the vector where the step is compiled, else decoded."""
        if pipe.compiled is not None and self._fields is not None:
            return pipe.step_observation(obs, self.layout, self._fields)
        return pipe.step(self.layout.decode(np.asarray(obs, dtype=np.float64)))


LABEL_ANCHOR = 0.2
"""Gap (m) between the generator's model and the child beyond which the labelling mode
re-anchors the model on the child (:attr:`~baselines.mpc.MPCConfig.anchor_distance`)."""

LABEL_ANCHOR_WINDY = 1.0
"""The same gap on a scenario with wind or turbulence: gusts push the child off the model
by more than 0.2 m all the time, and re-anchoring that often made the labelling reference
crash (``circling-gusty`` seeds 500000-500005, flying alone, measured three times up to
commit 9ec0758: at 0.2 m 4 to 6 of 6 out of bounds or on the ground, at 1 m none; at 0.5 m
6 of 6 at first)."""


LABEL_REAPPROACH = 6.0
"""Estimated distance (m) beyond which the labelling mode's state machine goes back to the
approach (:attr:`~baselines.settings.PolicyConfig.reapproach_distance`): twice the
distance at which it starts tracking."""


def labeller(env: Any, controller: Any = "se3_drag", anchor: float | None = None,
             **overrides: Any) -> ReferencePolicy:
    """The reference in its labelling mode, for imitation (:mod:`agents.imitation`): the
    scenario's preset with the generator's position and velocity re-anchored on the child's
    whenever they are more than ``anchor`` apart (its acceleration, jerk memory and the
    state machine kept), and the thrust that flew read from the observation
    (:attr:`~baselines.settings.PolicyConfig.follow_executed`), so that its advice on a
    state a student visits is the advice for that state. Flying alone it lands as the
    default does: on tuning seeds 3000-3007 (state, camera off) 8 of 8 ``hover`` and 7 of 8
    ``circling`` episodes; on 3000-3005 re-anchoring at every step (``anchor=0``) landed 5
    of 6 and 0 of 6. ``anchor`` (or the setting ``mpc.anchor_distance`` among the
    ``overrides``, as ``imitation.labeller`` passes it) defaults to :data:`LABEL_ANCHOR`, or
    :data:`LABEL_ANCHOR_WINDY` on a scenario with wind or turbulence."""
    import dataclasses

    named = overrides.pop("mpc.anchor_distance", None)
    if anchor is not None and named is not None and anchor != named:
        raise ValueError(f"labeller anchor given twice: {anchor} and mpc.anchor_distance "
                         f"{named}")
    anchor = named if anchor is None else anchor
    if anchor is None:
        anchor = LABEL_ANCHOR_WINDY if windy(env.unwrapped.scenario) else LABEL_ANCHOR
    if not anchor >= 0.0:
        raise ValueError(f"labeller anchor must be a distance >= 0 m, got {anchor}")
    policy = ReferencePolicy.from_env(env, controller, **{
        "follow_executed": True, "reapproach_distance": LABEL_REAPPROACH, **overrides})
    policy.config = dataclasses.replace(
        policy.config, mpc=dataclasses.replace(policy.config.mpc, anchor_distance=anchor))
    return policy
