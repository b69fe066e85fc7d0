"""The MPC trajectory generator and its two solvers: the exact active-set method on the
condensed per-axis problems (the default) and OSQP on the sparse one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from baselines.mpc import MPCConfig, MPCGenerator
from tests.approach import START, relative_problem

# OSQP stops when every constraint row holds to eps_abs + eps_rel * max(|Ax|, |z|); the
# largest row values here are the 20 m/s speed bounds, so the plan's bound is eps * (1 + 20)
TOL = MPCConfig().eps * (1 + 20.0)
# the active-set method meets its bounds to active_set_tol, plus rounding
SOLVER_TOL = {"osqp": TOL, "active-set": 10 * MPCConfig().active_set_tol}
SOLVERS = sorted(SOLVER_TOL)


def _ref(rng, n=40):
    p0 = rng.uniform(-50, 50, 3)
    v = rng.uniform(-12, 12, 3)
    a = rng.uniform(-3, 3, 3)
    t = 0.01 * np.arange(1, n + 1)
    return (p0 + np.outer(t, v) + np.outer(t**2 / 2, a), v + np.outer(t, a), np.tile(a, (n, 1)))


def _check_bounds(gen, x0, plan, u_prev, tol=TOL):
    c = gen.cfg
    assert np.all(np.abs(plan) <= np.asarray(c.u_max) + tol)
    du = np.diff(np.vstack([u_prev, plan]), axis=0)
    assert np.all(np.abs(du) <= np.asarray(c.s) + tol)
    xs = gen.rollout(x0, plan)[1:]
    assert np.all(np.abs(xs[:, :, 1]) <= c.v_max + tol)
    assert np.all(np.abs(xs[:, :, 2]) <= c.a_max + tol)


GENS = {name: MPCGenerator(MPCConfig(solver=name)) for name in SOLVERS}


def _feasible_by_construction(gen, x0, u_prev):
    """A start is feasible if ramping the jerk to zero at the rate bound keeps every
    constraint over the horizon (a witness input exists)."""
    c = gen.cfg
    s = np.asarray(c.s)
    plan, u = [], u_prev.copy()
    for _ in range(c.horizon):
        u = u - np.clip(u, -s, s)
        plan.append(u.copy())
    xs = gen.rollout(x0, np.array(plan))[1:]
    return bool(np.all(np.abs(xs[:, :, 1]) <= c.v_max) and np.all(np.abs(xs[:, :, 2]) <= c.a_max))


@pytest.mark.parametrize("solver", SOLVERS)
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_mpc_meets_every_bound_from_random_feasible_starts(solver, seed):
    gen = GENS[solver]
    rng = np.random.default_rng(seed)
    c = gen.cfg
    x0 = np.column_stack([rng.uniform(-50, 50, 3), rng.uniform(-0.95, 0.95, 3) * c.v_max,
                          rng.uniform(-0.9, 0.9, 3) * c.a_max])
    u_prev = rng.uniform(-0.9, 0.9, 3) * np.asarray(c.u_max)
    assume(_feasible_by_construction(gen, x0, u_prev))
    gen.reset()
    gen.u_prev = u_prev
    ok, plan = gen.solve(*_ref(rng), x0=x0)
    assert ok, gen.last_status
    _check_bounds(gen, x0, plan, gen.u_prev, SOLVER_TOL[solver])


def _cost(gen, x0, plan, ref):
    c = gen.cfg
    xs = gen.rollout(x0, plan)[1:]
    r = np.stack(ref, axis=-1)
    e = xs - r
    q = np.tile(np.asarray(c.q), (len(plan), 3, 1))
    q[-1] = np.asarray(c.q_final)
    return float(np.sum(q * e**2) + np.sum(np.asarray(c.p) * plan**2))


TIGHT = MPCConfig(solver="osqp", eps=1e-10, max_iter=400000, extra={"polishing": True})


def test_osqp_at_its_default_tolerance_matches_a_tightly_solved_reference():
    tight = MPCGenerator(TIGHT)
    loose = GENS["osqp"]
    rng = np.random.default_rng(4)
    for _ in range(10):
        x0 = np.column_stack([rng.uniform(-20, 20, 3), rng.uniform(-8, 8, 3),
                              rng.uniform(-2, 2, 3)])
        ref = _ref(rng)
        for g in (loose, tight):
            g.reset()
        ok1, plan = loose.solve(*ref, x0=x0)
        ok2, best = tight.solve(*ref, x0=x0)
        assert ok1 and ok2
        c1, c2 = _cost(loose, x0, plan, ref), _cost(tight, x0, best, ref)
        # the default tolerance may undercut the tight optimum by a hair (its constraints
        # hold to the tolerance); either way the costs agree closely
        assert abs(c1 - c2) / c2 < 1e-3
        # the first input, the one applied, agrees to a small fraction of its range
        assert np.max(np.abs(plan[0] - best[0])) < 0.02


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_active_set_solution_is_osqp_solved_tightly(seed):
    """The exact method's plan is the optimum OSQP converges to, from random feasible starts
    where many bounds are active (a far reference drives the jerk along its rate bound), to
    the tight solve's own accuracy; and no feasible plan costs less."""
    rng = np.random.default_rng(seed)
    gen, tight = GENS["active-set"], MPCGenerator(TIGHT)
    c = gen.cfg
    x0 = np.column_stack([rng.uniform(-50, 50, 3), rng.uniform(-0.95, 0.95, 3) * c.v_max,
                          rng.uniform(-0.9, 0.9, 3) * c.a_max])
    u_prev = rng.uniform(-0.9, 0.9, 3) * np.asarray(c.u_max)
    assume(_feasible_by_construction(gen, x0, u_prev))
    ref = _ref(rng)
    for g in (gen, tight):
        g.reset()
        g.u_prev = u_prev
    ok1, plan = gen.solve(*ref, x0=x0)
    assert ok1, gen.last_status
    ok2, best = tight.solve(*ref, x0=x0)
    assume(ok2)   # OSQP at 1e-10 does not always converge in 400k iterations: no reference
    assert np.max(np.abs(plan - best)) < 1e-4
    assert _cost(gen, x0, plan, ref) <= _cost(tight, x0, best, ref) * (1 + 1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_start_outside_the_feasible_set(solver):
    """At the speed bound and still accelerating hard, with the jerk pushing on, no plan keeps
    the speed bound within the jerk-rate bound. The active-set solver plans with the jerk and
    jerk-rate bounds alone (counted in ``relaxed``; the model's state is clipped to the
    bounds); OSQP's solve fails (counted; the jerk is held within its bounds)."""
    gen = MPCGenerator(MPCConfig(solver=solver))
    c = gen.cfg
    gen.sync(np.zeros(3), np.array([c.v_max, 0.0, 0.0]), np.array([c.a_max, 0.0, 0.0]),
             np.array([c.u_max[0], 0.0, 0.0]))
    t = c.horizon
    zeros = np.zeros((t, 3))
    out = gen.step(zeros, zeros, zeros, np.zeros(3), np.zeros(3), np.zeros(3))
    assert abs(out.jerk[0] - c.u_max[0]) <= c.s[0] + 1e-12
    assert abs(out.velocity[0]) <= c.v_max and abs(out.acceleration[0]) <= c.a_max
    if solver == "osqp":
        assert not out.solved and gen.failures == 1 and gen.relaxed == 0
        return
    assert out.solved and gen.failures == 0 and gen.relaxed == 1
    assert gen.last_status == "solved without the speed and acceleration bounds"
    # the relaxed plan brakes the jerk as hard as its rate bound lets it
    np.testing.assert_allclose(out.jerk[0], c.u_max[0] - c.s[0], atol=1e-9)


def test_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="mpc.solver must be one of active-set, osqp"):
        MPCConfig(solver="cvxgen")


def test_mpc_tracks_a_moving_reference_with_its_own_model():
    g = MPCGenerator()
    v = np.array([11.5, 0.0, 0.0])
    p = np.array([0.0, 0.0, 10.0])
    g.sync(p, v, np.zeros(3))
    for _ in range(200):
        t = 0.01 * np.arange(1, 41)
        out = g.step(p + np.outer(t, v), np.tile(v, (40, 1)), np.zeros((40, 3)), g.state[:, 0],
                     g.state[:, 1], g.state[:, 2])
        p = p + v * 0.01
        assert out.solved
    np.testing.assert_allclose(out.position, p, atol=1e-3)
    np.testing.assert_allclose(out.velocity, v, atol=1e-3)
    assert g.failures == 0 and g.solves == 200


@pytest.mark.parametrize("solver", SOLVERS)
def test_failed_solve_is_counted_and_never_used(solver):
    g = MPCGenerator(MPCConfig(solver=solver, max_iter=1))
    g.sync(np.zeros(3), np.zeros(3), np.zeros(3))
    ref = _ref(np.random.default_rng(0))
    out = g.step(*ref, np.zeros(3), np.zeros(3), np.zeros(3))
    assert not out.solved and g.failures == 1
    # no plan yet: the jerk is held at the previous input (zero), within the rate bound
    np.testing.assert_array_equal(out.jerk, np.zeros(3))


def _offset_decay(cfg, seconds):
    """Error of the generator's model after ``seconds`` on a 11.5 m/s, 78 m circle,
    starting 0.5 m off it."""
    import math

    g = MPCGenerator(cfg)
    w = 11.5 / 78.0

    def state(t):
        th = w * t
        p = np.array([78 * math.cos(th), 78 * math.sin(th), 8.0])
        v = np.array([-78 * w * math.sin(th), 78 * w * math.cos(th), 0.0])
        return p, v, -w * w * np.array([p[0], p[1], 0.0])

    p, v, a = state(0.0)
    g.sync(p + np.array([0.5, 0.0, 0.0]), v, a)
    taus = 0.01 * np.arange(1, 41)
    for k in range(int(seconds * 100)):
        ref = [state(k * 0.01 + x) for x in taus]
        out = g.step(*(np.array([r[i] for r in ref]) for i in range(3)), g.state[:, 0],
                     g.state[:, 1], g.state[:, 2])
    return float(np.linalg.norm(out.position - state(seconds)[0]))


def test_table2_weights_work_off_offsets_slowly():
    """The property documented in MPCConfig: seconds to work off a 0.5 m offset with
    Table 2's weights, about 2 s with lighter velocity/acceleration weights."""
    assert _offset_decay(MPCConfig(), 2.0) > 0.3
    assert 0.05 < _offset_decay(MPCConfig(), 5.0) < 0.2
    light = MPCConfig(q=(6000.0, 1000.0, 100.0), q_final=(6000.0, 1000.0, 100.0))
    assert _offset_decay(light, 2.0) < 0.15


@pytest.mark.parametrize("solver", SOLVERS)
def test_set_weights_solves_as_a_generator_built_with_them(solver):
    """Changing the weights of a live generator gives the plan of one built with the new
    weights (to the solver's tolerance), and a reset restores the configuration's."""
    rng = np.random.default_rng(7)
    light = (6000.0, 600.0, 60.0)
    live = MPCGenerator(MPCConfig(solver=solver))
    fresh = MPCGenerator(MPCConfig(solver=solver, q=light, q_final=light))
    ref = _ref(rng)
    x0 = np.stack([ref[0][0] - 0.5, ref[1][0], ref[2][0]], axis=-1)
    live.solve(*ref, x0=x0)                     # warm with Table 2's weights first
    live.set_weights(light)
    ok_a, plan_a = live.solve(*ref, x0=x0)
    ok_b, plan_b = fresh.solve(*ref, x0=x0)
    assert ok_a and ok_b
    assert np.max(np.abs(plan_a - plan_b)) < 20 * TOL
    _, table2 = MPCGenerator(MPCConfig(solver=solver)).solve(*ref, x0=x0)
    assert np.max(np.abs(plan_a - table2)) > 0.5  # m/s^3: the weights did change the plan
    live.reset()
    _, again = live.solve(*ref, x0=x0)
    assert np.max(np.abs(again - table2)) < 20 * TOL
    with pytest.raises(ValueError, match="positive"):
        live.set_weights((6000.0, 0.0, 60.0))


def test_anchor_moves_position_and_velocity_only():
    """The labelling mode's re-anchoring keeps the model's acceleration and the jerk
    limiter's memory (a restart zeroes the jerk), and acts only past its distance."""
    cfg = MPCConfig(anchor_distance=0.2)
    gen = MPCGenerator(cfg)
    t = cfg.horizon
    ref_p = np.tile([5.0, 0.0, 1.0], (t, 1))
    zeros = np.zeros((t, 3))
    p = np.zeros(3)
    for _ in range(30):
        out = gen.step(ref_p, zeros, zeros, p, np.zeros(3), np.zeros(3))
        p = out.position.copy()
    u_before = gen.u_prev.copy()
    assert np.abs(u_before).max() > 0.0
    # 0.1 m off: inside the anchor distance, the model keeps its own position
    gen.step(ref_p, zeros, zeros, gen.state[:, 0] + [0.1, 0.0, 0.0], np.zeros(3), np.zeros(3))
    assert gen.started
    state = gen.state.copy()
    far = state[:, 0] + [0.0, 0.5, 0.0]
    gen.anchor(far, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(gen.state[:, 0], far)
    np.testing.assert_array_equal(gen.state[:, 1], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(gen.state[:, 2], state[:, 2])
    # through step: 0.5 m off anchors (jerk memory kept), 3 m off restarts (jerk zeroed)
    gen2 = MPCGenerator(cfg)
    gen2.state, gen2.u_prev, gen2.started = state.copy(), u_before.copy(), True
    out = gen2.step(ref_p, zeros, zeros, far, np.zeros(3), np.zeros(3))
    assert np.linalg.norm(out.position - far) < 0.1
    assert np.abs(out.jerk - u_before).max() <= max(cfg.s) + 1e-12
    gen3 = MPCGenerator(MPCConfig(anchor_distance=None))
    gen3.state, gen3.u_prev, gen3.started = state.copy(), u_before.copy(), True
    out3 = gen3.step(ref_p, zeros, zeros, far, np.zeros(3), np.zeros(3))
    assert np.linalg.norm(out3.position - state[:, 0]) < 0.1


def test_warm_started_solves_equal_cold_ones_along_a_recovery():
    """The active-set method starts each solve from the last one's active set; along an
    approach to a circling platform from 30 m (the jerk on its rate bound for seconds, then
    tracking) every plan equals the one solved from scratch, to rounding, and most solves
    need no step beyond the guess."""
    from baselines.condensed import CondensedQP

    gen = MPCGenerator(MPCConfig(solver="active-set"))
    c = gen.cfg
    cold = CondensedQP(gen.a_mat, gen.b_vec, c.horizon, c.p, c.u_max, c.s, c.v_max, c.a_max,
                       c.active_set_tol, c.max_iter)
    gen.sync(START, np.zeros(3), np.zeros(3))
    free = 0
    for step in range(600):
        (ref_p, ref_v, ref_a), x0, ref = relative_problem(gen, step)
        cold.reset(c.q, c.q_final)
        status, plan_cold = cold.solve(x0, ref, gen.u_prev)
        ok, plan = gen.solve(ref_p, ref_v, ref_a)
        assert ok and status == 0
        np.testing.assert_allclose(plan, plan_cold, rtol=0, atol=1e-9)
        free += gen.last_iterations == 0
        gen.step(ref_p, ref_v, ref_a, gen.state[:, 0], gen.state[:, 1], gen.state[:, 2])
    assert free > 300


def test_track_guard_withdraws_the_tracking_weights_only_once_converged():
    """Armed only after the gap has come under a third of the limit (the acquisition starts
    metres off), then tripped past the limit and released under the third."""
    from baselines.mission import TrackGuard

    g = TrackGuard(1.5)
    assert [g.allows(x) for x in (2.8, 2.0, 1.6)] == [True, True, True]   # not armed yet
    assert g.allows(0.4) and g.armed
    assert [g.allows(x) for x in (1.2, 1.6, 1.2, 0.6, 0.49, 1.0)] == \
        [True, False, False, False, True, True]
    g.reset()
    assert not g.armed and g.allows(3.0)
