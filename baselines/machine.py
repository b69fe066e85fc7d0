"""The landing state machine (:mod:`.mission`) compiled, for the pipeline's compiled step.

:func:`advance` and :func:`touchdown` are :meth:`.mission.Mission.advance` and
:meth:`.mission.Mission.touchdown` on the mission's state array (:attr:`.mission.Mission.state`,
whose entries :mod:`.mission` names) with the settings packed by :func:`params`; the same
operations in the same order, so the same state to the bit (``tests/test_machine.py``
steps both on the same inputs). :func:`jolt` is :class:`.mission.JoltMeter`'s step. Python's
``min``/``max`` of two floats return the first of equals; :func:`py_min` and :func:`py_max` do the
same (which matters for a signed zero only).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .mission import (
    ABORT,
    ATTEMPTS,
    HOLDING,
    OFFSET,
    PHASE,
    PHASES,
    SPEED_LP,
    STEADY,
    SUPPORT_BASE,
    SUPPORT_BASE_TIME,
    SUPPORTED,
    TRACKED,
    TRACKED_FOR,
    XY_LP,
    steady_gain,
)
from .settings import PolicyConfig

TAKEOFF, APPROACH, TRACK, LAND, CLIMB, LANDED = range(len(PHASES))

(DT, TAG_TIMEOUT, PATIENCE, LOST_STD, LOST_TIMEOUT, REAPPROACH, SAFE, TAKEOFF_HEIGHT, CAMERA,
 ACQUIRE, DESCENT, FINAL_HEIGHT, FINAL_RATE, STEADY_TIME, HOLD_ERROR, BLIND_HEIGHT, TARGET,
 STEADY_ERROR, FILTER, GAIN, SPEED, SPEED_LATE, DETECT, JOLT_LIMIT, DETECT_SUPPORT,
 DETECT_ACCEL, DETECT_TIME, FLARE_HEIGHT, FLARE_FLOOR, HOLD_SPEED, HOLD_CLIMB) = range(31)
"""Entries of :func:`params`' array (NaN for a setting that is None)."""


def params(cfg: PolicyConfig) -> np.ndarray:
    """The machine's settings as one array (the names above)."""
    def none_nan(x: float | None) -> float:
        return math.nan if x is None else float(x)

    return np.array([
        1.0 / cfg.control_hz, cfg.tag_timeout, cfg.steady_patience, none_nan(cfg.lost_std),
        cfg.lost_timeout, none_nan(cfg.reapproach_distance), cfg.safe_height,
        cfg.takeoff_height, cfg.camera, cfg.acquire_distance, cfg.descent_rate,
        cfg.final_height, cfg.final_descent_rate, cfg.steady_time, cfg.hold_error,
        cfg.blind_height, cfg.touchdown_target, cfg.steady_error, cfg.steady_filter,
        steady_gain(cfg), cfg.steady_speed, cfg.steady_speed_late, cfg.land_detect,
        none_nan(cfg.land_detect_jolt), cfg.land_detect_support, cfg.land_detect_accel,
        cfg.land_detect_time, cfg.flare_height, cfg.flare_floor, cfg.sink_hold_speed,
        cfg.sink_hold_climb], dtype=float)


@njit(cache=True)
def py_min(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b`` is smaller."""
    return b if b < a else a


@njit(cache=True)
def py_max(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b`` is larger."""
    return b if b > a else a


@njit(cache=True)
def _low_pass(state, x, a):
    return x if math.isnan(state) else state + a * (x - state)


@njit(cache=True)
def blind_sink_rate(mp, height, sliding):
    """:func:`.mission.blind_sink_rate`."""
    rate = mp[FINAL_RATE]
    if mp[FLARE_HEIGHT] > 0.0:
        rate *= py_min(1.0, py_max(mp[FLARE_FLOOR], height / mp[FLARE_HEIGHT]))
    if mp[HOLD_SPEED] > 0.0:
        floor = -mp[HOLD_CLIMB] if mp[HOLD_CLIMB] > 0.0 else 0.0
        rate *= py_min(1.0, py_max(floor, 2.0 - 2.0 * sliding / mp[HOLD_SPEED]))
    return rate


@njit(cache=True)
def blind(mp, ms, height):
    """:meth:`.mission.Mission.blind`."""
    return ms[PHASE] == LAND and height < mp[BLIND_HEIGHT]


@njit(cache=True)
def advance(mp, ms, p, start_p, rel_xy, height, since_fix, rel_speed, est_std):
    """:meth:`.mission.Mission.advance`; an abort is left in ``ms[ABORT]`` (1: the tag was
    lost, 2: drifted; 0: none) for the caller's list."""
    dt = mp[DT]
    ms[ABORT] = 0.0
    camera = mp[CAMERA] != 0.0
    fix_fresh = since_fix < mp[TAG_TIMEOUT]
    late = mp[PATIENCE] > 0.0 and ms[TRACKED_FOR] >= mp[PATIENCE]
    # the steady test (SteadyTest.__call__)
    xy, speed = rel_xy, rel_speed
    if mp[FILTER] > 0.0:
        ms[XY_LP] = _low_pass(ms[XY_LP], rel_xy, mp[GAIN])
        ms[SPEED_LP] = _low_pass(ms[SPEED_LP], rel_speed, mp[GAIN])
        xy, speed = ms[XY_LP], ms[SPEED_LP]
    bound = mp[SPEED_LATE] if late else mp[SPEED]
    steady_now = xy < mp[STEADY_ERROR] and speed < bound
    lost_tag = not fix_fresh and (math.isnan(mp[LOST_STD]) or est_std > mp[LOST_STD]
                                  or since_fix > mp[LOST_TIMEOUT])
    phase = ms[PHASE]
    if (not math.isnan(mp[REAPPROACH]) and (phase == TRACK or phase == LAND or phase == CLIMB)
            and rel_xy > mp[REAPPROACH]):
        ms[PHASE] = APPROACH
        ms[OFFSET] = mp[SAFE]
        ms[STEADY] = 0.0
    phase = ms[PHASE]
    if phase == TAKEOFF:
        if p[2] >= start_p[2] + 0.8 * mp[TAKEOFF_HEIGHT]:
            ms[PHASE] = APPROACH
    elif phase == APPROACH:
        if (fix_fresh or not camera) and rel_xy < mp[ACQUIRE]:
            ms[PHASE] = TRACK
            ms[TRACKED] = 1.0
            ms[STEADY] = 0.0
    elif phase == TRACK or phase == CLIMB:
        ms[OFFSET] = py_min(mp[SAFE], ms[OFFSET] + mp[DESCENT] * dt)
        if phase == CLIMB and ms[OFFSET] >= mp[SAFE] - 1e-9 and fix_fresh:
            ms[PHASE] = TRACK
        if ms[PHASE] == TRACK:
            ms[TRACKED_FOR] += dt
            steady = steady_now and (fix_fresh or not camera)
            ms[STEADY] = ms[STEADY] + dt if steady else 0.0
            if ms[STEADY] >= mp[STEADY_TIME]:
                ms[PHASE] = LAND
                ms[ATTEMPTS] += 1.0
    elif phase == LAND:
        if rel_xy < mp[HOLD_ERROR] or height < mp[BLIND_HEIGHT]:
            rate = mp[DESCENT] if ms[OFFSET] > mp[FINAL_HEIGHT] else mp[FINAL_RATE]
            ms[OFFSET] = py_max(mp[TARGET], ms[OFFSET] - rate * dt)
        lost = camera and lost_tag and height > mp[BLIND_HEIGHT]
        if lost or rel_xy > 2.0 * mp[STEADY_ERROR] + 0.3:
            ms[PHASE] = CLIMB
            ms[ABORT] = 1.0 if lost else 2.0
            ms[STEADY] = 0.0
    ms[HOLDING] = (ms[PHASE] == LAND and rel_xy >= mp[HOLD_ERROR]
                   and height >= mp[BLIND_HEIGHT])


@njit(cache=True)
def touchdown(mp, ms, height, sink, support, jolt):
    """:meth:`.mission.Mission.touchdown`."""
    if ms[PHASE] == LANDED:
        return True
    if not (mp[DETECT] != 0.0 and ms[PHASE] == LAND):
        ms[SUPPORTED] = 0.0
        ms[SUPPORT_BASE] = math.nan
        return False
    limit = mp[JOLT_LIMIT]
    if not math.isnan(limit) and blind(mp, ms, height) and jolt > limit:
        ms[PHASE] = LANDED
        return True
    if not math.isnan(limit) and mp[DETECT_SUPPORT] == 0.0:
        return False
    if math.isnan(ms[SUPPORT_BASE]):
        ms[SUPPORT_BASE] = support
    extra = support - ms[SUPPORT_BASE]
    held = (blind(mp, ms, height) and sink < 0.5 * blind_sink_rate(mp, height, 0.0)
            and extra > mp[DETECT_ACCEL])
    if not held:
        a = mp[DT] / SUPPORT_BASE_TIME
        ms[SUPPORT_BASE] += a * (support - ms[SUPPORT_BASE])
    ms[SUPPORTED] = ms[SUPPORTED] + mp[DT] if held else 0.0
    if ms[SUPPORTED] >= mp[DETECT_TIME] - 1e-9:
        ms[PHASE] = LANDED
        return True
    return False


@njit(cache=True)
def jolt(js, rate):
    """:class:`.mission.JoltMeter`'s step on ``js`` (8,): whether a rate and a change are
    kept, the last rate and the last change; 0 for the first two calls."""
    out = 0.0
    if js[0] != 0.0:
        d0, d1, d2 = rate[0] - js[2], rate[1] - js[3], rate[2] - js[4]
        if js[1] != 0.0:
            e0, e1, e2 = d0 - js[5], d1 - js[6], d2 - js[7]
            out = math.sqrt((e0 * e0 + e2 * e2) + e1 * e1)   # NumPy's norm, pinned BLAS
        js[5], js[6], js[7] = d0, d1, d2
        js[1] = 1.0
    js[2], js[3], js[4] = rate[0], rate[1], rate[2]
    js[0] = 1.0
    return out
