"""``AerialRecovery-v0``: land a quadrotor on a platform carried by a flying mother UAV.

The environment class composes the parts and owns the step order; each job is elsewhere:
the PyBullet world (:mod:`.sim`), the child's force model (:mod:`.quadrotor`), the mother's
motion (:mod:`.mother`), the air (:mod:`.wind`), the sensors (:mod:`.sensors`), the outcome
rules (:mod:`.outcome`), the reward (:mod:`.reward`) and the action scaling (:mod:`.actions`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .actions import CommandLink, CtbrScaling, command_table, parse_action
from .config import QuadrotorParams, Scenario, make_scenario, validate
from .lifecycle import PicklesByArguments, RealTimeClock
from .mother import MotherState, MotherTrajectory
from .observation import ObsLayout, privileged_values
from .outcome import OUTCOMES, ContactZone, TouchdownJudge
from .plant import Plant, draw_plant
from .quadrotor import ChildDynamics, RateGyro
from .randomization import randomize
from .reward import Reward
from .rotations import quat_to_rot, quat_to_rot_rows, rot_to_quat
from .sensors import SENSORS, Sensor, observation_layout
from .sim import BulletWorld
from .start import start_state
from .truth import Truth
from .wind import AirModel

OBSERVATION_MODES = ("state", "vision", "privileged")
ACTION_MODES = ("ctbr", "motors")
RENDER_MODES = (None, "rgb_array", "human")
STREAMS = ("mother", "navigation", "radio", "start", "camera", "wind", "randomization",
           "command", "gyro", "plant")
"""The episode's named random streams, drawn in this order from the reset seed (a sensor
registered later with a new stream name gets one appended, leaving these alone)."""

__all__ = ["ACTION_MODES", "OBSERVATION_MODES", "OUTCOMES", "STREAMS", "AerialRecoveryEnv"]


class AerialRecoveryEnv(PicklesByArguments, gym.Env):
    """Land the child quadrotor on the recovery platform on top of the flying mother UAV.

    The child takes off from the ground (or, in the ``*-terminal`` scenarios, starts at the
    safe height over the platform with its velocity matched), flies to the mother, and must
    touch down on her 2 m x 2 m platform gently enough and close enough to the centre for the
    electromagnet to hold it. Physics: PyBullet at ``physics_hz`` with the onboard rate loop at
    the same rate; the agent acts at ``control_hz``. See ``docs/design.md`` and the README.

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
    :data:`aerial_recovery_env.sensors.STATE_FIELDS` and the README's table), a
    ``float32`` vector, each field ``value / scale`` clipped to its bound.
    ``observation="privileged"``: the true relative state, for debugging and teacher policies
    only. Decode either with ``env.unwrapped.layout.decode(obs)``.

    ## Rewards
    A sum of named terms, each in ``info["reward_terms"]`` (weights in
    :data:`aerial_recovery_env.reward.REWARD_WEIGHTS`):
    ``progress`` (closing on a landing funnel: the goal height over the platform is the
    horizontal distance, capped at the safe height), ``velocity`` (relative speed near the
    platform), ``tilt``, ``spin``, ``action_rate``, and once at the end ``capture`` or
    ``failure``.

    ## Episode end
    ``terminated`` on capture, crash (ground, platform off the capture zone, the mother's
    airframe), hard touchdown (relative speed above ``touchdown_speed_limit`` at first contact)
    or leaving the arena (``max_separation``, ``ceiling``); ``truncated`` only at
    ``time_limit``. ``info`` always has ``time_s``; at the end it has ``is_success``,
    ``outcome`` (one of :data:`aerial_recovery_env.outcome.OUTCOMES`; the rules are in
    :mod:`aerial_recovery_env.outcome`), ``landing_error_m`` (horizontal distance of the CoG
    from the platform centre in P at capture, else NaN) and ``touchdown_speed_mps`` (relative
    speed at first platform contact, else NaN).

    ## Ground truth
    :meth:`truth`: a frozen :class:`~aerial_recovery_env.truth.Truth` of the true state (for
    scoring, plots and tests, never for a policy). ``env.sensors``: the sensors by name.

    ## Arguments
    ``scenario`` (a name in :data:`aerial_recovery_env.SCENARIOS` or a ``Scenario``),
    ``observation``, ``action``, ``render_mode`` (``"rgb_array"``: a chase-camera frame per
    step, ``render_fps`` = ``control_hz``; ``"human"``: PyBullet's GUI window, the camera
    following the child, in real time), ``child`` (a ``QuadrotorParams``), and any
    ``Scenario`` field as a keyword override. It pickles as these arguments
    (:mod:`~aerial_recovery_env.lifecycle`).

    ## Version history
    * v0: first release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(self, scenario: str | Scenario = "hover", observation: str = "state",
                 action: str = "ctbr", render_mode: str | None = None,
                 child: QuadrotorParams | None = None, **overrides: Any) -> None:
        super().__init__()
        self._init_args = {"scenario": scenario, "observation": observation, "action": action,
                           "render_mode": render_mode, "child": child, **overrides}
        self.scenario = make_scenario(scenario, **overrides)
        self.base_scenario = self.scenario
        for setting, value, allowed in (("observation mode", observation, OBSERVATION_MODES),
                                        ("action mode", action, ACTION_MODES),
                                        ("render_mode", render_mode, RENDER_MODES)):
            if value not in allowed:
                raise ValueError(f"unknown {setting} {value!r}; choose one of "
                                 f"{', '.join(map(str, allowed))}")
        self.child_params = child if child is not None else QuadrotorParams()
        """The nominal vehicle: what a policy may know (the vehicle flown is drawn around it
        per episode: ``truth().plant``)."""
        validate(self.child_params)
        self.observation_mode = observation
        self.action_mode = action
        self.render_mode = render_mode
        sc = self.scenario
        if observation == "vision" and not sc.camera:
            raise ValueError("observation='vision' needs the camera; do not set camera=False")
        self.layout: ObsLayout
        self.layout, self.observation_space = observation_layout(observation, sc.image_size)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)

        self.control_dt = 1.0 / sc.control_hz
        self.physics_dt = 1.0 / sc.physics_hz
        self.metadata = {**self.metadata, "render_fps": sc.control_hz}
        self.world = BulletWorld(sc, self.child_params, gui=render_mode == "human",
                                 renderer="egl" if sc.camera_renderer == "egl" else "tiny")
        self._clock = RealTimeClock()
        self.sensors: dict[str, Sensor] = {}
        for name, cls in SENSORS.items():
            sensor = cls()
            sensor.attach(sc, self.child_params, self.world, observation)
            self.sensors[name] = sensor
        self._streams = STREAMS + tuple(dict.fromkeys(
            c.stream for c in SENSORS.values() if c.stream and c.stream not in STREAMS))
        self.dynamics = ChildDynamics(self.child_params)
        self._plant = Plant(self.child_params, (1.0, 1.0, 1.0, 1.0))
        self._rest_height = self.child_params.half_extents[2]
        self.scaling = CtbrScaling(self.child_params.max_thrust, self.child_params.max_body_rate)
        self.hover_action = self.scaling.hover(self.child_params.mass)
        self.judge = TouchdownJudge(sc, self._rest_height, self.physics_dt,
                                    self.child_params.half_extents)
        self.reward_model = Reward(self._rest_height)
        self._wind = (0.0, 0.0, 0.0)
        self._cmds = np.empty((sc.substeps, 4))  # the physics steps' commands, reused
        self._max_steps = sc.max_episode_steps
        self._started = False
        self.batch_sync: Any = None
        """Set while a batched vector environment holds this one's state ahead of it
        (:mod:`.batch`): called, it brings the environment up to date."""

    # ------------------------------------------------------------------------------------
    @property
    def max_episode_steps(self) -> int:
        return self.scenario.max_episode_steps

    @property
    def step_limit(self) -> int:
        """The step at which this environment truncates its episodes."""
        return self._max_steps

    @property
    def wind(self) -> tuple[float, float, float]:
        """The air velocity at the formation this control step (m/s, W)."""
        return self._wind

    @wind.setter
    def wind(self, value: tuple[float, float, float]) -> None:
        self._wind = value

    def mother_now(self) -> MotherState:
        """The mother's state at this step's time as the step makes it (her motion, shifted
        by her gust response where she has one)."""
        ms = self.mother.state(self.t)
        if self.air.mother_moves:
            ms = ms.shifted(self.air.offset, self.air.offset_rate, self.air.offset_acc)
        return ms

    def resume(self) -> None:
        """The world's mother and the truth made from the state as it stands (after a
        batched vector environment wrote it back, :mod:`.batch`)."""
        self._set_mother()
        self._read_truth()
        self._snapshot()

    def truth(self) -> Truth:
        """The true state after the last ``reset``/``step`` (ground truth: for scoring,
        plots and tests, never for a policy)."""
        if not self._started:
            raise RuntimeError("call reset() before truth()")
        if self.batch_sync is not None:
            self.batch_sync()
        return self._truth

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self.world.check_open()
        if self.batch_sync is not None:
            self.batch_sync()
        super().reset(seed=seed)
        # one stream per subsystem, so switching a feature on leaves the others' draws alone
        seeds = self.np_random.integers(0, 2**63 - 1, size=len(self._streams))
        rngs = {name: np.random.default_rng(int(s)) for name, s in zip(self._streams, seeds)}
        vehicle = self.child_params
        if self.base_scenario.randomize:
            self.scenario, vehicle = randomize(self.base_scenario, self.child_params,
                                               rngs["randomization"])
        sc = self.scenario
        plant = draw_plant(vehicle, sc, rngs["plant"])
        if plant != self._plant:
            self._plant = plant
            self.dynamics.set_plant(self.child_params, plant)
        flown = plant.params
        self.t = 0.0
        self.steps = 0
        self.mother = MotherTrajectory(sc, rngs["mother"])
        self.ms = self.mother.state(0.0)
        self.air = AirModel(sc, flown, rngs["wind"], self.ms.velocity,
                            float(self.ms.position[2]), self.control_dt)
        self._wind = tuple(float(w) for w in self.air.wind)
        self.world.new_child(flown)
        self.contact_zone = ContactZone(sc, flown, self._rest_height, self.physics_dt)
        self._set_mother()
        self.judge.reset(airborne=self._place_child(rngs["start"]), scenario=sc)
        self.prev_action = (self.hover_action.copy() if self.action_mode == "ctbr"
                            and sc.start_mode == "above_platform"
                            else np.full(4, -1.0, dtype=np.float32))
        self.dynamics.gyro = RateGyro.of(sc, self.physics_dt, rngs["gyro"])
        # the autopilot holds the start action until the first command arrives
        self.link = CommandLink.of(sc, rngs["command"], self.prev_action.tolist())
        self._started = True
        self._read_truth()
        self.reward_model.reset(sc, self._p, self.ms)
        self._snapshot()
        for sensor in self.sensors.values():
            sensor.reset(sc, rngs.get(sensor.stream or "", None), self._truth)
            sensor.sense(self._truth)
        if self.render_mode == "human":
            self.render()
        return self._observation(), {"time_s": 0.0}

    def _set_mother(self) -> None:
        ms = self.ms
        self.world.set_mother_state(ms.position, ms.quaternion, ms.velocity,
                                    ms.angular_velocity)

    def _place_child(self, rng: np.random.Generator) -> bool:
        """The start state of the scenario; returns whether the child starts airborne."""
        st = start_state(self.scenario, self._plant.params, self.ms, self._wind,
                         self._rest_height, rng)
        self.dynamics.actuator.reset(st.rotor_speed)
        self.world.set_child_state(st.position, rot_to_quat(st.rotation), st.velocity,
                                   st.angular_velocity)
        return st.in_flight or self.judge.is_airborne_height(st.position[2])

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
        if self.batch_sync is not None:
            self.batch_sync()
        r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        p = np.asarray(position, dtype=float)
        self.world.set_child_state(p, rot_to_quat(r), np.asarray(velocity, dtype=float),
                                   np.asarray(angular_velocity, dtype=float))
        self.dynamics.actuator.reset(self._plant.params.hover_rotor_speed if rotor_speed is None
                                     else float(rotor_speed))
        self.judge.airborne = self.judge.is_airborne_height(p[2])
        self._read_truth()
        self.reward_model.reset(self.scenario, self._p, self.ms)
        self._snapshot()
        for sensor in self.sensors.values():
            sensor.sense(self._truth)

    # ------------------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self.world.check_open()
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self.batch_sync is not None:
            self.batch_sync()
        al = parse_action(action)
        a = np.array(al)
        self._wind = tuple(self.air.step().tolist())
        if not self.judge.failed:  # a failed episode is over; keep the world frozen
            n = self.scenario.substeps
            # through the command link the step is flown in pieces, each under the command
            # the autopilot holds from its first physics step on
            pieces = ([(0, n, al)] if self.link is None
                      else self.link.send_and_split(self.t, al, self.physics_dt, n))
            self._advance(pieces, n, self.world.captured)
        return self.conclude_step(a)

    def conclude_step(self, a: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        """The step after its physics: time, the mother, the truth, the bounds, the reward,
        the sensors, the flags and the observation (``a``: the clipped action, float64)."""
        self.t = (self.steps + 1) * self.control_dt
        self.steps += 1
        self.ms = self.mother_now()
        if not self.world.captured:
            self._set_mother()
        self._read_truth()
        judge = self.judge
        if judge.outcome is None:
            judge.bounds(self._p, self.ms.platform_position)
        terms = self.reward_model.terms(self._p, self._v, self._r, self._omega_b, self.ms, a,
                                        self.prev_action, judge.outcome, judge.landing_error)
        reward = float(sum(terms.values()))
        self.prev_action = a.astype(np.float32)
        self._snapshot()
        for sensor in self.sensors.values():
            sensor.sense(self._truth)
        terminated = judge.outcome is not None
        truncated = not terminated and self.steps >= self._max_steps
        info: dict[str, Any] = {"time_s": self.t, "reward_terms": terms}
        if terminated or truncated:
            info.update(judge.final_info())
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def _advance(self, pieces: list[tuple[int, int, list[float]]], n: int,
                 captured: bool) -> None:
        """Run the ``n`` physics steps of the control step, each ``(first, count, action)``
        piece under its clipped action: in free flight the compiled step, else the world with
        the contact rules after each physics step (``captured``: as at the step's start)."""
        sc, world = self.scenario, self.world
        if self.dynamics.gyro is not None:
            self.dynamics.gyro.draw(n)
        ctbr = self.action_mode == "ctbr"
        cmds = command_table(pieces, n, self.scaling if ctbr else None, self.child_params,
                             self._cmds)
        substep = self.dynamics.control_step(cmds, ctbr, self._wind, self.ms, self.air,
                                             sc.platform_size, self.physics_dt, captured)
        body, top, first = None, 0.0, 0
        if sc.free_flight and not captured:
            body, top, first = self.dynamics.fly(n, *world.child_state(), self.contact_zone.array)
        self.finish_physics(n, substep, first, body, top)

    def finish_physics(self, n: int, substep: Any, first: int, body: Any, top: float) -> None:
        """The control step's physics from step ``first`` on, the ``first`` before flown by
        the compiled step to ``body`` (13 floats), ``top`` the highest height one started at."""
        world, judge = self.world, self.judge
        if first:
            # nothing to touch in these: compiled; then the world holds it (and her coast)
            if judge.touching:
                judge.contact_lost()
            judge.airborne = judge.airborne or judge.is_airborne_height(top)
            b = body.tolist()
            world.set_child_state(b[0:3], b[3:7], b[7:10], b[10:13])
            if first == n:
                return
            world.set_mother_state(*self.ms.coasted(first * self.physics_dt))
        near_h, near_r2 = self.contact_zone.near_h, self.contact_zone.near_r ** 2

        def after(out: tuple, pos: tuple, vel: tuple) -> bool:
            rx, ry, h_over = out[2], out[3], out[4]
            # contact checks only where contact is possible (over the platform, the ground)
            near_mother = h_over < near_h and rx * rx + ry * ry < near_r2
            near_ground = pos[2] < near_h
            if not judge.airborne and judge.is_airborne_height(pos[2]):
                judge.airborne = True
            if near_mother or near_ground:
                self._judge_contacts(near_ground, near_mother, vel)
            elif judge.touching:
                judge.contact_lost()
            return judge.failed

        world.advance_child(n, substep, after, first)

    def _judge_contacts(self, near_ground: bool, near_mother: bool,
                        vel_before: tuple[float, float, float]) -> None:
        if not self.judge.contacts(self.world.contact_kinds(near_ground, near_mother)):
            return
        pos, quat, _, _ = self.world.child_state()
        self.judge.platform_contact(np.asarray(pos), quat_to_rot(quat), vel_before,
                                    *self.world.platform_pose())
        if self.judge.outcome == "captured":
            self.world.capture()

    # ------------------------------------------------------------------------------------
    def _read_truth(self) -> None:
        pos, quat, vel, angw = self.world.child_state()
        self._p = np.array(pos)
        self._v = np.array(vel)
        r = quat_to_rot_rows(*quat)
        self._r = np.array(r).reshape(3, 3)
        wx, wy, wz = angw  # R^T omega_W in plain floats (cheaper than NumPy at this size)
        self._omega_b = np.array([r[0] * wx + r[3] * wy + r[6] * wz,
                                  r[1] * wx + r[4] * wy + r[7] * wz,
                                  r[2] * wx + r[5] * wy + r[8] * wz])

    def _snapshot(self) -> None:
        j = self.judge
        self._truth = Truth(self.t, self._p, self._v, self._r, self._omega_b,
                            tuple(self.dynamics.rotor_speeds), self.ms, self._wind,
                            self.prev_action, j.outcome, j.touchdown_speed, j.landing_error,
                            j.airborne, self.world.captured, self._plant)

    # ------------------------------------------------------------------------------------
    def _observation(self) -> Any:
        if self.observation_mode == "privileged":
            return self.layout.encode(privileged_values(self._truth))
        values: dict[str, Any] = {}
        for sensor in self.sensors.values():
            sensor.contribute(values)
        state = self.layout.encode(values)
        if self.observation_mode == "vision":
            return {"state": state, "image": self.sensors["camera"].image.copy()}
        return state

    # ------------------------------------------------------------------------------------
    def render(self) -> NDArray[np.uint8] | None:
        """``rgb_array``: the chase camera's frame; ``human`` (called by ``step``): the
        window's camera follows the child, in real time."""
        self.world.check_open()
        if self.batch_sync is not None:
            self.batch_sync()
        p = self._p if self._started else np.zeros(3)
        r = self._r if self._started else np.eye(3)
        if self.render_mode == "rgb_array":
            return self.world.render_chase(p, r)
        if self.render_mode == "human":
            self.world.show(p, r)
            self._clock.hold(self.t if self._started else 0.0)
        return None

    def close(self) -> None:
        if hasattr(self, "world"):
            self.world.close()
