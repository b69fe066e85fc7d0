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

import numpy as np
from numba import njit
from numpy.typing import NDArray

from aerial_recovery_env import numerics
from aerial_recovery_env.config import GRAVITY
from aerial_recovery_env.kernel_cache import cache_with
from aerial_recovery_env.numerics import py_pow

from . import kalman
from .kalman import PlatformKalmanFilter, _predict_kernel, _update_kernel
from .settings import PolicyConfig

FloatArray = NDArray[np.float64]
RADIO_FRESH = 0.25
"""Age (s) up to which a radio message's velocity stands for the platform's on its own
(:meth:`PlatformTracker.radio_platform_velocity`): at 20 Hz with 50 ms of latency a message
is 0.05-0.1 s old; a few lost in a row make it older."""

POSE_HISTORY = 101
"""Control steps of own position and attitude kept for delayed fixes (1 s at 100 Hz)."""

CACHE = cache_with(__file__, kalman.__file__, numerics.__file__)

FIELDS = ("position", "rotation", "mother_relative_position", "mother_velocity", "radio_age",
          "tag_position", "tag_age", "tag_level")
"""The observation's fields the tracker reads, in the order of :meth:`PlatformTracker.
step_vector`'s offsets."""

RADIO_AGE, TAG_AGE, FIX_TIME, HAS_RADIO = range(4)
"""Entries of the tracker's state vector: the last radio message's age and tag fix's age (s),
the last fix's time (s) and whether a radio message has come."""


class PoseHistory:
    """Own position and attitude at each of the last :data:`POSE_HISTORY` control steps, in
    arrays (a ring) that the compiled step shares."""

    def __init__(self) -> None:
        self.times = np.zeros(POSE_HISTORY)
        self.positions = np.zeros((POSE_HISTORY, 3))
        self.rotations = np.zeros((POSE_HISTORY, 3, 3))
        self.count = np.zeros(2, dtype=np.int64)   # how many, the oldest's slot

    def clear(self) -> None:
        self.count[:] = 0

    def append(self, t: float, p: FloatArray, r: FloatArray) -> None:
        _append_pose(self.times, self.positions, self.rotations, self.count, t, p, r)

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Position and attitude at the step nearest ``t`` (the earlier of two as near)."""
        n, head = (int(c) for c in self.count)
        order = [(head + i) % POSE_HISTORY for i in range(n)]
        k = bisect.bisect_left([self.times[j] for j in order], t)
        if k == n or (k > 0 and abs(self.times[order[k - 1]] - t)
                      <= abs(self.times[order[k]] - t)):
            k -= 1
        j = order[k]
        return self.positions[j].copy(), self.rotations[j].copy()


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
        self._constants: tuple | None = None   # the compiled step's fixed arguments
        self._up = np.array([0.0, 0.0, cfg.platform_height])
        self.reset()

    def reset(self) -> None:
        self.kf.reset()
        self._state = np.array([math.inf, math.inf, -math.inf, 0.0])
        self._radio_v = np.zeros(3)
        self._poses = PoseHistory()

    @property
    def radio_velocity(self) -> FloatArray | None:
        """The newest radio message's velocity of the mother (m/s, W), None before one."""
        return self._radio_v.copy() if self._state[HAS_RADIO] else None

    @property
    def radio_age(self) -> float:
        """Its age at the last step (s; a message is new when younger than the last one)."""
        return float(self._state[RADIO_AGE])

    @property
    def last_fix_time(self) -> float:
        """When the newest tag fix was taken (s; -inf before one)."""
        return float(self._state[FIX_TIME])

    def step(self, o: dict[str, FloatArray], t: float) -> bool:
        """Predict one control step, then update with what is new in ``o`` (at time ``t``).
        Returns whether a fresh tag fix was used."""
        dt, kf, st = self.dt, self.kf, self._state
        p = o["position"]
        kf.predict(dt)
        age = float(o["radio_age"][0])
        if age < st[RADIO_AGE] + 0.5 * dt and age < 9.0:
            if self.cfg.banked_platform and kf.initialised:
                up, up_rate = self.platform_offset()
                kf.update_radio(p + o["mother_relative_position"] + up,
                                o["mother_velocity"] + up_rate, age)
            else:
                kf.update_radio(p + o["mother_relative_position"] + self._up,
                                o["mother_velocity"], age)
            self._radio_v[:] = o["mother_velocity"]
            st[HAS_RADIO] = 1.0
        st[RADIO_AGE] = age
        tag_age = float(o["tag_age"][0])
        fresh_fix = (self.use_tags and tag_age < st[TAG_AGE] + 0.5 * dt
                     and o["tag_level"][0] > 0)
        if self.use_tags:  # (only a tag fix looks up the pose it was seen from)
            self._poses.append(t, p, o["rotation"].reshape(3, 3))
        if fresh_fix:
            p_then, r_then = self.pose_at(t - tag_age)
            rel = r_then @ o["tag_position"]
            kf.update_vision(p_then + rel, tag_age, float(np.linalg.norm(rel)))
            st[FIX_TIME] = t - tag_age
        st[TAG_AGE] = tag_age
        return fresh_fix

    def step_vector(self, si: FloatArray, t: float, offsets: NDArray[np.int64]) -> bool:
        """:meth:`step` on the observation vector in SI units (the fields at ``offsets``, in
        the order of :data:`FIELDS`), compiled (:func:`_track_kernel`): the same operations
        in the same order, NumPy's small products and norms in the order the pinned BLAS
        kernels sum them (``R t`` left to right, ``|R t|`` in two lanes)."""
        return _track_kernel(si, offsets, t, *self.kernel_arrays())

    def kernel_arrays(self) -> tuple:
        """:func:`_track_kernel`'s arguments after the observation, its offsets and the time:
        the settings, the filter's model, state and flags (:attr:`~baselines.kalman.
        PlatformKalmanFilter.flags`), the tracker's state and its pose ring."""
        kf, poses = self.kf, self._poses
        if self._constants is None:
            c, f, q = kf.config, *kf.model(self.dt)
            self._constants = (self.use_tags, self.cfg.banked_platform, self.cfg.platform_height,
                               self.cfg.lead_speed**2, f, q, kf.initial_covariance(),
                               c.radio_position_std**2, c.radio_velocity_std**2,
                               c.vision_std_floor, c.vision_std_per_m)
        tags, banked, height, lead2, f, q, p0, var_rp, var_rv, floor, per_m = self._constants
        return (self.dt, tags, banked, height, lead2, _NUMBERS, kf.x, kf.p, f, q, p0, var_rp,
                var_rv, floor, per_m, kf.flags, self._state, self._radio_v, poses.times,
                poses.positions, poses.rotations, poses.count)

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
        v = self.radio_velocity
        if v is None or self.radio_age > max_age:
            return None
        v[:2] += self.kf.x[2, :2] * self.radio_age
        if self.cfg.banked_platform:
            v += self.platform_offset()[1]
        return v

    def pose_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Own position and attitude at the step nearest ``t`` of the last second."""
        return self._poses.at(t)


_NUMBERS = np.array([2.0, 3.0])
"""The exponents :func:`~aerial_recovery_env.numerics.py_pow` reads (as data: LLVM would
turn a literal square into a product)."""


@njit(cache=CACHE)
def _append_pose(times, positions, rotations, count, t, p, r):
    """Keep ``(t, p, r)`` as the newest pose, the oldest dropped once the ring is full."""
    size = times.shape[0]
    if count[0] < size:
        slot = (count[1] + count[0]) % size
        count[0] += 1
    else:
        slot = count[1]
        count[1] = (count[1] + 1) % size
    times[slot] = t
    for i in range(3):
        positions[slot, i] = p[i]
        for j in range(3):
            rotations[slot, i, j] = r[i, j]


@njit(cache=CACHE)
def _pose_slot(times, count, t):
    """The slot of the pose nearest ``t`` (the earlier of two as near; PoseHistory.at)."""
    size = times.shape[0]
    n, head = count[0], count[1]
    lo, hi = 0, n                       # bisect_left over the poses in time order
    while lo < hi:
        mid = (lo + hi) // 2
        if times[(head + mid) % size] < t:
            lo = mid + 1
        else:
            hi = mid
    k = lo
    if k == n or (k > 0 and abs(times[(head + k - 1) % size] - t)
                  <= abs(times[(head + k) % size] - t)):
        k -= 1
    return (head + k) % size


@njit(cache=CACHE)
def _delayed_row(tau, derivative, numbers, h):
    """:func:`~baselines.kalman.delayed_row` into ``h`` (CPython's powers of ``tau``)."""
    sq = py_pow(tau, numbers[0]) / 2
    if derivative == 0:
        h[0], h[1], h[2], h[3], h[4] = 1.0, -tau, sq, -py_pow(tau, numbers[1]) / 6, 0.0
    else:
        h[0], h[1], h[2], h[3], h[4] = 0.0, 1.0, -tau, sq, 0.0


@njit(cache=CACHE)
def _filter_update(h, z, var, x, p):
    """The filter's ``_update``: the kernel's covariance written back into ``p``."""
    p_new = np.empty_like(p)
    nis = np.empty(3)
    _update_kernel(h, z, var, x, p, p_new, nis)
    p[:] = p_new


@njit(cache=CACHE)
def _track_kernel(si, off, t, dt, use_tags, banked, height, lead2, numbers, x, p, f, q, p0,
                  var_rp, var_rv, floor, per_m, flags, st, radio_v, times, positions,
                  rotations, count):
    """:meth:`PlatformTracker.step` on the SI observation vector ``si``; ``flags`` the
    filter's initialised and vision_seen, ``st`` the tracker's state vector. Returns
    whether a fresh tag fix was used."""
    o_p, o_r, o_rel, o_mv, o_age, o_tag, o_tag_age, o_level = (off[0], off[1], off[2], off[3],
                                                                off[4], off[5], off[6], off[7])
    if flags[0]:
        x_new = np.empty_like(x)
        p_new = np.empty_like(p)
        _predict_kernel(f, x, p, q, x_new, p_new)
        x[:] = x_new
        p[:] = p_new
    h = np.empty(5)
    z = np.empty(3)
    age = si[o_age]
    if age < st[RADIO_AGE] + 0.5 * dt and age < 9.0:
        vel = np.empty(3)
        if banked and flags[0]:
            # PlatformTracker.platform_offset: along the specific force, turning with her
            ax, ay, az = x[2, 0], x[2, 1], x[2, 2] + GRAVITY
            size = math.sqrt(ax * ax + ay * ay + az * az)
            hh = height / size
            up = (hh * ax, hh * ay, hh * az)
            vx, vy = x[1, 0], x[1, 1]
            speed2 = vx * vx + vy * vy
            w = 0.0 if speed2 <= lead2 else (vx * x[2, 1] - vy * x[2, 0]) / speed2
            up_rate = (-w * up[1], w * up[0], 0.0)
            for i in range(3):
                z[i] = (si[o_p + i] + si[o_rel + i]) + up[i]
                vel[i] = si[o_mv + i] + up_rate[i]
        else:
            for i in range(3):
                z[i] = (si[o_p + i] + si[o_rel + i]) + (height if i == 2 else 0.0)
                vel[i] = si[o_mv + i]
        if not flags[0]:                # the first message starts the filter
            x[:] = 0.0
            for i in range(3):
                x[0, i] = z[i]
                x[1, i] = vel[i]
            for a in range(3):
                p[a] = p0
            flags[0] = 1.0
        else:
            _delayed_row(age, 0, numbers, h)
            h[4] = 1.0                  # the radio position carries the GPS offset
            _filter_update(h, z, var_rp, x, p)
            _delayed_row(age, 1, numbers, h)
            _filter_update(h, vel, var_rv, x, p)
        for i in range(3):
            radio_v[i] = si[o_mv + i]
        st[HAS_RADIO] = 1.0
    st[RADIO_AGE] = age
    tag_age = si[o_tag_age]
    fresh = use_tags and tag_age < st[TAG_AGE] + 0.5 * dt and si[o_level] > 0
    if use_tags:
        r = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                r[i, j] = si[o_r + 3 * i + j]
        _append_pose(times, positions, rotations, count, t, si[o_p:o_p + 3], r)
    if fresh:
        k = _pose_slot(times, count, t - tag_age)
        rt = rotations[k]
        rel = np.empty(3)
        for i in range(3):              # R t, each row left to right (the pinned gemv's)
            rel[i] = (rt[i, 0] * si[o_tag] + rt[i, 1] * si[o_tag + 1]) + rt[i, 2] * si[o_tag + 2]
        rng = math.sqrt((rel[0] * rel[0] + rel[2] * rel[2]) + rel[1] * rel[1])  # in two lanes
        if flags[0]:                    # (vision alone knows no velocity)
            for i in range(3):
                z[i] = positions[k, i] + rel[i]
            _delayed_row(tag_age, 0, numbers, h)
            _filter_update(h, z, py_pow(floor + per_m * rng, numbers[0]), x, p)
            flags[1] = 1.0
        st[FIX_TIME] = t - tag_age
    st[TAG_AGE] = tag_age
    return fresh
