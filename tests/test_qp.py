"""The active-set solver's compiled kernels (:mod:`baselines.qp`) against what they stand
for, bit for bit: the bound a dense row-by-row scan would pick, the products with the factor,
and the generator's one-call step against its solve and advance."""

from __future__ import annotations

import numpy as np

from baselines.mpc import MPCConfig, MPCGenerator
from tests.approach import START, circling_reference, relative_problem


def _check_most_violated(cqp, b: np.ndarray, x: np.ndarray, tol: float) -> None:
    """The kernel's choice of bound and its slack against a row-by-row scan's, in the
    full problem and in its jerk bounds alone."""
    from baselines import qp

    for n_rows in (cqp.c_mat.shape[0], 4 * len(x)):
        want = np.empty(n_rows)
        for con in range(n_rows):
            acc = -b[con]
            for i in range(cqp.band[con, 0], cqp.band[con, 1]):
                acc += cqp.c_mat[con, i] * x[i]
            want[con] = acc
        low = int(np.argmin(want))
        p, worst = qp.most_violated(cqp.c_mat[:n_rows], cqp.band[:n_rows], cqp.model,
                                    b[:n_rows], x, tol, np.empty((2, len(x))))
        if want[low] < -tol:
            assert (p, worst) == (low, want[low])
        else:
            assert p == -1


def test_the_solver_sums_by_columns_as_its_rows_would_to_the_bit():
    """The active-set kernels' sums keep each row's terms in order, so the bound they pick
    and its slack are a row-by-row scan's bit for bit: the most violated bound, found from
    the model's recursion with only the rows near the threshold summed exactly, whatever
    the rows' slacks (here many bounds exactly active, or a rounding away from it, as in a
    warm-started solve), in the full problem and in its jerk bounds alone; and the
    products with the factor."""
    from baselines import qp
    from baselines.condensed import CondensedQP

    check = _check_most_violated
    gen = MPCGenerator(MPCConfig(solver="active-set"))
    c = gen.cfg
    cqp = CondensedQP(gen.a_mat, gen.b_vec, c.horizon, c.p, c.u_max, c.s, c.v_max, c.a_max,
                      c.active_set_tol, c.max_iter)
    rng = np.random.default_rng(7)
    t, rows = c.horizon, cqp.c_mat.shape[0]
    tol = 1e-9
    for trial in range(400):
        x = rng.normal(size=t) * 3.0
        exact = np.empty(rows)
        for con in range(rows):             # row by row over the band, as written out
            acc = 0.0
            for i in range(cqp.band[con, 0], cqp.band[con, 1]):
                acc += cqp.c_mat[con, i] * x[i]
            exact[con] = acc
        b = exact - np.abs(rng.normal(size=rows))      # every bound met with room
        # some speed and acceleration bounds a few ulps either side of the threshold
        edge = (rng.random(rows) < 0.5) & (np.arange(rows) >= 4 * t)
        b[edge] = (exact + tol + np.spacing(abs(exact)) * rng.integers(-8, 9, rows))[edge]
        if trial % 2 == 0:              # alone, or among bounds active, nearly or violated
            check(cqp, b, x, tol)
            continue
        near = rng.random(rows) < 0.3
        shift = rng.choice([0.0, 1e-15, -1e-15, tol, -tol, 2 * tol, 1e-6], size=rows)
        b[near] = exact[near] + (shift * np.where(rng.random(rows) < 0.5, 1.0,
                                                  1.0 + abs(exact)))[near]
        if trial % 4 == 1:                              # and some violated
            worse = rng.random(rows) < 0.05
            b[worse] = exact[worse] + rng.random(int(worse.sum()))
        check(cqp, b, x, tol)
        jt = rng.normal(size=(t, t))
        con = int(rng.integers(4 * t, rows))
        d = np.empty(t)
        qp.project(jt, cqp.c_mat, cqp.band, con, d)
        lo, hi = cqp.band[con]
        for k in range(t):
            acc = 0.0
            for i in range(lo, hi):
                acc += jt[k, i] * cqp.c_mat[con, i]
            assert d[k] == acc


def test_the_one_call_step_is_the_solve_then_the_advance_to_the_bit():
    """:meth:`MPCGenerator.step` solves and advances in one compiled call with the
    active-set solver; along an approach to a circling platform from 30 m it flies the
    same bits as :meth:`MPCGenerator.solve` followed by the model's advance."""
    from baselines.qp import _advance_kernel

    fused, parts = (MPCGenerator(MPCConfig(solver="active-set")) for _ in range(2))
    c = fused.cfg
    for g in (fused, parts):
        g.sync(START, np.zeros(3), np.zeros(3))
    s, u_max = np.asarray(c.s, dtype=float), np.asarray(c.u_max, dtype=float)
    for step in range(500):
        ref_p, ref_v, ref_a = circling_reference(c, step)
        out = fused.step(ref_p, ref_v, ref_a, *fused.state.T)
        ok, plan = parts.solve(ref_p, ref_v, ref_a)
        assert ok and out.solved
        x_next, u_next = np.empty((3, 3)), np.empty(3)
        _advance_kernel(parts.state, parts.u_prev, plan[0], s, u_max, float(c.v_max),
                        float(c.a_max), parts.a_mat, parts.b_vec, x_next, u_next)
        parts.state, parts.u_prev = x_next, u_next
        assert np.array_equal(fused.state, parts.state)
        assert np.array_equal(out.jerk, u_next) and np.array_equal(out.position, x_next[:, 0])
        assert fused.last_iterations == parts.last_iterations


def _axis_problem(cqp, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray, axis: int,
                  pj: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axis ``axis``'s condensed problem as :mod:`baselines.condensed` defines it, formed
    densely: ``H``, ``g`` and ``b`` for ``1/2 u' H u + g' u`` subject to ``C u >= b``."""
    t = cqp.t
    w = cqp.wts
    h = 2.0 * (sum(cqp.gam[s].T @ (w[:, s, None] * cqp.gam[s]) for s in range(3))
               + cqp.p[axis] * np.eye(t))
    g = sum(2.0 * cqp.gam[s].T @ (w[:, s] * (cqp.phi[s] @ x0[axis] - ref[:, axis, s]))
            for s in range(3)) - 2.0 * pj
    fv, fa = cqp.phi[1] @ x0[axis], cqp.phi[2] @ x0[axis]
    um, sa, vm, am = cqp.u_max[axis], cqp.s[axis], cqp.v_max, cqp.a_max
    b = np.concatenate([np.full(2 * t, -um), np.full(2 * t, -sa), -vm - fv, -vm + fv,
                        -am - fa, -am + fa])
    b[2 * t] += u_prev[axis]
    b[3 * t] -= u_prev[axis]
    return h, g, b


def _condensed():
    from baselines.condensed import CondensedQP

    gen = MPCGenerator(MPCConfig(solver="active-set"))
    c = gen.cfg
    cqp = CondensedQP(gen.a_mat, gen.b_vec, c.horizon, c.p, c.u_max, c.s, c.v_max, c.a_max,
                      c.active_set_tol, c.max_iter)
    cqp.reset(c.q, c.q_final)
    return gen, cqp


def test_the_riccati_recursion_gives_the_dense_unconstrained_minimum():
    """Each axis's unconstrained minimum by the Riccati recursion (:func:`qp.unconstrained`,
    ``O(T)``) is ``-H^-1 g`` of the dense condensed problem, to rounding, with and without a
    reference jerk and for the tracking weights too."""
    from baselines import qp

    gen, cqp = _condensed()
    rng = np.random.default_rng(3)
    t = cqp.t
    for trial in range(60):
        if trial == 30:
            cqp.set_weights((400.0, 40.0, 4.0), (4000.0, 400.0, 40.0))   # other weights
        x0 = rng.normal(size=(3, 3)) * np.array([0.0, 4.0, 2.0])
        ref = rng.normal(size=(t, 3, 3)) * np.array([20.0, 5.0, 2.0])
        pj = rng.normal(size=3) * 20.0 if trial % 2 else np.zeros(3)
        xu = np.empty((3, t))
        qp.unconstrained(cqp.lq, cqp.wts, cqp.model, x0, ref, pj, np.empty((3, 3)), xu)
        for axis in range(3):
            h, g, _ = _axis_problem(cqp, x0, ref, np.zeros(3), axis, pj[axis])
            want = np.linalg.solve(h, -g)
            assert np.max(np.abs(xu[axis] - want)) <= 1e-10 * (1.0 + np.max(np.abs(want)))


def test_every_plan_meets_the_optimality_conditions_on_its_active_set():
    """Along an approach to a circling platform from 30 m (the jerk on its rate bound for
    seconds, many bounds active, each solve warm-started from the last), every axis's plan
    is the optimum of its dense problem by the KKT conditions: every bound holds to the
    solver's tolerance, the active ones with equality, and the gradient ``H u + g`` is a
    non-negative combination of the active rows."""
    gen, cqp = _condensed()
    gen.sync(START, np.zeros(3), np.zeros(3))
    most = 0
    for step in range(400):
        (ref_p, ref_v, ref_a), x0, ref = relative_problem(gen, step)
        status, plan = cqp.solve(x0, ref, gen.u_prev)
        assert status == 0
        for axis in range(3):
            h, g, b = _axis_problem(cqp, x0, ref, gen.u_prev, axis)
            u = plan[:, axis]
            slack = cqp.c_mat @ u - b
            assert slack.min() >= -1e-9
            active = cqp.guess[axis][:cqp.n_guess[axis]]
            most = max(most, len(active))
            assert np.max(np.abs(slack[active]), initial=0.0) <= 1e-9
            grad = h @ u + g
            n_a = cqp.c_mat[active].T
            lam = np.linalg.lstsq(n_a, grad, rcond=None)[0] if len(active) else np.zeros(0)
            assert np.max(np.abs(n_a @ lam - grad)) <= 1e-7 * (1.0 + np.max(np.abs(grad)))
            assert lam.min(initial=0.0) >= -1e-7 * (1.0 + np.max(np.abs(lam), initial=0.0))
        gen.step(ref_p, ref_v, ref_a, gen.state[:, 0], gen.state[:, 1], gen.state[:, 2])
    assert most >= 20
