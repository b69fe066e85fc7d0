"""The generator on a turn: the paper's input cost against one that weighs the plan's jerk
against the reference's (:attr:`baselines.mpc.MPCConfig.jerk_reference`)."""

from __future__ import annotations

import numpy as np
import pytest
from test_mpc import SOLVERS, _ref

from baselines.mpc import MPCConfig, MPCGenerator


def _circle(speed, radius, t):
    """Position, velocity, acceleration and jerk on a level circle about the origin."""
    w = speed / radius
    c, s = np.cos(w * t), np.sin(w * t)
    return (np.array([radius * c, radius * s, 5.0]), np.array([-speed * s, speed * c, 0.0]),
            np.array([-speed * w * c, -speed * w * s, 0.0]),
            np.array([speed * w * w * s, -speed * w * w * c, 0.0]))


def _turn_offset(jerk_reference, solver="active-set", speed=15.0, radius=50.0):
    """The generator's mean offset (m) from its target over the last second of 20 s on a
    circle, tracked with the default reference's weights from a start on it."""
    from baselines.kalman import predict_window
    from baselines.presets import TRACKING_SETTINGS

    q = TRACKING_SETTINGS["track_q"]
    gen = MPCGenerator(MPCConfig(q=q, q_final=q, jerk_reference=jerk_reference,
                                 solver=solver))
    gen.sync(*_circle(speed, radius, 0.0)[:3])
    taus = 0.01 * np.arange(1, gen.cfg.horizon + 1)
    gaps = []
    for k in range(2000):
        p, v, a, j = _circle(speed, radius, 0.01 * k)
        rp, rv, ra = predict_window(p, v, a, j, taus)
        out = gen.step(rp, rv, ra, gen.state[:, 0], gen.state[:, 1], gen.state[:, 2], ref_j=j)
        gaps.append(out.position - rp[0])
    return float(np.linalg.norm(np.mean(gaps[-100:], axis=0)))


def test_the_paper_cost_runs_ahead_on_a_turn_and_the_jerk_reference_does_not():
    # on a 15 m/s circle of 50 m the platform's jerk is w^2 v = 1.35 m/s^3; the paper's input
    # cost p u^2 holds the plan's jerk short of it and the generator settles ahead of its
    # target (measured 0.05 m); weighing the jerk against the reference's removes that
    assert _turn_offset(False) > 0.03
    assert _turn_offset(True) < 0.005
    assert _turn_offset(True, solver="osqp") < 0.01


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_zero_jerk_reference_is_the_papers_cost_bit_for_bit(solver):
    rng = np.random.default_rng(7)
    ref = _ref(rng)
    x0 = np.stack([ref[0][0] - 0.3, ref[1][0], ref[2][0]], axis=1)
    paper = MPCGenerator(MPCConfig(solver=solver))
    zero = MPCGenerator(MPCConfig(solver=solver, jerk_reference=True))
    ok1, plan1 = paper.solve(*ref, x0=x0)
    ok2, plan2 = zero.solve(*ref, x0=x0, ref_j=np.zeros(3))
    assert ok1 and ok2
    np.testing.assert_array_equal(plan1, plan2)
    # and without the setting a jerk handed in is ignored
    ok3, plan3 = MPCGenerator(MPCConfig(solver=solver)).solve(*ref, x0=x0, ref_j=np.ones(3))
    np.testing.assert_array_equal(plan1, plan3)
