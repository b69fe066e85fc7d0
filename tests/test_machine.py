"""The compiled landing state machine (baselines/machine.py) against the Python one
(baselines/mission.py): the same inputs step both to the same state, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import machine
from baselines.mission import ABORT, ABORTS, JoltMeter, Mission, blind_sink_rate
from baselines.presets import PRESETS
from baselines.settings import PolicyConfig

CONFIGS = {
    "default": PolicyConfig(),
    "paper": PolicyConfig(land_detect=True, steady_filter=0.0),
    "filtered": PolicyConfig(steady_filter=1.0, lost_std=0.1, land_detect_jolt=0.3,
                             steady_patience=2.0, reapproach_distance=6.0),
    "jolt only": PolicyConfig(land_detect_jolt=0.3, land_detect_support=False,
                              flare_height=0.5, sink_hold_speed=0.4, sink_hold_climb=0.3),
    "no camera": PolicyConfig(camera=False),
}


def _inputs(rng: np.random.Generator, k: int) -> tuple:
    """One step's inputs, drifting so that every phase is met: close and steady, then far
    or without fixes a while above the blind height, then down below it."""
    m = k % 1800
    calm = not 600 <= m < 750
    rel_xy = abs(rng.normal(0.1, 0.05) if calm else rng.normal(0.7, 0.4))
    height = abs(2.5 - 1.3 * min(1.0, m / 1200) - max(0.0, (m - 1200) / 600)
                 + rng.normal(0.0, 0.05))
    since_fix = rng.exponential(0.02 if calm else 0.6)
    rel_speed = abs(rng.normal(0.15, 0.05) if calm else rng.normal(0.6, 0.3))
    est_std = abs(rng.normal(0.06, 0.05))
    contact = m > 1650               # held up, then struck (the land detector's cases)
    sink = rng.normal(0.0, 0.05 if contact else 0.2)
    support = rng.normal(2.0 if contact else 0.0, 0.3)
    jolt = abs(rng.normal(0.5 if m > 1750 else 0.05, 0.1))
    p = np.array([0.0, 0.0, 1.0 + k * 0.01])
    return p, rel_xy, height, since_fix, rel_speed, est_std, sink, support, jolt


@pytest.mark.parametrize("name", [*CONFIGS, *sorted(PRESETS)])
def test_the_compiled_machine_steps_as_the_python_one(name):
    cfg = CONFIGS[name] if name in CONFIGS else PolicyConfig(**PRESETS[name])
    mp = machine.params(cfg)
    ours, theirs = Mission(cfg), Mission(cfg)
    start = np.zeros(3)
    ours.start(start), theirs.start(start)
    rng = np.random.default_rng(7)
    phases, aborts, their_aborts = set(), [], []
    for k in range(4000):
        p, rel_xy, height, since_fix, rel_speed, est_std, sink, support, jolt = _inputs(rng, k)
        theirs.advance(p, start, rel_xy, height, since_fix, rel_speed, est_std)
        machine.advance(mp, ours.state, p, start, rel_xy, height, since_fix, rel_speed, est_std)
        if ours.state[ABORT]:
            aborts.append(ABORTS[int(ours.state[ABORT])])
        assert theirs.touchdown(height, sink, support, jolt) == machine.touchdown(
            mp, ours.state, height, sink, support, jolt)
        assert machine.blind(mp, ours.state, height) == theirs.blind(height)
        assert machine.blind_sink_rate(mp, height, rel_speed) == blind_sink_rate(
            cfg, height, rel_speed)
        # every entry but the abort code (Python keeps its list) the same to the bit
        np.testing.assert_array_equal(ours.state[:ABORT], theirs.state[:ABORT])
        phases.add(theirs.phase)
        if theirs.phase == "landed":   # start again from the approach
            their_aborts += theirs.aborts
            for m in (ours, theirs):
                m.reset()
                m.phase = "approach"
    assert aborts == their_aborts + theirs.aborts and aborts
    assert {"approach", "track", "land", "climb", "landed"} <= phases


def test_the_compiled_jolt_meter_gives_the_python_one():
    rng = np.random.default_rng(3)
    meter, js = JoltMeter(), np.zeros(8)
    for k in range(300):
        if k % 97 == 0:
            meter.reset()
            js[:] = 0.0
        rate = rng.normal(0.0, 0.5, 3)
        want = meter(rate)
        assert machine.jolt(js, rate) == want
        np.testing.assert_array_equal(js, meter.state)
    assert not math.isnan(want)


def test_min_and_max_keep_pythons_choice_of_equals():
    assert math.copysign(1.0, machine.py_min(0.0, -0.0)) == math.copysign(1.0, min(0.0, -0.0))
    assert math.copysign(1.0, machine.py_max(-0.0, 0.0)) == math.copysign(1.0, max(-0.0, 0.0))
