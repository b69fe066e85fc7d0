"""What a learned agent sees and how its action reaches the environment.

An :class:`Adapter` sits between the environment's ``state`` (or ``vision``) observation and
an SB3 model, in training (as the :class:`AgentEnv` wrapper) and in evaluation (inside
:class:`agents.checkpoint.SB3Policy`), so both see exactly the same transformation:

* **features**: chosen fields of the state vector, as the environment scales them, plus
  optionally the reference pipeline's Kalman-filter estimate of the platform relative to the
  child (``platform_estimate``: relative position / 5 m and velocity / 5 m/s, clipped to
  +-10, and a flag that the filter has started), optionally its recent past (``history``
  samples of the relative position and velocity, ``history_stride`` control steps apart: the
  memory a policy needs to know how long the child has held steady over the platform, which
  is when the reference commands its landing), optionally that timer itself
  (``steady_clock``: the seconds for which the estimate has met the reference's steady
  condition), optionally the acceleration that the nominal model does not explain
  (``disturbance``: the reference's disturbance observer run on the child's own velocity,
  attitude and last thrust; in wind the largest part of the command that no single
  observation carries) and, for a residual agent, the reference's own action;
* optionally all of it in the child's **heading frame** (``heading_frame``: world vectors
  turned by minus the child's yaw, the attitude as roll and pitch only), so that a policy
  flying a circle, whose heading turns through every angle, meets the same situation at
  every heading instead of having to learn the rotation itself;
* **action**: the agent's ``[-1, 1]^4`` output, optionally low-pass filtered
  (``smoothing``: weight of the previous output), scaled per axis (``action_scale``) and
  added to a base action: the hover command, or the reference pipeline's ``ctbr`` command for a
  **residual** agent, so that learning starts from a policy that already lands; the sum is
  clipped to the action space;
* optionally, for training only, the environment's **privileged** vector (the true state)
  after the features (``privileged_critic``), read by the critic of an asymmetric
  actor-critic and never by the actor (:mod:`agents.asymmetric`); zeros at evaluation;
* **action repeat**: the agent decides every ``action_repeat`` control steps (the base is
  recomputed at every step, so a residual correction rides on the live reference).

Everything here is deterministic given the observations: no random numbers.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from aerial_recovery_env.actions import CtbrScaling
from aerial_recovery_env.config import GRAVITY
from aerial_recovery_env.observation import PRIVILEGED_LAYOUT, privileged_values
from aerial_recovery_env.sensors import STATE_LAYOUT
from baselines.control import CONTROLLERS
from baselines.gust import DisturbanceObserver
from baselines.mission import SteadyTest
from baselines.reference import ReferencePolicy
from baselines.settings import PolicyConfig
from baselines.tracker import PlatformTracker

ESTIMATE_SCALE = 5.0
"""Scale (m, m/s) of the platform-estimate features."""
ESTIMATE_BOUND = 10.0
WORLD_VECTORS = ("position", "velocity", "mother_relative_position", "mother_velocity")
"""The state's fields that are 3-vectors in the world frame (turned by ``heading_frame``)."""


@dataclass(frozen=True)
class AdapterConfig:
    """How an agent observes and acts (stored with every checkpoint as ``agent.json``)."""

    fields: tuple[str, ...] = ("velocity", "rotation", "body_rate", "last_action")
    """Fields of the environment's state vector passed through (as the env scales them)."""
    platform_estimate: bool = True
    """Append the Kalman-filter estimate of the platform relative to the child."""
    estimate_uses_tags: bool = False
    """Feed the filter the camera's tag fixes too (else the radio only)."""
    estimate_near: float = 0.0
    """With ``platform_estimate``: also append the estimate's relative position and velocity
    through ``tanh(x / estimate_near)`` (m, m/s; 0: not), fine near the platform where the
    landing is decided and saturated far from it. The plain features span the whole
    approach (tens of metres), so after normalisation a decimetre over the platform is a
    hundredth of a unit."""
    residual: bool = False
    """Base action = the reference pipeline's command (else the hover command)."""
    controller: str = "se3_drag"
    """The reference pipeline's tracking controller, for a residual agent."""
    action_scale: tuple[float, float, float, float] = (0.3, 0.5, 0.5, 0.3)
    """Agent output +-1 moves the action by this much (thrust, roll, pitch, yaw rates)."""
    heading_frame: bool = False
    """Turn the world-frame vectors (and the attitude) into the child's heading frame."""
    history: int = 0
    """Past samples of the platform estimate appended (needs ``platform_estimate``)."""
    history_stride: int = 25
    """Control steps between two history samples."""
    steady_clock: bool = False
    """Append the seconds for which the platform estimate has met the reference's steady
    condition (offset under ``steady_error``, relative speed under ``steady_speed``, both
    low-passed over ``steady_filter``), over ``steady_time`` and clipped to 2: the timer the
    reference's landing command waits on, which no single observation carries (needs
    ``platform_estimate``)."""
    disturbance: bool = False
    """Append the external acceleration (m/s^2, W, over the observer's limit) that the
    nominal model does not explain: wind, gusts, a mass or drag error. The reference's
    disturbance observer (its bandwidth and limit on the scenario), fed the navigation
    velocity, attitude and the last action's thrust; held while that thrust is under half
    the weight (on the ground, landed)."""
    action_repeat: int = 4
    smoothing: float = 0.0
    """Weight of the previous (filtered) agent output in [0, 1)."""
    privileged_critic: bool = False
    """Append the environment's privileged vector (the truth) for an asymmetric critic:
    filled in training (:class:`AgentEnv`), zeros at evaluation; the actor never reads it
    (``state`` observations only)."""

    def __post_init__(self) -> None:
        bad = [f for f in self.fields if f not in STATE_LAYOUT.slices]
        if bad:
            raise ValueError(f"adapter fields {bad} are not state fields; choose from "
                             f"{', '.join(STATE_LAYOUT.names)}")
        if not self.fields and not self.platform_estimate and not self.residual:
            raise ValueError("adapter has no features: give fields or platform_estimate")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"adapter controller {self.controller!r} unknown; choose one of "
                             f"{', '.join(CONTROLLERS)}")
        if len(self.action_scale) != 4 or not all(0.0 < s <= 2.0 for s in self.action_scale):
            raise ValueError(f"adapter action_scale must be 4 numbers in (0, 2], got "
                             f"{self.action_scale}")
        if not (isinstance(self.action_repeat, int) and 1 <= self.action_repeat <= 50):
            raise ValueError(f"adapter action_repeat must be an integer in [1, 50], got "
                             f"{self.action_repeat!r}")
        if not (isinstance(self.history, int) and 0 <= self.history <= 40):
            raise ValueError(f"adapter history must be an integer in [0, 40], got "
                             f"{self.history!r}")
        if (self.history or self.steady_clock or self.estimate_near) \
                and not self.platform_estimate:
            raise ValueError("adapter history, steady_clock and estimate_near need "
                             "platform_estimate")
        if isinstance(self.estimate_near, bool) or not 0.0 <= self.estimate_near <= 10.0:
            raise ValueError(f"adapter estimate_near must lie in [0, 10] m, got "
                             f"{self.estimate_near!r}")
        if not (isinstance(self.history_stride, int) and 1 <= self.history_stride <= 500):
            raise ValueError(f"adapter history_stride must be an integer in [1, 500], got "
                             f"{self.history_stride!r}")
        if not 0.0 <= self.smoothing < 1.0:
            raise ValueError(f"adapter smoothing must lie in [0, 1), got {self.smoothing}")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AdapterConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown adapter setting(s) {', '.join(unknown)}; allowed: "
                             f"{', '.join(sorted(known))}")
        kw = dict(d)
        for key in ("fields", "action_scale"):
            if key in kw:
                kw[key] = tuple(kw[key])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["fields"], d["action_scale"] = list(self.fields), list(self.action_scale)
        return d

    @property
    def actor_size(self) -> int:
        """The features a policy acts on (all of them but the privileged critic's)."""
        n = sum(STATE_LAYOUT.slices[f].stop - STATE_LAYOUT.slices[f].start
                for f in self.fields)
        return (n + (7 if self.platform_estimate else 0) + 6 * self.history
                + (6 if self.estimate_near else 0)
                + (1 if self.steady_clock else 0) + (3 if self.disturbance else 0)
                + (4 if self.residual else 0))

    @property
    def feature_size(self) -> int:
        return self.actor_size + (PRIVILEGED_LAYOUT.size if self.privileged_critic else 0)


def _clip(x: NDArray, lo: float, hi: float) -> NDArray:
    """``np.clip``'s values (NaN passes through), as maximum then minimum: a quarter of its
    cost on a few numbers."""
    return np.minimum(np.maximum(x, lo), hi)


class Adapter:
    """The stateful observation/action transformation for one environment."""

    def __init__(self, config: AdapterConfig, env: gym.Env) -> None:
        u = env.unwrapped
        if u.observation_mode not in ("state", "vision"):
            raise ValueError("learned agents read the 'state' or 'vision' observation")
        if u.action_mode != "ctbr":
            raise ValueError("learned agents act through action='ctbr'")
        if config.privileged_critic and u.observation_mode != "state":
            raise ValueError("adapter privileged_critic works with 'state' observations only")
        self.config = config
        self.vision = u.observation_mode == "vision"
        self.layout = u.layout
        self._slices = [self.layout.slices[f] for f in config.fields]
        pcfg = PolicyConfig.from_env(env)
        self._steady_test = SteadyTest(pcfg)
        self.tracker = PlatformTracker(pcfg, use_tags=config.estimate_uses_tags)
        self.reference = (ReferencePolicy.from_env(env, controller=config.controller)
                          if config.residual else None)
        self.hover = np.asarray(u.hover_action, dtype=np.float64)
        self.dob = DisturbanceObserver(pcfg) if config.disturbance else None
        self.scaling = CtbrScaling(pcfg.max_thrust, pcfg.max_body_rate)
        self.weight = pcfg.mass * GRAVITY
        self.memoryless = not (config.history or config.steady_clock or config.residual)
        """Whether the features, not only the tracker, are free of memory (then a step whose
        features nobody reads need not build them)."""
        self.dt = 1.0 / pcfg.control_hz
        self.scale = np.asarray(config.action_scale, dtype=np.float64)
        n = config.feature_size
        box = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)
        if self.vision:
            self.observation_space: spaces.Space = spaces.Dict({
                "state": box, "image": u.observation_space["image"]})
        else:
            self.observation_space = box
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.reset()

    def reset(self) -> None:
        self.tracker.reset()
        if self.reference is not None:
            self.reference.reset()
        self.t = 0.0
        self.base = self.hover.copy()
        self.held = np.zeros(4)
        self._repeat: NDArray[np.float32] | None = None
        self._first = True
        c = self.config
        # the estimate's last history * stride samples, oldest first (zeros before the start)
        self._past = np.zeros((c.history * c.history_stride, 6))
        self._k = 0
        self.clock = 0.0
        self._steady_test.reset()
        if self.dob is not None:
            self.dob.reset()

    def observe(self, obs: Any, truth: Any = None, build: bool = True) -> Any:
        """Features of one environment observation (call once per control step).
        ``truth``: the environment's :meth:`~aerial_recovery_env.env.AerialRecoveryEnv.truth`
        for a privileged critic's columns (training only; None: zeros). ``build=False``
        (a step whose features nobody reads, inside an action repeat) advances what has a
        memory and may return None instead of the features."""
        state = obs["state"] if self.vision else obs
        state = np.asarray(state, dtype=np.float64)
        o = self.layout.decode(state)
        self.tracker.step(o, self.t)
        if self.dob is not None:
            self._disturbance(o)
        self.t += self.dt
        if not build and self.memoryless:
            return None
        turn = self._heading(o["rotation"]) if self.config.heading_frame else None
        parts = [state[s] for s in self._slices]
        if turn is not None:
            for i, name in enumerate(self.config.fields):
                if name in WORLD_VECTORS:
                    parts[i] = turn @ parts[i]
                elif name == "rotation":
                    parts[i] = (turn @ parts[i].reshape(3, 3)).reshape(-1)
        if self.config.platform_estimate:
            kf = self.tracker.kf
            if kf.initialised:
                raw = np.concatenate([kf.position - o["position"], kf.velocity - o["velocity"]])
                rel = _clip(raw / ESTIMATE_SCALE, -ESTIMATE_BOUND, ESTIMATE_BOUND)
            else:
                raw = rel = np.zeros(6)
            parts += [self._turned(rel, turn), [1.0 if kf.initialised else 0.0]]
            if self.config.estimate_near:
                parts.append(np.tanh(self._turned(raw, turn) / self.config.estimate_near))
            if self.config.history:
                # kept in the world frame, turned into the heading frame of now
                n = len(self._past)
                lags = self.config.history_stride * np.arange(1, self.config.history + 1)
                parts.append(self._turned(self._past[(self._k - lags) % n], turn).reshape(-1))
                self._past[self._k % n] = rel
                self._k += 1
            if self.config.steady_clock:
                parts.append([self._steady(kf, o)])
        if self.dob is not None:
            d = self.dob.d_hat / self.dob.limit
            parts.append(d if turn is None else turn @ d)
        if self.reference is not None:
            self.base = np.asarray(self.reference.predict(state, episode_start=[self._first])[0],
                                   dtype=np.float64)
            parts.append(self.base)
        self._first = False
        if self.config.privileged_critic:
            parts.append(np.zeros(PRIVILEGED_LAYOUT.size) if truth is None
                         else PRIVILEGED_LAYOUT.encode(privileged_values(truth)))
        feats = np.concatenate(parts).astype(np.float32)
        if self.vision:
            return {"state": feats, "image": obs["image"]}
        return feats

    def _disturbance(self, o: dict[str, NDArray]) -> None:
        """Advance the disturbance observer by the step that ended in observation ``o``,
        flown under ``o``'s last action (:meth:`DisturbanceObserver.follow`)."""
        thrust = float(self.scaling.decode(o["last_action"])[0])
        self.dob.follow(np.array(o["rotation"], dtype=np.float64).reshape(3, 3),
                        np.array(o["velocity"], dtype=np.float64), thrust,
                        thrust >= 0.5 * self.weight)

    def _steady(self, kf: Any, o: dict[str, NDArray]) -> float:
        """Advance the steady timer on the reference's own test (:class:`SteadyTest`) and
        return its feature."""
        if not kf.initialised:
            return 0.0
        rel_xy = float(np.hypot(*(kf.position[:2] - o["position"][:2])))
        rel_speed = float(np.linalg.norm(kf.velocity - o["velocity"]))
        self.clock = self.clock + self.dt if self._steady_test(rel_xy, rel_speed) else 0.0
        return min(self.clock / self._steady_test.cfg.steady_time, 2.0)

    @staticmethod
    def _heading(rotation: NDArray) -> NDArray[np.float64]:
        """The world-to-heading rotation (minus the yaw of ``rotation``, R_WB row-major)."""
        r = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
        yaw = np.arctan2(r[1, 0], r[0, 0])
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])

    @staticmethod
    def _turned(rows: NDArray, turn: NDArray | None) -> NDArray:
        """Rows of [position, velocity] 6-vectors (or one) turned by ``turn``."""
        if turn is None:
            return rows
        return (rows.reshape(-1, 2, 3) @ turn.T).reshape(rows.shape)

    def action(self, agent_action: Any, decide: bool = True) -> NDArray[np.float32]:
        """The environment action: ``decide`` takes a new agent output, else the held one."""
        if decide:
            a = np.asarray(agent_action, dtype=np.float64).reshape(-1)
            if a.shape != (4,) or not np.all(np.isfinite(a)):
                raise ValueError(f"agent action must be 4 finite numbers, got {agent_action!r}")
            a = _clip(a, -1.0, 1.0)
            s = self.config.smoothing
            self.held = s * self.held + (1.0 - s) * a if s > 0.0 else a
            self._repeat = None
        elif self._repeat is not None:  # the held output on a constant base: as computed
            return self._repeat.copy()
        out = _clip(self.base + self.scale * self.held, -1.0, 1.0).astype(np.float32)
        if self.reference is None:  # (a residual agent's base moves every step)
            self._repeat = out.copy()
        return out


class AgentEnv(gym.Wrapper):
    """The environment as a learned agent sees it (training side of :class:`Adapter`).

    One step of this wrapper is ``action_repeat`` control steps of the environment; the
    reward is their sum; the episode ends at the first terminal or truncated step.
    """

    def __init__(self, env: gym.Env, config: AdapterConfig) -> None:
        super().__init__(env)
        self.adapter = Adapter(config, env)
        self.observation_space = self.adapter.observation_space
        self.action_space = self.adapter.action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.raw_obs = obs
        """The environment's own first observation (a jump-start's reference reads it)."""
        self.adapter.reset()
        return self.features(obs), info

    def features(self, obs: Any, build: bool = True) -> Any:
        """The adapter's features of ``obs``, the last environment observation (with the
        truth for a privileged critic); ``build=False``: see :meth:`Adapter.observe`."""
        ad = self.adapter
        # the truth only where features are built from it
        needs_truth = ad.config.privileged_critic and (build or not ad.memoryless)
        return ad.observe(obs, self.env.unwrapped.truth() if needs_truth else None,
                          build=build)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        ad = self.adapter
        total = 0.0
        last = ad.config.action_repeat - 1
        for k in range(last + 1):
            obs, r, term, trunc, info = self.env.step(ad.action(action, decide=k == 0))
            total += float(r)
            feats = self.features(obs, build=k == last or term or trunc)
            if term or trunc:
                break
        return feats, total, term, trunc, info

