"""The paper's pipeline as a policy: filter, prediction, MPC, tracking, landing state machine.

:class:`ReferencePolicy` has Stable-Baselines3's ``predict`` signature, so the same
``evaluate_policy`` (and this project's evaluation harness) scores it and a learned agent alike.
It is built from the environment's documented static configuration (rates, safe height,
platform offset, child mass and drag: :class:`PolicyConfig`) and reads nothing but the
observation, decoded through the environment's published layout: no ground truth, no reach
into the simulator.

Every 100 Hz step (the paper's rates):

1. new radio message (its age dropped) -> Kalman update with the platform position (mother
   position plus the platform's height above her CoG) and velocity, at its age;
   new tag fix (its age dropped) -> Kalman update with own position + R tag_position;
2. prediction of the platform over the MPC horizon by eqs 24-26, the window shifted into the
   future by a lead chosen from the estimated platform speed (hover or circling; see
   :attr:`PolicyConfig.lead_circling` for why ours is 0 s), raised by the state machine's
   height offset;
3. MPC generator step (its own model state is the reference);
4. SE(3) tracking with rotor-drag compensation -> ``ctbr`` action.

**Landing state machine** (paper Fig 6): ``takeoff`` (climb to 1.5 m over the start) ->
``approach`` (radio only, to the point at the safe height over the platform) -> ``track``
(tag acquired; hold the safe height) -> ``land`` (the landing command, given by the machine
itself once the horizontal error and relative speed have stayed small for
``steady_time``; descend at ``descent_rate`` while tracking) -> touchdown and capture end the
episode. Tag lost during the descent (no fix for ``tag_timeout`` while still high enough to
see it) -> ``climb`` back to the safe height -> ``track`` -> ``land`` again (the second landing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerial_recovery_env.observation import ObsLayout
from aerial_recovery_env.sensors import STATE_LAYOUT

from .control import CONTROLLERS, Reference, make_controller
from .kalman import KalmanConfig, PlatformKalmanFilter, predict_window
from .mpc import MPCConfig, MPCGenerator

FloatArray = NDArray[np.float64]
PHASES = ("takeoff", "approach", "track", "land", "climb")


GUST_SETTINGS: dict[str, Any] = {
    "heave_feedforward": True,
    "direct_touchdown": True,
    "disturbance_bandwidth": 10.0,
    "disturbance_freeze_height": 0.0,
    "hold_error": 0.5,
    "steady_error": 0.5,
    "kalman": KalmanConfig(vertical_snap_psd=20.0),
}
"""The pipeline's settings for a windy mission (wind or turbulence declared, or a randomised
one): the operator's choice from the forecast, not from the gusts themselves. Tuned on
``circling-gusty`` seeds 3000-3059 (52 of 60 landings); scored on seeds 2000-2049: 44 of 50
with these, 1 of 20 (2000-2019) with the paper's; see the README's scenario suite."""


def windy(scenario: Any) -> bool:
    """Whether a scenario declares wind or turbulence (or randomises them)."""
    return (scenario.turbulence != "none" or scenario.wind_speed > 0.0
            or any(w != 0.0 for w in scenario.wind_velocity) or scenario.randomize)


@dataclass(frozen=True)
class PolicyConfig:
    """What the policy knows of the vehicle and the mission (static, documented)."""

    control_hz: float = 100.0
    safe_height: float = 2.5
    platform_height: float = 0.30
    """Landing surface above the mother's CoG (m)."""
    rest_height: float = 0.05
    """Child CoG above the surface when landed (m)."""
    mass: float = 1.0
    max_thrust: float = 48.4
    max_body_rate: tuple[float, float, float] = (6.0, 6.0, 3.0)
    drag: tuple[float, float, float] = (0.45, 0.35, 0.0)
    camera: bool = True
    # --- state machine ---
    takeoff_height: float = 1.5
    acquire_distance: float = 3.0
    """Horizontal distance (m, estimated) within which a fresh tag fix starts tracking."""
    steady_error: float = 0.3
    steady_speed: float = 0.5
    steady_time: float = 1.5
    descent_rate: float = 0.4
    """Descent of the reference relative to the platform (m/s) during landing ..."""
    final_descent_rate: float = 0.2
    """... and below ``final_height`` (m over the resting height), for a soft touchdown."""
    final_height: float = 1.2
    touchdown_target: float = -0.15
    """Final reference height of the CoG relative to its resting height (m): below the
    surface, so the descent ends in contact."""
    hold_error: float = 0.3
    """Horizontal error (m) above which the descent pauses."""
    tag_timeout: float = 0.4
    """Seconds without a tag fix that abort a landing ..."""
    blind_height: float = 0.6
    """... unless the child is already this low (m over the surface): the camera's view is
    then too small for the tag, and the descent completes at ``final_descent_rate`` relative
    to the platform's estimated velocity, without a height target."""
    lead_hover: float = 0.0
    lead_circling: float = 0.0
    """Start of the MPC's reference window in the future (s). The paper uses 0 s hovering
    and 0.15 s circling, to cancel the lag of its Gazebo/PX4 loop. Our loop has almost none
    (the SE(3) controller with drag compensation tracks a 10 m/s circle to under 1 cm), and
    with 0.15 s the child flies 1.7 m ahead of a circling platform and never settles over it
    (measured), so the default is 0; set 0.15 to run the paper's window."""
    disturbance_bandwidth: float = 0.0
    """Bandwidth (rad/s) of the observer of unmodelled acceleration that the tracking
    controller then cancels (0 = off, the paper's pipeline)."""
    disturbance_limit: float = 3.0
    """Bound (m/s^2) on each axis of that estimate."""
    disturbance_freeze_height: float = 0.3
    """Height (m over the resting height) below which the estimate is held, so that ground
    effect (ratio 1.01 at 0.3 m) stays out of it. The gust settings hold it nowhere (0):
    a vertical gust's thrust change outlasts the last 0.3 m of the descent, and the
    touchdown is judged at the first contact, before contact forces could enter it."""
    heave_feedforward: bool = False
    """Feed the platform's estimated vertical motion forward to the tracking controller past
    the generator, which then plans the height over a fixed datum (her first estimated
    height): the generator's Table 2 weights and jerk-rate bound take about 5 s to work off
    0.5 m, too slow to follow a mother heaving in turbulence, and eqs 24-26's acceleration
    and jerk swing her predicted height by metres over the horizon in gusts. False = the
    paper's prediction and generator on all three axes."""
    direct_touchdown: bool = False
    """Below ``blind_height`` in the landing, fly the platform estimate itself instead of the
    generator: horizontally its position, velocity and acceleration (blended in over
    ``direct_blend``), vertically the sink rate ``final_descent_rate`` relative to its
    estimated velocity with no height target. In turbulence the generator's Table 2 weights
    and jerk-rate bound leave its velocity 0.2-0.5 m/s off the platform's at first contact
    (measured on ``circling-gusty``), most of the 0.5 m/s touchdown limit; the tracking
    controller follows the estimate directly at its own bandwidth. False = the generator
    down to contact (the paper)."""
    direct_blend: float = 0.3
    """Seconds over which the horizontal reference moves from the generator to the estimate."""
    lead_speed: float = 3.0
    """Platform speed (m/s) above which the circling lead is used."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)

    @classmethod
    def from_env(cls, env: Any, **overrides: Any) -> PolicyConfig:
        """From an environment's static configuration (its scenario and child parameters)."""
        u = env.unwrapped
        sc, cp = u.scenario, u.child_params
        kw = dict(control_hz=float(sc.control_hz), safe_height=sc.safe_height,
                  platform_height=sc.platform_height, rest_height=cp.half_extents[2],
                  mass=cp.mass, max_thrust=cp.max_thrust, max_body_rate=cp.max_body_rate,
                  drag=cp.rotor_drag, camera=sc.camera)
        if windy(sc):
            kw.update(GUST_SETTINGS)
        kw.update(overrides)
        return cls(**kw)


@dataclass
class StepLog:
    """What one step of the pipeline did, for plots and tests."""

    phase: str
    platform_estimate: FloatArray
    reference: Reference
    mpc_solved: bool
    target: FloatArray | None = None
    """The desired point the generator chases (first of the window), nav frame."""


class PlatformTracker:
    """Step 1 of the pipeline: the Kalman filter fed with each new radio message and tag fix
    of a decoded ``state`` observation (stale repeats are recognised by their age).

    Shared by the reference pipeline and by learned agents that take the estimate as
    observation features (``use_tags=False`` feeds the radio only).
    """

    def __init__(self, cfg: PolicyConfig, use_tags: bool = True) -> None:
        self.cfg = cfg
        self.dt = 1.0 / cfg.control_hz
        self.use_tags = use_tags
        self.kf = PlatformKalmanFilter(cfg.kalman)
        self.reset()

    def reset(self) -> None:
        self.kf.reset()
        self._last_radio_age = math.inf
        self._last_tag_age = math.inf
        self.last_fix_time = -math.inf

    def step(self, o: dict[str, FloatArray], t: float) -> bool:
        """Predict one control step, then update with what is new in ``o`` (at time ``t``).
        Returns whether a fresh tag fix was used."""
        dt, kf = self.dt, self.kf
        p = o["position"]
        kf.predict(dt)
        age = float(o["radio_age"][0])
        if age < self._last_radio_age + 0.5 * dt and age < 9.0:
            up = np.array([0.0, 0.0, self.cfg.platform_height])
            kf.update_radio(p + o["mother_relative_position"] + up, o["mother_velocity"], age)
        self._last_radio_age = age
        tag_age = float(o["tag_age"][0])
        fresh_fix = (self.use_tags and tag_age < self._last_tag_age + 0.5 * dt
                     and o["tag_level"][0] > 0)
        if fresh_fix:
            rel = o["rotation"].reshape(3, 3) @ o["tag_position"]
            kf.update_vision(p + rel, tag_age, float(np.linalg.norm(rel)))
            self.last_fix_time = t - tag_age
        self._last_tag_age = tag_age
        return fresh_fix


class _Pipeline:
    """The pipeline for one environment."""

    def __init__(self, cfg: PolicyConfig, controller: str) -> None:
        self.cfg = cfg
        self.dt = 1.0 / cfg.control_hz
        self.tracker = PlatformTracker(cfg)
        self.kf = self.tracker.kf
        self.mpc = MPCGenerator(cfg.mpc)
        self.controller = make_controller(controller, cfg.mass, cfg.drag)
        self.reset()

    def reset(self) -> None:
        self.tracker.reset()
        self.mpc.reset()
        self.controller.reset()
        self.phase = "takeoff"
        self.t = 0.0
        self.attempts = 0
        self.offset = self.cfg.safe_height
        self._steady = 0.0
        self._start_p: FloatArray | None = None
        self._datum: float | None = None
        self._v_hat: FloatArray | None = None
        self._d_hat = np.zeros(3)
        self._a_model_prev = np.zeros(3)
        self._last_thrust = 0.0
        self._holding = False
        self._direct_time = 0.0
        self._yaw = 0.0
        self.log: StepLog | None = None

    # ------------------------------------------------------------------------------------
    def step(self, o: dict[str, FloatArray]) -> NDArray[np.float32]:
        cfg, dt = self.cfg, self.dt
        p, v = o["position"], o["velocity"]
        r = o["rotation"].reshape(3, 3)
        if self._start_p is None:
            self._start_p = p.copy()
            self._yaw = math.atan2(r[1, 0], r[0, 0])
            if p[2] > cfg.takeoff_height:  # already flying (the *-terminal starts)
                self.phase = "approach"
        self.tracker.step(o, self.t)
        if not self.kf.initialised:
            self.t += dt
            return self._hover_action()
        # --- state machine ---
        est_p, est_v = self.kf.position, self.kf.velocity
        rel_xy = float(np.hypot(*(est_p[:2] - p[:2])))
        height = p[2] - est_p[2] - cfg.rest_height
        since_fix = self.t - self.tracker.last_fix_time
        self._advance_phase(p, rel_xy, height, since_fix, float(np.linalg.norm(est_v - v)))
        self._holding = (self.phase == "land" and rel_xy >= cfg.hold_error
                         and height >= cfg.blind_height)
        # --- reference: predicted platform, lead window, height offset ---
        speed = float(np.linalg.norm(est_v[:2]))
        lead = cfg.lead_circling if speed > cfg.lead_speed else cfg.lead_hover
        n = cfg.mpc.horizon
        taus = lead + dt * np.arange(1, n + 1)
        a = self.kf.acceleration
        ref_p, ref_v, ref_a = predict_window(est_p, est_v, a, self.kf.jerk, taus)
        # the height the generator plans over, and its rate: the platform's (paper), or a
        # fixed datum whose difference to the platform is fed forward below
        if cfg.heave_feedforward:
            if self._datum is None:
                self._datum = float(est_p[2])
            z_plan, vz_plan = self._datum, 0.0
            ref_p[:, 2] = z_plan
            ref_v[:, 2] = 0.0
            ref_a[:, 2] = 0.0
        else:
            z_plan, vz_plan = est_p[2], est_v[2]
        ref_p[:, 2] += cfg.rest_height + self._offset_profile(taus - lead)
        if self.phase == "takeoff":
            ref_p[:, :2] = self._start_p[:2]
            ref_v[:, :2] = 0.0
            ref_a[:, :2] = 0.0
            ref_p[:, 2] = max(ref_p[0, 2], self._start_p[2] + cfg.takeoff_height)
        ref_v[:, 2] += self._offset_rate()
        blind = self.phase == "land" and height < cfg.blind_height
        if blind:
            # blind final descent: the tag is out of view and the relative height rests on
            # two GPS fixes' fast errors, so sink at a constant rate relative to the
            # platform instead of chasing a height (the reference starts where the
            # generator is, so only the sink rate is tracked)
            ref_v[:, 2] = vz_plan - cfg.final_descent_rate
            ref_a[:, 2] = 0.0
            ref_p[:, 2] = self.mpc.state[2, 0] + np.cumsum(ref_v[:, 2]) * dt
        out = self.mpc.step(ref_p, ref_v, ref_a, p, v, self._measured_acceleration(r, v))
        if speed > cfg.lead_speed:
            self._yaw = math.atan2(est_v[1], est_v[0])
            yaw_rate = float((est_v[0] * a[1] - est_v[1] * a[0]) / max(speed**2, 1e-6))
        else:
            yaw_rate = 0.0
        ref_pos, ref_vel, ref_acc = out.position, out.velocity, out.acceleration
        if cfg.heave_feedforward:
            ref_pos = ref_pos + np.array([0.0, 0.0, est_p[2] - z_plan])
            ref_vel = ref_vel + np.array([0.0, 0.0, est_v[2]])
        if cfg.direct_touchdown and blind:
            self._direct_time += dt
            w = min(1.0, self._direct_time / cfg.direct_blend) if cfg.direct_blend > 0 else 1.0
            ref_pos[:2] += w * (est_p[:2] - ref_pos[:2])
            ref_vel[:2] += w * (est_v[:2] - ref_vel[:2])
            ref_acc[:2] += w * (a[:2] - ref_acc[:2])
            ref_pos[2] = p[2]  # the rate alone: the relative height is not trusted here
            ref_vel[2] = est_v[2] - cfg.final_descent_rate
            ref_acc[2] = 0.0
        else:
            self._direct_time = 0.0
        ref = Reference(ref_pos, ref_vel, ref_acc, out.jerk, self._yaw, yaw_rate)
        d_hat = self._disturbance(v, r, height)
        if d_hat is not None:
            ref = Reference(ref.position, ref.velocity, ref.acceleration - d_hat, ref.jerk,
                            ref.yaw, ref.yaw_rate)
        cmd = self.controller(p, v, r, ref, dt)
        self._last_thrust = cmd.thrust
        if self.cfg.disturbance_bandwidth > 0.0:
            self._a_model_prev = self._model_acceleration(r, v, cmd.thrust)
        self.log = StepLog(self.phase, est_p, ref, out.solved, ref_p[0].copy())
        self.t += dt
        return self._action(cmd.thrust, cmd.body_rate)

    def _disturbance(self, v: FloatArray, r: FloatArray, height: float) -> FloatArray | None:
        """External acceleration (m/s^2, W) the model does not explain (wind, gusts, the
        mother's downwash, a mass or drag error), from a velocity observer per axis::

            v_hat' = a_model + d_hat + 2 w (v - v_hat),   d_hat' = w^2 (v - v_hat)

        (``w = disturbance_bandwidth``, both poles at ``-w``; Euler at the control rate),
        with ``a_model`` the model's acceleration under the last thrust command. Unlike a
        low-passed difference of velocities it rolls the navigation velocity's white noise off
        as 1/s: with 0.05 m/s of noise a step the estimate's noise is 0.03 m/s^2 at w = 5 rad/s
        and 0.08 at 10, against 0.25 and 0.51 for the first-order low-pass of the velocity
        difference at the same bandwidth (``tests/test_reference.py``). Held (and the
        velocity estimate reset) below ``disturbance_freeze_height``. None when off."""
        c = self.cfg
        if c.disturbance_bandwidth <= 0.0:
            return None
        w, dt = c.disturbance_bandwidth, self.dt
        if (self._v_hat is not None and self.phase != "takeoff"
                and height > c.disturbance_freeze_height):
            self._v_hat += (self._a_model_prev + self._d_hat) * dt
            e = v - self._v_hat
            self._v_hat += 2.0 * w * dt * e
            self._d_hat += w * w * dt * e
            np.clip(self._d_hat, -c.disturbance_limit, c.disturbance_limit, out=self._d_hat)
        else:
            self._v_hat = v.copy()
        return self._d_hat

    def _measured_acceleration(self, r: FloatArray, v: FloatArray) -> FloatArray:
        """The vehicle's acceleration from its attitude and last thrust command (what the
        MPC model starts from when it (re)synchronises); zero on the ground."""
        if self._last_thrust <= 0.0 or self.phase == "takeoff":
            return np.zeros(3)
        return self._model_acceleration(r, v, self._last_thrust)

    def _model_acceleration(self, r: FloatArray, v: FloatArray, thrust: float) -> FloatArray:
        c = self.cfg
        drag = r @ (np.asarray(c.drag) * (r.T @ v))
        return thrust / c.mass * r[:, 2] - np.array([0.0, 0.0, 9.81]) - drag

    def _descent_rate(self, offset: FloatArray | float) -> FloatArray | float:
        c = self.cfg
        return np.where(np.asarray(offset) > c.final_height, c.descent_rate,
                        c.final_descent_rate)

    def _offset_profile(self, taus: FloatArray) -> FloatArray:
        """Height offset over the horizon (m above the resting height)."""
        c = self.cfg
        if self.phase != "land" or self._holding:
            return np.full_like(taus, self.offset)
        # two-rate descent: fast to final_height, then slow, down to touchdown_target
        fast = max(0.0, self.offset - c.final_height)
        t_fast = fast / c.descent_rate
        prof = np.where(taus < t_fast, self.offset - c.descent_rate * taus,
                        min(self.offset, c.final_height)
                        - c.final_descent_rate * (taus - t_fast))
        return np.maximum(prof, c.touchdown_target)

    def _offset_rate(self) -> float:
        if self.phase == "land" and not self._holding and self.offset > self.cfg.touchdown_target:
            return -float(self._descent_rate(self.offset))
        return 0.0

    def _advance_phase(self, p: FloatArray, rel_xy: float, height: float, since_fix: float,
                       rel_speed: float) -> None:
        cfg, dt = self.cfg, self.dt
        fix_fresh = since_fix < cfg.tag_timeout
        if self.phase == "takeoff":
            if p[2] >= self._start_p[2] + 0.8 * cfg.takeoff_height:
                self.phase = "approach"
        elif self.phase == "approach":
            if (fix_fresh or not cfg.camera) and rel_xy < cfg.acquire_distance:
                self.phase = "track"
                self._steady = 0.0
        elif self.phase in ("track", "climb"):
            self.offset = min(cfg.safe_height, self.offset + cfg.descent_rate * dt)
            if self.phase == "climb" and self.offset >= cfg.safe_height - 1e-9 and fix_fresh:
                self.phase = "track"
            if self.phase == "track":
                steady = rel_xy < cfg.steady_error and rel_speed < cfg.steady_speed
                steady = steady and (fix_fresh or not cfg.camera)
                self._steady = self._steady + dt if steady else 0.0
                if self._steady >= cfg.steady_time:
                    self.phase = "land"
                    self.attempts += 1
        elif self.phase == "land":
            # descend while centred; hold the height while the horizontal error is large
            # (below the blind height the descent is committed)
            if rel_xy < cfg.hold_error or height < cfg.blind_height:
                self.offset = max(cfg.touchdown_target,
                                  self.offset - float(self._descent_rate(self.offset)) * dt)
            lost = cfg.camera and not fix_fresh and height > cfg.blind_height
            if lost or rel_xy > 2.0 * cfg.steady_error + 0.3:
                self.phase = "climb"
                self._steady = 0.0

    # ------------------------------------------------------------------------------------
    def _action(self, thrust: float, rates: FloatArray) -> NDArray[np.float32]:
        cfg = self.cfg
        a = np.empty(4, dtype=np.float32)
        a[0] = 2.0 * thrust / cfg.max_thrust - 1.0
        a[1:] = rates / np.asarray(cfg.max_body_rate)
        return np.clip(a, -1.0, 1.0)

    def _hover_action(self) -> NDArray[np.float32]:
        """Before the first radio message: level out and hold the weight (zero thrust on
        the ground, where the take-off has not started)."""
        if self.phase == "takeoff":
            return self._action(0.0, np.zeros(3))
        self._last_thrust = self.cfg.mass * 9.81
        return self._action(self._last_thrust, np.zeros(3))


class ReferencePolicy:
    """The paper's classical pipeline with SB3's ``predict`` interface.

    ``controller``: ``se3_drag`` (default), ``se3`` or ``pid``. Works on single or batched
    ``state`` (or ``vision``: its ``state`` part) observations; with a batch, each index keeps
    its own pipeline and ``episode_start`` resets it.
    """

    def __init__(self, config: PolicyConfig | None = None, controller: str = "se3_drag",
                 layout: ObsLayout = STATE_LAYOUT) -> None:
        if controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r}; choose one of "
                             f"{', '.join(CONTROLLERS)}")
        self.config = config or PolicyConfig()
        self.controller_name = controller
        self.layout = layout
        self._pipes: list[_Pipeline] = []

    @classmethod
    def from_env(cls, env: Any, controller: str = "se3_drag", **overrides: Any
                 ) -> ReferencePolicy:
        u = env.unwrapped
        if u.observation_mode == "privileged":
            raise ValueError("the reference policy reads the 'state' or 'vision' observation, "
                             "not 'privileged'")
        if u.action_mode != "ctbr":
            raise ValueError("the reference policy acts through action='ctbr'")
        return cls(PolicyConfig.from_env(env, **overrides), controller, u.layout)

    def reset(self) -> None:
        for p in self._pipes:
            p.reset()

    def pipeline(self, index: int = 0) -> _Pipeline:
        return self._pipes[index]

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], None]:
        obs = observation["state"] if isinstance(observation, dict) else observation
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        while len(self._pipes) < len(batch):
            self._pipes.append(_Pipeline(self.config, self.controller_name))
        if episode_start is not None:
            for i, start in enumerate(np.atleast_1d(episode_start)):
                if start:
                    self._pipes[i].reset()
        actions = np.stack([self._pipes[i].step(self.layout.decode(batch[i]))
                            for i in range(len(batch))])
        return (actions[0] if single else actions), None
