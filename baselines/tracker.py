"""Step 1 of the pipeline, shared with learned agents: the Kalman filter on the platform,
fed with what is new in each decoded ``state`` observation.

Radio message -> update with the platform position (mother position plus the platform's
height above her CoG) and velocity, at the message's age; tag fix -> update with own
position + R tag_position, at the fix's age, own position and attitude taken from the step
of the frame's exposure (a fix made ``vision_latency`` after its exposure describes the
platform relative to where the child was then: at 11.5 m/s, 50 ms is 0.6 m). Stale repeats
are recognised by their age.
The prediction over a horizon is :func:`baselines.kalman.predict_window`.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from aerial_recovery_env.config import GRAVITY

from .kalman import PlatformKalmanFilter
from .settings import PolicyConfig

FloatArray = NDArray[np.float64]
RADIO_FRESH = 0.25
"""Age (s) up to which a radio message's velocity stands for the platform's on its own
(:meth:`PlatformTracker.radio_platform_velocity`): at 20 Hz with 50 ms of latency a message
is 0.05-0.1 s old; a few lost in a row make it older."""

POSE_HISTORY = 101
"""Control steps of own position and attitude kept for delayed fixes (1 s at 100 Hz)."""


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
        self._up = np.array([0.0, 0.0, cfg.platform_height])
        self.reset()

    def reset(self) -> None:
        self.kf.reset()
        self.radio_velocity: FloatArray | None = None
        """The newest radio message's velocity of the mother (m/s, W), None before one."""
        self.radio_age = math.inf
        """Its age at the last step (s; a message is new when younger than the last one)."""
        self._last_tag_age = math.inf
        self.last_fix_time = -math.inf
        self._poses: deque[tuple[float, FloatArray, FloatArray]] = deque(maxlen=POSE_HISTORY)

    def step(self, o: dict[str, FloatArray], t: float) -> bool:
        """Predict one control step, then update with what is new in ``o`` (at time ``t``).
        Returns whether a fresh tag fix was used."""
        dt, kf = self.dt, self.kf
        p = o["position"]
        kf.predict(dt)
        age = float(o["radio_age"][0])
        if age < self.radio_age + 0.5 * dt and age < 9.0:
            if self.cfg.banked_platform and kf.initialised:
                up, up_rate = self.platform_offset()
                kf.update_radio(p + o["mother_relative_position"] + up,
                                o["mother_velocity"] + up_rate, age)
            else:
                kf.update_radio(p + o["mother_relative_position"] + self._up,
                                o["mother_velocity"], age)
            self.radio_velocity = o["mother_velocity"].copy()
        self.radio_age = age
        tag_age = float(o["tag_age"][0])
        fresh_fix = (self.use_tags and tag_age < self._last_tag_age + 0.5 * dt
                     and o["tag_level"][0] > 0)
        if self.use_tags:  # (only a tag fix looks up the pose it was seen from)
            self._poses.append((t, p.copy(), o["rotation"].reshape(3, 3).copy()))
        if fresh_fix:
            p_then, r_then = self.pose_at(t - tag_age)
            rel = r_then @ o["tag_position"]
            kf.update_vision(p_then + rel, tag_age, float(np.linalg.norm(rel)))
            self.last_fix_time = t - tag_age
        self._last_tag_age = tag_age
        return fresh_fix

    def platform_offset(self) -> tuple[FloatArray, FloatArray]:
        """The platform's offset from the mother's CoG (m, W) and its rate (m/s) for a
        mother banked to her turn (:attr:`~baselines.settings.PolicyConfig.banked_platform`):
        ``platform_height`` along the unit specific force ``n = (a + g z) / |a + g z|`` of
        the filter's acceleration ``a`` (a fixed-wing mother in a coordinated turn carries
        her lift, so her top, along it), turning with her path at ``w z x (h n)``, ``w`` the
        path's turn rate (:meth:`turn_rate`). The turn rate, not the filter's jerk, moves it: in
        gusts her estimated jerk is noise the platform does not follow."""
        x = self.kf.x
        ax, ay, az = float(x[2, 0]), float(x[2, 1]), float(x[2, 2]) + GRAVITY
        size = math.sqrt(ax * ax + ay * ay + az * az)
        h = self.cfg.platform_height / size
        up = np.array([h * ax, h * ay, h * az])
        w = self.turn_rate()
        return up, np.array([-w * up[1], w * up[0], 0.0])

    def turn_rate(self) -> float:
        """The platform's path turn rate (rad/s, about z) from the filter's horizontal
        velocity and acceleration, ``(v x a)_z / |v|^2``; 0 up to
        :attr:`~baselines.settings.PolicyConfig.lead_speed`, where the pipeline takes the
        mother as hovering (her velocity is her wander)."""
        x = self.kf.x
        vx, vy = float(x[1, 0]), float(x[1, 1])
        speed2 = vx * vx + vy * vy
        if speed2 <= self.cfg.lead_speed**2:
            return 0.0
        return (vx * float(x[2, 1]) - vy * float(x[2, 0])) / speed2

    def turn_jerk(self) -> FloatArray:
        """The platform's jerk on her turn, ``-w^2 v`` horizontally (``w``: :meth:`turn_rate`,
        ``v`` the estimated velocity), none vertically: the reference's jerk the generator's
        input cost weighs against (:attr:`~baselines.mpc.MPCConfig.jerk_reference`). The
        filter's own jerk does as well in still air and is noise in gusts."""
        w2 = self.turn_rate() ** 2
        v = self.kf.x[1]
        return np.array([-w2 * v[0], -w2 * v[1], 0.0])

    def radio_platform_velocity(self, max_age: float = RADIO_FRESH) -> FloatArray | None:
        """The platform's velocity now from the newest radio message alone: its horizontal
        part carried over the message's age by the filter's acceleration, its vertical part
        as sent (:attr:`~baselines.settings.PolicyConfig.blind_radio_velocity`); None
        before the first message or when it is older than ``max_age`` seconds (lost
        messages: the filter's model then carries the estimate better)."""
        if self.radio_velocity is None or self.radio_age > max_age:
            return None
        v = self.radio_velocity.copy()
        v[:2] += self.kf.x[2, :2] * self.radio_age
        if self.cfg.banked_platform:
            v += self.platform_offset()[1]
        return v

    def pose_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Own position and attitude at the step nearest ``t`` of the last second."""
        # the times rise, so the nearest is next to where t falls among them (the earlier
        # of two as near, as min over them all would pick)
        poses = self._poses
        k = bisect.bisect_left(poses, t, key=lambda e: e[0])
        if k == len(poses) or (k > 0 and abs(poses[k - 1][0] - t) <= abs(poses[k][0] - t)):
            k -= 1
        return poses[k][1], poses[k][2]
