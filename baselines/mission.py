"""The landing state machine (paper Fig 6) and the height offset it commands.

``takeoff`` (climb to ``takeoff_height`` over the start) -> ``approach`` (radio only, to the
point at the safe height over the platform) -> ``track`` (tag acquired; hold the safe height)
-> ``land`` (given by the machine itself once the horizontal error and relative speed have
stayed small for ``steady_time``; descend at ``descent_rate``, then ``final_descent_rate``
below ``final_height``, while tracking) -> touchdown and capture end the episode. Tag lost
during the descent (no fix for ``tag_timeout`` while still above ``blind_height``) or drifted
off -> ``climb`` back to the safe height -> ``track`` -> ``land`` again (the second landing).
The descent pauses (``holding``) while the horizontal error exceeds ``hold_error``. In the
blind final descent the land detector (:meth:`Mission.touchdown`) ends the flight:
``landed``, motors idle.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .settings import PolicyConfig
from .stored import stored

FloatArray = NDArray[np.float64]
SUPPORT_BASE_TIME = 1.0
"""Time constant (s) of the land detector's base line of the model's free-flight error."""
PHASES = ("takeoff", "approach", "track", "land", "climb", "landed")


def blind_sink_rate(cfg: PolicyConfig, height: float, sliding: float = 0.0) -> float:
    """Sink rate (m/s) relative to the platform in the blind final descent at an estimated
    ``height`` (m over the resting height): ``final_descent_rate``, eased in proportion to
    the height below ``flare_height`` down to ``flare_floor`` of it (no flare when 0), and
    held back while the estimated horizontal speed relative to the platform, ``sliding``
    (m/s), is over half of ``sink_hold_speed`` (stopped at it, and past it climbing at up to
    ``sink_hold_climb`` of the rate; no hold when 0)."""
    rate = cfg.final_descent_rate
    if cfg.flare_height > 0.0:
        rate *= min(1.0, max(cfg.flare_floor, height / cfg.flare_height))
    if cfg.sink_hold_speed > 0.0:
        floor = -cfg.sink_hold_climb if cfg.sink_hold_climb > 0.0 else 0.0  # never -0.0
        rate *= min(1.0, max(floor, 2.0 - 2.0 * sliding / cfg.sink_hold_speed))
    return rate


def hold_speed(cfg: PolicyConfig, platform_v: FloatArray, v: FloatArray) -> float:
    """The speed (m/s) the sink hold judges (before its low-pass): the child's horizontal
    speed relative to the platform's velocity ``platform_v``, and with ``sink_hold_heave``
    her vertical speed with it (root sum of squares)."""
    dx, dy = float(platform_v[0] - v[0]), float(platform_v[1] - v[1])
    return math.hypot(dx, dy, float(platform_v[2])) if cfg.sink_hold_heave else math.hypot(dx, dy)


def _low_pass(state: float, x: float, a: float) -> float:
    """One step of a first-order low-pass (gain ``a``) started at the first sample."""
    return x if math.isnan(state) else state + a * (x - state)


def steady_gain(cfg: PolicyConfig) -> float:
    """The steady test's low-pass gain a control step (1: no filter)."""
    return min(1.0, 1.0 / cfg.control_hz / cfg.steady_filter) if cfg.steady_filter > 0.0 else 1.0


class SteadyTest:
    """The test the landing command waits on: the estimated horizontal offset from the
    platform under ``steady_error`` and the relative speed under ``steady_speed``, both
    low-passed over ``steady_filter`` seconds when it is set (the filter runs at every
    step it is fed, in every phase). ``store``: where the two filters' states live (2,);
    its own array by default (a :class:`Mission`'s state gives a view of its own)."""

    def __init__(self, cfg: PolicyConfig, store: FloatArray | None = None) -> None:
        self.cfg = cfg
        self.gain = steady_gain(cfg)
        self.store = np.empty(2) if store is None else store
        self.reset()

    def reset(self) -> None:
        self.store[:] = math.nan

    def __call__(self, rel_xy: float, rel_speed: float, late: bool = False) -> bool:
        """Whether the child is steady over the platform now; ``late``: the mission has
        waited ``steady_patience`` for it, so the speed bound is ``steady_speed_late``."""
        cfg, lp = self.cfg, self.store
        if cfg.steady_filter > 0.0:
            lp[0] = _low_pass(float(lp[0]), rel_xy, self.gain)
            lp[1] = _low_pass(float(lp[1]), rel_speed, self.gain)
            rel_xy, rel_speed = float(lp[0]), float(lp[1])
        speed_bound = cfg.steady_speed_late if late else cfg.steady_speed
        return rel_xy < cfg.steady_error and rel_speed < speed_bound


(PHASE, ATTEMPTS, OFFSET, HOLDING, TRACKED, STEADY, TRACKED_FOR, XY_LP, SPEED_LP, SUPPORTED,
 SUPPORT_BASE, ABORT) = range(12)
"""Entries of :attr:`Mission.state`: the phase (its index in :data:`PHASES`), the landing
attempts, the height offset, whether the descent holds, whether the tag was acquired, the
steady timer, the seconds tracked, the steady test's two filters, the land detector's
support timer and base line, and the last step's abort (0: none, 1: ``tag_lost``, 2:
``drifted``; the compiled machine's, :mod:`baselines.machine`)."""
ABORTS = ("", "tag_lost", "drifted")


class JoltMeter:
    """The land detector's jolt (rad/s): how much the measured body rate's change over one
    control step differs from the step before's. An impact is an angular impulse, a kink
    in the rate; a manoeuvre, through the rate loop and the motors' lag, bends it smoothly
    (:attr:`PolicyConfig.land_detect_jolt`)."""

    def __init__(self) -> None:
        self.state = np.zeros(8)
        """Whether a rate and a change are kept, the last rate and the last change (the
        compiled step's :func:`baselines.machine.jolt` steps it too)."""
        self.reset()

    def reset(self) -> None:
        """Forget the rates seen: the next two calls give 0."""
        self.state[:] = 0.0

    def __call__(self, rate: FloatArray) -> float:
        """The jolt at this step from the body rate ``rate`` (rad/s); 0 for the first two."""
        st = self.state
        delta = None if not st[0] else rate - st[2:5]
        jolt = 0.0 if delta is None or not st[1] else float(np.linalg.norm(delta - st[5:8]))
        st[2:5] = rate
        st[0] = 1.0
        if delta is not None:
            st[5:8] = delta
            st[1] = 1.0
        return jolt


class Mission:
    """Phase, landing attempts and the height offset over the platform. Its state is the
    array :attr:`state` (the attributes below read and write it), so that the compiled
    pipeline's machine (:mod:`baselines.machine`) steps the same state."""

    phase = stored("state", PHASE, PHASES, "The phase, one of :data:`PHASES`.")
    attempts = stored("state", ATTEMPTS, int, "Landings commanded this episode.")
    offset = stored("state", OFFSET, float,
                    "Height (m) of the reference over the platform's resting height.")
    holding = stored("state", HOLDING, bool,
                     "Whether the descent holds its height (the horizontal error is large).")
    tracked = stored("state", TRACKED, bool,
                     "Whether the tag was acquired (``track`` reached) this episode.")
    tracked_for = stored("state", TRACKED_FOR, float,
                         "Seconds spent in ``track`` this episode (the landing command's "
                         "patience).")
    _steady = stored("state", STEADY, float, "The steady timer (s).")
    _supported = stored("state", SUPPORTED, float, "The land detector's support timer (s).")
    _support_base = stored("state", SUPPORT_BASE, float,
                           "The land detector's base line (m/s^2).")

    def __init__(self, cfg: PolicyConfig) -> None:
        self.cfg = cfg
        self.dt = 1.0 / cfg.control_hz
        self.state = np.zeros(ABORT + 1)
        self._steady_test = SteadyTest(cfg, self.state[XY_LP:SPEED_LP + 1])
        self.reset()

    def reset(self) -> None:
        self.state[:] = 0.0
        self.phase = "takeoff"
        self.offset = self.cfg.safe_height
        self.aborts: list[str] = []
        """Why each landing was broken off: ``tag_lost`` or ``drifted``."""
        self._steady_test.reset()
        self._support_base = math.nan

    @property
    def steady_for(self) -> float:
        """Seconds the steady condition has held while tracking (the landing command's
        timer)."""
        return self._steady

    def start(self, p: FloatArray) -> None:
        """The first observation: already flying (the ``*-terminal`` starts) skips take-off."""
        if p[2] > self.cfg.takeoff_height:
            self.phase = "approach"

    def advance(self, p: FloatArray, start_p: FloatArray, rel_xy: float, height: float,
                since_fix: float, rel_speed: float, est_std: float = 0.0) -> None:
        """One control step of the machine: own position ``p`` (and where it started), the
        estimated horizontal distance to the platform, the height over it (m over the
        resting height), seconds since the last tag fix, the relative speed and the
        filter's horizontal position standard deviation (m)."""
        cfg, dt = self.cfg, self.dt
        fix_fresh = since_fix < cfg.tag_timeout
        # low-passed (steady_filter): gusts swing the relative speed by +-0.5 m/s for a
        # second at a time about a steady mean
        late = cfg.steady_patience > 0.0 and self.tracked_for >= cfg.steady_patience
        steady_now = self._steady_test(rel_xy, rel_speed, late)
        # the tag counts as lost once no fix is fresh and, with a confidence bound, once the
        # filter's estimate has also grown too uncertain to land on
        lost_tag = not fix_fresh and (cfg.lost_std is None or est_std > cfg.lost_std
                                      or since_fix > cfg.lost_timeout)
        if (cfg.reapproach_distance is not None and self.phase in ("track", "land", "climb")
                and rel_xy > cfg.reapproach_distance):
            self.phase = "approach"
            self.offset = cfg.safe_height
            self._steady = 0.0
        if self.phase == "takeoff":
            if p[2] >= start_p[2] + 0.8 * cfg.takeoff_height:
                self.phase = "approach"
        elif self.phase == "approach":
            if (fix_fresh or not cfg.camera) and rel_xy < cfg.acquire_distance:
                self.phase = "track"
                self.tracked = True
                self._steady = 0.0
        elif self.phase in ("track", "climb"):
            self.offset = min(cfg.safe_height, self.offset + cfg.descent_rate * dt)
            if self.phase == "climb" and self.offset >= cfg.safe_height - 1e-9 and fix_fresh:
                self.phase = "track"
            if self.phase == "track":
                self.tracked_for += dt
                steady = steady_now and (fix_fresh or not cfg.camera)
                self._steady = self._steady + dt if steady else 0.0
                if self._steady >= cfg.steady_time:
                    self.phase = "land"
                    self.attempts += 1
        elif self.phase == "land":
            # descend while centred; hold the height while the horizontal error is large
            # (below the blind height the descent is committed)
            if rel_xy < cfg.hold_error or height < cfg.blind_height:
                self.offset = max(cfg.touchdown_target,
                                  self.offset - float(self.descent_rate(self.offset)) * dt)
            lost = cfg.camera and lost_tag and height > cfg.blind_height
            if lost or rel_xy > 2.0 * cfg.steady_error + 0.3:
                self.phase = "climb"
                self.aborts.append("tag_lost" if lost else "drifted")
                self._steady = 0.0
        self.holding = (self.phase == "land" and rel_xy >= cfg.hold_error
                        and height >= cfg.blind_height)

    def touchdown(self, height: float, sink: float, support: float,
                  jolt: float = 0.0) -> bool:
        """The land detector, once per step of the landing: ``sink`` (m/s) the child's
        estimated descent speed relative to the platform, ``support`` (m/s^2) how much
        faster the nominal model says the commanded thrust should be sinking it, ``jolt``
        (rad/s) the change of the measured body rate since the last step. True from
        the step it counts the child as landed (``landed``, for good)."""
        cfg = self.cfg
        if self.phase == "landed":
            return True
        if not (cfg.land_detect and self.phase == "land"):
            self._supported = 0.0
            self._support_base = math.nan
            return False
        jolt_limit = cfg.land_detect_jolt
        if jolt_limit is not None and self.blind(height) and jolt > jolt_limit:
            self.phase = "landed"
            return True
        if jolt_limit is not None and not cfg.land_detect_support:
            return False
        # the model's error in free flight (drag and mass mismatch, tilted in forward flight:
        # up to about 1 m/s^2) is the base line; contact is the support beyond it
        if math.isnan(self._support_base):
            self._support_base = support
        extra = support - self._support_base
        held = (self.blind(height) and sink < 0.5 * blind_sink_rate(cfg, height)
                and extra > cfg.land_detect_accel)
        if not held:
            a = self.dt / SUPPORT_BASE_TIME
            self._support_base += a * (support - self._support_base)
        self._supported = self._supported + self.dt if held else 0.0
        if self._supported >= cfg.land_detect_time - 1e-9:
            self.phase = "landed"
            return True
        return False

    def descent_rate(self, offset: FloatArray | float) -> FloatArray | float:
        c = self.cfg
        return np.where(np.asarray(offset) > c.final_height, c.descent_rate,
                        c.final_descent_rate)

    def offset_profile(self, taus: FloatArray) -> FloatArray | float:
        """Height offset over the horizon (m above the resting height): at ``taus`` (s
        ahead), or one float where it is the same at every time (no descent)."""
        c = self.cfg
        if self.phase != "land" or self.holding:
            return self.offset
        # two-rate descent: fast to final_height, then slow, down to touchdown_target
        fast = max(0.0, self.offset - c.final_height)
        t_fast = fast / c.descent_rate
        prof = np.where(taus < t_fast, self.offset - c.descent_rate * taus,
                        min(self.offset, c.final_height)
                        - c.final_descent_rate * (taus - t_fast))
        return np.maximum(prof, c.touchdown_target)

    def offset_rate(self) -> float:
        """Rate of change (m/s) of the offset now."""
        if self.phase == "land" and not self.holding and self.offset > self.cfg.touchdown_target:
            return -float(self.descent_rate(self.offset))
        return 0.0

    def blind(self, height: float) -> bool:
        """In the landing below the height where the tag stays in view."""
        return self.phase == "land" and height < self.cfg.blind_height


class TrackGuard:
    """Hysteresis on the gap (m) between the generator's model and its reference while the
    tracking weights fly (:attr:`~baselines.settings.PolicyConfig.track_guard`;
    :class:`~baselines.reference.ReferencePipeline` holds one): armed once
    the gap has come under a third of ``limit``, it withdraws the tracking weights when the
    gap passes ``limit`` and gives them back under a third of it."""

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.reset()

    def reset(self) -> None:
        self.armed = self.tripped = False

    def allows(self, gap: float) -> bool:
        if gap < self.limit / 3.0:
            self.armed, self.tripped = True, False
        elif self.armed and gap > self.limit:
            self.tripped = True
        return not self.tripped
