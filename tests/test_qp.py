"""The active-set solver's compiled kernels (:mod:`baselines.qp`) against what they stand
for, bit for bit: the bound a dense row-by-row scan would pick, the products with the factor,
and the generator's one-call step against its solve and advance."""

from __future__ import annotations

import numpy as np

from baselines.mpc import MPCConfig, MPCGenerator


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
                                    b[:n_rows], x, tol)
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
    w, radius = 11.5 / 78.0, 78.0
    taus = c.dt * np.arange(1, c.horizon + 1)
    for g in (fused, parts):
        g.sync(np.array([radius + 30.0, 0.0, 10.0]), np.zeros(3), np.zeros(3))
    s, u_max = np.asarray(c.s, dtype=float), np.asarray(c.u_max, dtype=float)
    for step in range(500):
        th = w * (step * c.dt + taus)
        ref_p = np.column_stack([radius * np.cos(th), radius * np.sin(th), np.full_like(th, 8)])
        ref_v = np.column_stack([-radius * w * np.sin(th), radius * w * np.cos(th), 0 * th])
        ref_a = np.column_stack([-w * w * ref_p[:, 0], -w * w * ref_p[:, 1], 0 * th])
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
