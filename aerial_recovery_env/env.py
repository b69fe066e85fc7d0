"""``AerialRecovery-v0``: land a quadrotor on a platform carried by a flying mother UAV."""

from __future__ import annotations

import math
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
import pybullet as pb
from gymnasium import spaces
from numpy.typing import NDArray

from .config import GRAVITY, QuadrotorParams, Scenario, make_scenario, validate
from .geometry import airframe_boxes, platform_boxes
from .mother import MotherState, MotherTrajectory
from .observation import NO_MESSAGE_AGE, PRIVILEGED_LAYOUT, STATE_LAYOUT, ObsLayout
from .quadrotor import Quadrotor, steady_flight_attitude
from .randomization import randomize
from .render import PlanarRenderer
from .rotations import quat_to_rot, quat_to_rot_rows, rot_to_quat
from .sensors import NavigationSensor, NavSolution, RadioLink
from .sim import BulletWorld
from .vision import (
    CAMERA_OFFSET_B,
    R_BC,
    CameraModel,
    TagDetection,
    TagDetector,
    TagFix,
    TagLayout,
    degrade,
    motion_blur,
    nested_tag_image,
)
from .wind import AirModel, downwash

OBSERVATION_MODES = ("state", "vision", "privileged")
ACTION_MODES = ("ctbr", "motors")
OUTCOMES = ("captured", "crashed_ground", "crashed_platform", "crashed_mother", "hard_landing",
            "out_of_bounds", "timeout")
AIRBORNE_HEIGHT = 0.3
"""CoG height (m) over its resting height above which the child counts as airborne."""
MAX_CAPTURE_TILT = math.radians(45.0)
"""Largest tilt (rad) of the child relative to the platform at which the magnet holds it.
At 11.5 m/s airspeed the child flies about 30 deg nose-down relative to the platform to hold
off the rotor drag, and touches down so; the 0.1 m height window is the binding limit (it
admits about 33 deg for the 0.4 m x 0.1 m airframe). This bound only rules out a child on
its side or upside down."""
EXPOSURE_TIME = 2.0
"""Correlation time (s) of the auto-exposure wander (``camera_exposure_variation``)."""
PLATFORM_CONTACT_TIMEOUT = 2.0
"""Seconds in contact with the platform without meeting the capture conditions before the
touchdown counts as a failed (off-zone) landing."""

REWARD_WEIGHTS = {
    "progress": 2.0,       # per metre of closing on the landing funnel (potential-based)
    "velocity": -0.005,    # per m/s of relative speed, weighted by closeness (per step: at
                           # 100 Hz it costs 0.5 v per second, below the 2 v of progress)
    "tilt": -0.02,         # per rad^2 of tilt
    "spin": -0.002,        # per (rad/s)^2 of body rate
    "action_rate": -0.01,  # per squared change of the normalised action
    "capture": 100.0,      # once, on capture, scaled by (1 - 0.5 landing_error / capture_radius)
    "failure": -50.0,      # once, on crash, hard landing or leaving the arena
}


class AerialRecoveryEnv(gym.Env):
    """Land the child quadrotor on the recovery platform on top of the flying mother UAV.

    The child takes off from the ground (or, in the ``*-terminal`` scenarios, starts at the
    safe height over the platform with its velocity matched), flies to the mother, and must
    touch down on her 2 m x 2 m platform gently enough and close enough to the centre for the
    electromagnet to hold it. Physics: PyBullet at ``physics_hz`` with the onboard rate loop at
    the same rate; the agent acts at ``control_hz``. See ``SPEC.md`` and the README.

    ## Action space
    ``Box(-1, 1, (4,), float32)``. Finite values outside ``[-1, 1]`` are clipped; NaN or inf
    raises ``ValueError``.

    * ``action="ctbr"`` (default, the paper's controller interface): ``a[0]`` collective
      thrust, ``-1`` = 0 N to ``+1`` = full thrust (48.4 N, thrust/weight 4.9; hover is about
      ``-0.595``); ``a[1:4]`` body rates (FLU), ``+-1`` = ``+-QuadrotorParams.max_body_rate``
      (6, 6, 3 rad/s), tracked by the onboard rate PI loop and mixer at the physics rate.
    * ``action="motors"``: four rotor-speed commands (FL, FR, RR, RL), ``-1`` = 0 to
      ``+1`` = 1100 rad/s, through the first-order motor lag.

    ## Observation space
    ``observation="state"``: what the onboard computer has, no ground truth (see
    :data:`aerial_recovery_env.observation.STATE_FIELDS` and the README's table), a
    ``float32`` vector, each field ``value / scale`` clipped to its bound.
    ``observation="privileged"``: the true relative state, for debugging and teacher policies
    only. Decode either with ``env.unwrapped.layout.decode(obs)``.

    ## Rewards
    A sum of named terms, each in ``info["reward_terms"]`` (weights in :data:`REWARD_WEIGHTS`):
    ``progress`` (closing on a landing funnel: the goal height over the platform is the
    horizontal distance, capped at the safe height), ``velocity`` (relative speed near the
    platform), ``tilt``, ``spin``, ``action_rate``, and once at the end ``capture`` or
    ``failure``.

    ## Episode end
    ``terminated`` on capture, crash (ground, platform off the capture zone, the mother's
    airframe), hard touchdown (relative speed above ``touchdown_speed_limit`` at first contact)
    or leaving the arena (``max_separation``, ``ceiling``); ``truncated`` only at
    ``time_limit``. ``info`` always has ``time_s``; at the end it has ``is_success``,
    ``outcome`` (one of :data:`OUTCOMES`), ``landing_error_m`` (horizontal distance of the CoG
    from the platform centre in P at capture, else NaN) and ``touchdown_speed_mps`` (relative
    speed at first platform contact, else NaN).

    ## Arguments
    ``scenario`` (a name in :data:`aerial_recovery_env.SCENARIOS` or a ``Scenario``),
    ``observation``, ``action``, ``render_mode`` (``"rgb_array"``: a chase-camera frame),
    ``child`` (a ``QuadrotorParams``), and any ``Scenario`` field as a keyword override.

    ## Version history
    * v0: first release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, scenario: str | Scenario = "hover", observation: str = "state",
                 action: str = "ctbr", render_mode: str | None = None,
                 child: QuadrotorParams | None = None, **overrides: Any) -> None:
        super().__init__()
        self.scenario = make_scenario(scenario, **overrides)
        self.base_scenario = self.scenario
        if observation not in OBSERVATION_MODES:
            raise ValueError(f"unknown observation mode {observation!r}; choose one of "
                             f"{', '.join(OBSERVATION_MODES)}")
        if action not in ACTION_MODES:
            raise ValueError(f"unknown action mode {action!r}; choose one of "
                             f"{', '.join(ACTION_MODES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; choose 'rgb_array' or None")
        self.child_params = child if child is not None else QuadrotorParams()
        validate(self.child_params)
        self.base_child_params = self.child_params
        self.observation_mode = observation
        self.action_mode = action
        self.render_mode = render_mode
        sc = self.scenario
        if observation == "vision" and not sc.camera:
            raise ValueError("observation='vision' needs the camera; do not set camera=False")
        self.layout: ObsLayout = PRIVILEGED_LAYOUT if observation == "privileged" else STATE_LAYOUT
        if observation == "vision":
            n = sc.image_size
            self.observation_space = spaces.Dict({
                "state": self.layout.space(),
                "image": spaces.Box(0, 255, shape=(n, n, 1), dtype=np.uint8)})
        else:
            self.observation_space = self.layout.space()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)

        self.control_dt = 1.0 / sc.control_hz
        self.physics_dt = 1.0 / sc.physics_hz
        self.world = BulletWorld(sc, self.child_params,
                                 renderer="egl" if sc.camera_renderer == "egl" else "tiny")
        self.camera_model = CameraModel(sc.camera_resolution, sc.camera_resolution,
                                        sc.camera_fov)
        self.tag_layout = TagLayout(sc.platform_size)
        if sc.camera:
            # built once: the detector and the renderer are reused across steps and resets
            self.detector = TagDetector(self.tag_layout, self.camera_model)
            self._planar = (PlanarRenderer(self.camera_model.matrix, sc.camera_resolution,
                                           sc.camera_resolution, airframe_boxes(),
                                           platform_boxes(sc), sc.platform_size,
                                           nested_tag_image())
                            if sc.camera_renderer == "planar" else None)
            self._projection = self.camera_model.projection_matrix()
        else:
            self._planar = None
        self.quad = Quadrotor(self.child_params)
        self._rest_height = self.child_params.half_extents[2]
        self.hover_action = np.array([2.0 * self.child_params.mass * GRAVITY
                                      / self.child_params.max_thrust - 1.0, 0, 0, 0],
                                     dtype=np.float32)
        self._wind = (0.0, 0.0, 0.0)
        self._max_steps = sc.max_episode_steps
        self._exposure_gain = 1.0
        self._started = False

    # ------------------------------------------------------------------------------------
    @property
    def max_episode_steps(self) -> int:
        return self.scenario.max_episode_steps

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        # one stream per subsystem, so switching a feature on leaves the others' draws alone
        seeds = self.np_random.integers(0, 2**63 - 1, size=7)
        rng_mother, rng_nav, rng_radio, rng_start, self._rng_camera, rng_wind, rng_dr = (
            np.random.default_rng(int(s)) for s in seeds)
        if self.base_scenario.randomize:
            self.scenario, self.child_params = randomize(self.base_scenario,
                                                         self.base_child_params, rng_dr)
            self.quad = Quadrotor(self.child_params)
        sc = self.scenario
        self.t = 0.0
        self.steps = 0
        self.mother = MotherTrajectory(sc, rng_mother)
        self.ms = self.mother.state(0.0)
        self.air = AirModel(sc, self.child_params, rng_wind, self.ms.velocity,
                            float(self.ms.position[2]), self.control_dt)
        self._wind = tuple(float(w) for w in self.air.wind)
        self.world.new_child(self.child_params)
        self._set_mother(self.ms)
        self._place_child(rng_start)
        self.nav = NavigationSensor(sc, rng_nav)
        self.radio = RadioLink(sc, rng_radio)
        self.radio.update(0.0, self.ms.position, self.ms.velocity)
        self.prev_action = (self.hover_action.copy() if self.action_mode == "ctbr"
                            and sc.start_mode == "above_platform"
                            else np.full(4, -1.0, dtype=np.float32))
        self.outcome: str | None = None
        self.touchdown_speed = math.nan
        self.landing_error = math.nan
        self._contact_time = 0.0
        self._started = True
        self._read_truth()
        self._phi = self._potential()
        self.nav_solution = self._measure()
        self.tag_fix: TagFix | None = None
        self.tag_seen_last_frame = False
        self.frames = 0
        self.last_gray: NDArray[np.uint8] | None = None
        self._image = np.zeros((sc.image_size, sc.image_size, 1), dtype=np.uint8)
        self._next_frame = 0.0
        self._log_exposure = 0.0
        self._exposure_gain = 1.0
        self._camera_update()
        return self._observation(), {"time_s": 0.0}

    def _set_mother(self, ms: MotherState) -> None:
        self.world.set_mother_state(ms.position, ms.quaternion, ms.velocity,
                                    ms.angular_velocity)

    def _place_child(self, rng: np.random.Generator) -> None:
        sc, cp = self.scenario, self.child_params
        jitter = np.zeros(3)
        vjit = np.zeros(3)
        if sc.start_jitter > 0.0:
            jitter[:2] = sc.start_jitter * rng.standard_normal(2)
            vjit[:2] = 0.1 * sc.start_jitter * rng.standard_normal(2)
        if sc.start_mode == "ground":
            p = np.asarray(sc.child_start, dtype=float) + jitter
            p[2] += self._rest_height
            r = np.eye(3)
            v = np.zeros(3)
            w = np.zeros(3)
            self.quad.reset(0.0)
            self.airborne = p[2] > self._rest_height + AIRBORNE_HEIGHT
        else:
            ms = self.ms
            p = (ms.platform_position + np.array([0.0, 0.0, sc.safe_height + self._rest_height])
                 + np.asarray(sc.child_start, dtype=float) + jitter)
            v = ms.velocity + vjit
            # steady flight alongside the mother: thrust balances gravity, her acceleration
            # and the rotor drag
            heading = math.atan2(ms.rotation[1, 0], ms.rotation[0, 0])
            r, thrust = steady_flight_attitude(cp, v, ms.acceleration, heading, self._wind)
            w = ms.angular_velocity.copy()
            self.quad.reset(math.sqrt(thrust / (4.0 * cp.thrust_coefficient)))
            self.airborne = True
        self.world.set_child_state(p, rot_to_quat(r), v, w)

    def set_child_state(self, position: Any, velocity: Any = (0.0, 0.0, 0.0),
                        rotation: Any = None, angular_velocity: Any = (0.0, 0.0, 0.0),
                        rotor_speed: float | None = None) -> None:
        """Put the child at a true state (W frame, SI), for tests and scripted starts.

        ``rotation`` is R_WB (identity if None); ``angular_velocity`` in W (rad/s);
        ``rotor_speed`` (rad/s) for all four rotors, hover speed if None. Call after
        ``reset()``; the next observation reflects it.
        """
        if not self._started:
            raise RuntimeError("call reset() before set_child_state()")
        r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        p = np.asarray(position, dtype=float)
        self.world.set_child_state(p, rot_to_quat(r), np.asarray(velocity, dtype=float),
                                   np.asarray(angular_velocity, dtype=float))
        self.quad.reset(self.child_params.hover_rotor_speed if rotor_speed is None
                        else float(rotor_speed))
        self.airborne = p[2] > self._rest_height + AIRBORNE_HEIGHT
        self._read_truth()
        self._phi = self._potential()
        self.nav_solution = self._measure()

    # ------------------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        al = np.asarray(action, dtype=np.float64).reshape(-1).tolist()
        if len(al) != 4:
            raise ValueError(f"action must have 4 entries, got shape {np.shape(action)}")
        if not all(map(math.isfinite, al)):
            raise ValueError(f"action must be finite; got {al} (NaN or inf); each entry "
                             "must lie in [-1, 1] (larger finite values are clipped)")
        al = [-1.0 if x < -1.0 else 1.0 if x > 1.0 else x for x in al]
        a = np.array(al)
        cp = self.child_params
        self._wind = tuple(self.air.step().tolist())
        if self.action_mode == "ctbr":
            br = cp.max_body_rate
            self._advance(0.5 * (al[0] + 1.0) * cp.max_thrust,
                          (al[1] * br[0], al[2] * br[1], al[3] * br[2]), None)
        else:
            self._advance(0.0, None, tuple(0.5 * (x + 1.0) * cp.max_rotor_speed for x in al))
        self.t = (self.steps + 1) * self.control_dt
        self.steps += 1
        self.ms = self.mother.state(self.t)
        if self.air.mother_moves:
            self.ms = self.ms.shifted(self.air.offset, self.air.offset_rate, self.air.offset_acc)
        if not self.world.captured:
            self._set_mother(self.ms)
        self.radio.update(self.t, self.ms.position, self.ms.velocity)
        self._read_truth()
        if self.outcome is None:
            self._check_bounds()
        self.nav_solution = self._measure()
        self._camera_update()

        terms = self._reward_terms(a)
        reward = float(sum(terms.values()))
        self.prev_action = a.astype(np.float32)
        terminated = self.outcome is not None
        truncated = not terminated and self.steps >= self._max_steps
        info: dict[str, Any] = {"time_s": self.t, "reward_terms": terms}
        if terminated or truncated:
            outcome = self.outcome if terminated else "timeout"
            info.update(is_success=outcome == "captured", outcome=outcome,
                        landing_error_m=self.landing_error,
                        touchdown_speed_mps=self.touchdown_speed)
        return self._observation(), reward, terminated, truncated, info

    def _advance(self, thrust: float, rates: tuple[float, float, float] | None,
                 rotor_cmd: tuple[float, ...] | None) -> None:
        """Run the physics for one control step (the hot path: Python floats only)."""
        world, quad, sc = self.world, self.quad, self.scenario
        dt = self.physics_dt
        m = self.child_params.mass
        dx, dy, dz = (m * d for d in self.child_params.rotor_drag)
        wnx, wny, wnz = self._wind
        weight = m * GRAVITY
        ms = self.ms
        pp, zp, vp = ms.platform_position, ms.rotation[:, 2], ms.platform_velocity
        near_dist = sc.platform_size + 1.0
        air = self.air
        local_air = air.local
        xp, yp = ms.rotation[:, 0], ms.rotation[:, 1]
        half_size = 0.5 * sc.platform_size
        near_height = self._rest_height + 0.4
        ground_height = self._rest_height + 0.4
        if rotor_cmd is not None:
            quad.command_rotor_speeds(rotor_cmd)
        captured = world.captured
        # bound PyBullet calls: the loop runs 500 times a simulated second
        cid, child = world.cid, world.child
        get_pose, get_vel = pb.getBasePositionAndOrientation, pb.getBaseVelocity
        apply_force, apply_torque = pb.applyExternalForce, pb.applyExternalTorque
        step_sim, world_frame = pb.stepSimulation, pb.WORLD_FRAME
        for k in range(sc.substeps):
            if self.outcome is not None and self.outcome != "captured":
                # a failed episode is over; keep the world frozen
                break
            pos, quat = get_pose(child, physicsClientId=cid)
            vel, angw = get_vel(child, physicsClientId=cid)
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rot_rows(*quat)
            if rates is not None:
                wb = (r00 * angw[0] + r10 * angw[1] + r20 * angw[2],
                      r01 * angw[0] + r11 * angw[1] + r21 * angw[2],
                      r02 * angw[0] + r12 * angw[1] + r22 * angw[2])
            else:
                wb = angw
            tz_b, tqx, tqy, tqz = quad.actuate(thrust, rates, wb, dt)
            if captured:
                continue
            # the child relative to the platform centre (coasting over the control step),
            # for the air near the platform and for the contact checks below
            tk = k * dt
            rx = pos[0] - pp[0] - vp[0] * tk
            ry = pos[1] - pp[1] - vp[1] * tk
            rz = pos[2] - pp[2] - vp[2] * tk
            h_over = rx * zp[0] + ry * zp[1] + rz * zp[2]
            vrx, vry, vrz = vel[0] - wnx, vel[1] - wny, vel[2] - wnz
            if local_air:
                px = rx * xp[0] + ry * xp[1] + rz * xp[2]
                py = rx * yp[0] + ry * yp[1] + rz * yp[2]
                # downwash: the air moves down, so the child's air-relative velocity rises
                vrz += downwash(h_over, math.hypot(px, py), air.wake_speed, air.wake_radius)
                over = abs(px) <= half_size and abs(py) <= half_size and h_over > -0.2
                # axial inflow from vertical air motion only: the edgewise flow of forward
                # flight is in the paper's thrust and rotor-drag model already
                tz_b *= air.thrust_factor(h_over if over else pos[2], r22 * vrz)
            # rotor drag -m D R^T v_rel in the body frame, then everything to W
            fbx = -dx * (r00 * vrx + r10 * vry + r20 * vrz)
            fby = -dy * (r01 * vrx + r11 * vry + r21 * vrz)
            fbz = tz_b - dz * (r02 * vrx + r12 * vry + r22 * vrz)
            force = (r00 * fbx + r01 * fby + r02 * fbz,
                     r10 * fbx + r11 * fby + r12 * fbz,
                     r20 * fbx + r21 * fby + r22 * fbz - weight)
            torque = (r00 * tqx + r01 * tqy + r02 * tqz,
                      r10 * tqx + r11 * tqy + r12 * tqz,
                      r20 * tqx + r21 * tqy + r22 * tqz)
            apply_force(child, -1, force, pos, world_frame, physicsClientId=cid)
            apply_torque(child, -1, torque, world_frame, physicsClientId=cid)
            step_sim(physicsClientId=cid)
            # contact checks only where contact is possible
            near_mother = h_over < near_height and rx * rx + ry * ry < near_dist * near_dist
            near_ground = pos[2] < ground_height
            if not self.airborne and pos[2] > self._rest_height + AIRBORNE_HEIGHT:
                self.airborne = True
            if near_mother or near_ground:
                self._judge_contacts(near_ground, near_mother, vel)

    def _judge_contacts(self, near_ground: bool, near_mother: bool,
                        vel_before: tuple[float, float, float]) -> None:
        contacts = self.world.child_contacts(near_ground, near_mother)
        if not contacts:
            return
        kinds = {c.other for c in contacts}
        if "airframe" in kinds:
            self.outcome = "crashed_mother"
            return
        if "ground" in kinds and self.airborne:
            self.outcome = "crashed_ground"
            return
        if "platform" not in kinds or self.outcome == "captured":
            return
        sc = self.scenario
        pos, quat, _, _ = self.world.child_state()
        p = np.asarray(pos)
        p_wp, r_wp, v_wp, w_wp = self.world.platform_pose()
        if math.isnan(self.touchdown_speed):
            v_rel = np.asarray(vel_before) - (v_wp + np.cross(w_wp, p - p_wp))
            self.touchdown_speed = float(np.linalg.norm(v_rel))
            if self.touchdown_speed > sc.touchdown_speed_limit:
                self.outcome = "hard_landing"
                return
        rel = r_wp.T @ (p - p_wp)  # CoG in the platform frame
        if abs(rel[0]) > sc.capture_radius or abs(rel[1]) > sc.capture_radius:
            self.outcome = "crashed_platform"
            return
        r_pb = r_wp.T @ quat_to_rot(quat)
        tilt = math.acos(max(-1.0, min(1.0, float(r_pb[2, 2]))))
        if abs(rel[2] - self._rest_height) <= sc.capture_height and tilt <= MAX_CAPTURE_TILT:
            self.outcome = "captured"
            self.landing_error = float(math.hypot(rel[0], rel[1]))
            self.world.capture()
            return
        self._contact_time += self.physics_dt
        if self._contact_time > PLATFORM_CONTACT_TIMEOUT:
            self.outcome = "crashed_platform"

    def _check_bounds(self) -> None:
        sc = self.scenario
        d = self.true_p - self.ms.platform_position
        if math.hypot(d[0], d[1]) > sc.max_separation or self.true_p[2] > sc.ceiling:
            self.outcome = "out_of_bounds"
        elif self.true_p[2] < -1.0:
            self.outcome = "crashed_ground"  # through the ground: numerically lost

    # ------------------------------------------------------------------------------------
    def _read_truth(self) -> None:
        pos, quat, vel, angw = self.world.child_state()
        self.true_p = np.asarray(pos)
        self.true_v = np.asarray(vel)
        self.true_r = quat_to_rot(quat)
        self.true_omega_b = self.true_r.T @ np.asarray(angw)

    def _measure(self) -> NavSolution:
        return self.nav.measure(self.control_dt, self.true_p, self.true_v, self.true_r,
                                self.true_omega_b)

    # ------------------------------------------------------------------------------------
    def render_camera(self) -> NDArray[np.uint8]:
        """The downward camera's full-resolution grayscale image of the true scene now,
        before noise and blur (H, W) uint8."""
        p_wc = self.true_p + self.true_r @ CAMERA_OFFSET_B
        r_wc = self.true_r @ R_BC
        if self._planar is not None:
            p_wp, r_wp, _, _ = self.world.platform_pose()
            # the mother's CoG pose follows from the platform link's (fixed offset along z)
            return self._planar.render(p_wc, r_wc, p_wp - self.scenario.platform_height
                                       * r_wp[:, 2], r_wp, p_wp, r_wp)
        n = self.scenario.camera_resolution
        view = self.camera_model.view_matrix(self.true_p, self.true_r)
        rgb = self.world.render(n, n, view, self._projection)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)

    def grab_frame(self, rng: np.random.Generator | None = None
                   ) -> tuple[NDArray[np.uint8], list[TagDetection]]:
        """One camera frame of the true scene now, with the configured noise and motion
        blur, and the detector's tags in it. Changes no environment state (``rng`` defaults
        to a fixed-seed generator); the environment calls it at the camera rate."""
        if not self.scenario.camera:
            raise RuntimeError("the camera is off (camera=False)")
        sc = self.scenario
        rng = np.random.default_rng(0) if rng is None else rng
        gain = self._exposure_gain
        blur, angle = motion_blur(self.camera_model.fx, sc.camera_exposure_time * gain,
                                  self.true_omega_b)
        gray = degrade(self.render_camera(), rng, sc.camera_noise, blur, angle, exposure=gain)
        return gray, self.detector.detect(gray)

    def _camera_update(self) -> None:
        """Take a frame if one is due: render, degrade, detect, and hold the newest fix."""
        sc = self.scenario
        if not sc.camera or self.t + 1e-9 < self._next_frame:
            return
        self._next_frame += 1.0 / sc.camera_rate_hz
        rng = self._rng_camera
        if sc.camera_exposure_variation > 0.0:
            # auto-exposure wander: log gain is Gauss-Markov with a 2 s correlation time
            a = math.exp(-1.0 / (sc.camera_rate_hz * EXPOSURE_TIME))
            self._log_exposure = a * self._log_exposure + sc.camera_exposure_variation * \
                math.sqrt(1.0 - a * a) * float(rng.standard_normal())
            self._exposure_gain = math.exp(self._log_exposure)
        if sc.camera_dropout > 0.0 and rng.random() < sc.camera_dropout:
            self.tag_seen_last_frame = False
            return
        gray, detections = self.grab_frame(rng)
        self.last_gray = gray
        self.frames += 1
        best = TagDetector.best(detections)
        self.tag_seen_last_frame = best is not None
        if best is not None:
            self.tag_fix = TagFix(self.t, best.level, best.position_b)
        if self.observation_mode == "vision":
            n = sc.image_size
            small = cv2.resize(gray, (n, n), interpolation=cv2.INTER_AREA)
            self._image = small.reshape(n, n, 1)

    def _tag_values(self) -> dict[str, Any]:
        fix = self.tag_fix
        if fix is None:
            return {"tag_detected": 0.0, "tag_position": np.zeros(3),
                    "tag_age": NO_MESSAGE_AGE, "tag_level": 0.0}
        return {"tag_detected": float(self.tag_seen_last_frame), "tag_position": fix.position_b,
                "tag_age": self.t - fix.stamp, "tag_level": float(fix.level)}

    def _observation(self) -> Any:
        if self.observation_mode == "privileged":
            ms = self.ms
            return self.layout.encode({
                "platform_relative_position": ms.platform_position - self.true_p,
                "platform_relative_velocity": ms.platform_velocity - self.true_v,
                "rotation": self.true_r.reshape(-1),
                "body_rate": self.true_omega_b,
                "platform_normal": ms.rotation[:, 2],
                "rotor_speed": np.asarray(self.quad.rotor_speeds),
                "last_action": self.prev_action,
            })
        nav, msg = self.nav_solution, self.radio.latest
        if msg is None:
            rel, vel, age = np.zeros(3), np.zeros(3), NO_MESSAGE_AGE
        else:
            rel, vel, age = msg.position - nav.position, msg.velocity, self.t - msg.stamp
        state = self.layout.encode({
            "position": nav.position, "velocity": nav.velocity,
            "rotation": nav.rotation.reshape(-1), "body_rate": nav.body_rate,
            "mother_relative_position": rel, "mother_velocity": vel, "radio_age": age,
            "last_action": self.prev_action, **self._tag_values(),
        })
        if self.observation_mode == "vision":
            return {"state": state, "image": self._image.copy()}
        return state

    # ------------------------------------------------------------------------------------
    def _funnel_distance(self) -> float:
        """Distance to the landing funnel: goal height = horizontal distance, capped."""
        ms = self.ms
        rel = ms.rotation.T @ (self.true_p - ms.platform_position)
        d_xy = math.hypot(rel[0], rel[1])
        goal_h = self._rest_height + min(d_xy, self.scenario.safe_height)
        return math.hypot(d_xy, rel[2] - goal_h)

    def _potential(self) -> float:
        return -self._funnel_distance()

    def _reward_terms(self, a: NDArray[np.float64]) -> dict[str, float]:
        w = REWARD_WEIGHTS
        phi = self._potential()
        progress = w["progress"] * (phi - self._phi)
        self._phi = phi
        ms = self.ms
        d = self.true_p - ms.platform_position
        closeness = math.exp(-math.hypot(d[0], d[1]) / 3.0)
        dv = self.true_v - ms.platform_velocity
        v_rel = math.sqrt(float(dv @ dv))
        tilt = math.acos(max(-1.0, min(1.0, float(self.true_r[2, 2]))))
        terms = {
            "progress": progress,
            "velocity": w["velocity"] * v_rel * closeness,
            "tilt": w["tilt"] * tilt * tilt,
            "spin": w["spin"] * float(self.true_omega_b @ self.true_omega_b),
            "action_rate": w["action_rate"] * float(np.sum((a - self.prev_action) ** 2)),
            "capture": 0.0,
            "failure": 0.0,
        }
        if self.outcome == "captured":
            terms["capture"] = w["capture"] * (
                1.0 - 0.5 * self.landing_error / self.scenario.capture_radius)
        elif self.outcome is not None:
            terms["failure"] = w["failure"]
        return terms

    # ------------------------------------------------------------------------------------
    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        import pybullet as pb

        p = self.true_p if self._started else np.zeros(3)
        r = self.true_r if self._started else np.eye(3)
        fwd = np.array([r[0, 0], r[1, 0], 0.0])
        n = np.linalg.norm(fwd)
        fwd = fwd / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
        eye = p - 5.0 * fwd + np.array([0.0, 0.0, 2.5])
        view = pb.computeViewMatrix(eye.tolist(), p.tolist(), [0, 0, 1],
                                    physicsClientId=self.world.cid)
        proj = pb.computeProjectionMatrixFOV(60.0, 4.0 / 3.0, 0.1, 300.0,
                                             physicsClientId=self.world.cid)
        return self.world.render(480, 360, view, proj)

    def close(self) -> None:
        if hasattr(self, "world"):
            self.world.close()
