"""An exact dense QP solver for the MPC generator's per-axis problems, compiled with Numba.

The generator's QP (:mod:`.mpc`) is three independent problems, one an axis, because its
weights are diagonal and its bounds per axis. Condensed (the states eliminated through the
model), each is a small dense strictly convex QP in the axis's ``T`` jerk inputs::

    minimise  1/2 u' H u + g' u    subject to  C u >= b

with ``H`` fixed for a set of weights, ``C`` fixed, and only ``g`` (start state, reference)
and ``b`` (start state, last input) changing each step. This module solves it with the dual
active-set method of Goldfarb and Idnani (Math. Programming 27, 1983): start at the
unconstrained minimum, add the most violated constraint, step in the primal and the dual
until it holds (dropping constraints whose multiplier would turn negative), and repeat until
none is violated. At the end the solution is exact to rounding, and the active set and its
multipliers are known. With few active constraints, the generator's usual case, a solve is a
few thousand floating-point operations; OSQP's ADMM on the sparse problem needs tens of
iterations for its 1e-3 tolerance. ``H``'s inverse factor ``J = L^-T`` (``H = L L'``) is
computed once per set of weights (:func:`inverse_factor`).

The kernels are plain ``@njit`` without ``fastmath``: IEEE arithmetic in the written order,
the same bits on every run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SOLVED, INFEASIBLE, DEGENERATE, MAX_ITER, RELAXED = 0, 1, 2, 3, 4
STATUS = {SOLVED: "solved", INFEASIBLE: "primal infeasible", DEGENERATE: "degenerate active set",
          RELAXED: "solved without the speed and acceleration bounds",
          MAX_ITER: "maximum iterations reached"}


def inverse_factor(h: np.ndarray) -> np.ndarray:
    """``J' = L^-1`` for ``H = L L'`` (``J J' = H^-1``), the form :func:`solve_qp` takes (its
    rows are J's columns); raises if ``H`` is not positive definite."""
    return np.ascontiguousarray(np.linalg.inv(np.linalg.cholesky(h)))


@njit(cache=True)
def _add(jt: np.ndarray, r_mat: np.ndarray, d: np.ndarray, q: int) -> bool:
    """Append the constraint whose ``d = J' n`` is given to the factorisation of the ``q``
    active ones: Givens rotations of J's columns q..n-1 (``jt``'s rows) zero ``d`` below row
    q, and ``d``'s head becomes R's new column. False if the constraint depends on the active
    ones."""
    n = jt.shape[0]
    for jj in range(n - 1, q, -1):
        cc = d[jj - 1]
        ss = d[jj]
        if ss == 0.0:
            continue
        h = math.hypot(cc, ss)
        cc /= h
        ss /= h
        d[jj - 1] = h
        d[jj] = 0.0
        lo = jt[jj - 1]
        hi = jt[jj]
        for k in range(n):
            a = lo[k]
            b = hi[k]
            lo[k] = cc * a + ss * b
            hi[k] = -ss * a + cc * b
    for k in range(q + 1):
        r_mat[k, q] = d[k]
    scale = 0.0
    for k in range(q + 1):
        scale = max(scale, abs(d[k]))
    return abs(d[q]) > 1e-12 * max(scale, 1.0)


@njit(cache=True)
def _drop(jt: np.ndarray, r_mat: np.ndarray, active: np.ndarray, mult: np.ndarray, q: int,
          l: int) -> None:
    """Remove active constraint ``l`` (of ``q``): shift R's columns and the active lists left,
    then Givens rotations of R's rows (and the same of J's columns) restore R's triangle."""
    for k in range(l, q - 1):
        active[k] = active[k + 1]
        mult[k] = mult[k + 1]
        for i in range(q):
            r_mat[i, k] = r_mat[i, k + 1]
    for i in range(q):
        r_mat[i, q - 1] = 0.0
    n = jt.shape[0]
    for jj in range(l, q - 1):
        cc = r_mat[jj, jj]
        ss = r_mat[jj + 1, jj]
        h = math.hypot(cc, ss)
        if h == 0.0:
            continue
        cc /= h
        ss /= h
        for k in range(jj, q - 1):
            a = r_mat[jj, k]
            b = r_mat[jj + 1, k]
            r_mat[jj, k] = cc * a + ss * b
            r_mat[jj + 1, k] = -ss * a + cc * b
        r_mat[jj + 1, jj] = 0.0
        lo = jt[jj]
        hi = jt[jj + 1]
        for k in range(n):
            a = lo[k]
            b = hi[k]
            lo[k] = cc * a + ss * b
            hi[k] = -ss * a + cc * b


@njit(cache=True)
def _row_slack(c_mat: np.ndarray, band: np.ndarray, b: np.ndarray, x: np.ndarray,
               con: int) -> float:
    """``C_con x - b_con``, summed over the row's band in order from ``-b_con``."""
    acc = -b[con]
    n_p = c_mat[con]
    for i in range(band[con, 0], band[con, 1]):
        acc += n_p[i] * x[i]
    return acc


@njit(cache=True)
def most_violated(c_mat: np.ndarray, band: np.ndarray, model: np.ndarray, b: np.ndarray,
                  x: np.ndarray, tol: float) -> tuple[int, float]:
    """The row with the largest violation of ``C x >= b`` beyond ``tol`` and its slack
    (``-1`` if none), for :func:`.condensed.constraint_matrix`'s ``C``: ``4T`` rows of
    ``+-u`` and ``+-(u_k - u_{k-1})``, then (when ``b`` has ``8T`` rows) ``+-v_k`` and
    ``+-a_k``, the model's forced speed and acceleration at steps 1..T. ``model`` (4, 3):
    the model's ``A`` over its ``B``.

    Each returned slack is the row's band summed in order (:func:`_row_slack`), the same
    bits as a dense ``C x - b``. The jerk and jerk-rate rows' coefficients are +-1, so their
    sums are written out without reading ``C`` (a product by +-1 is exact): reading a row
    of ``C`` for each of those ``4T`` rows made this scan a third of a warm-started solve
    (3.1 us an axis, 0.5 us written out). Computing every speed and acceleration row so is ``T^2``
    products; instead the forced response comes from the model's recursion (``3T`` steps)
    and only a row whose recursive slack is within a rounding margin of ``-tol`` (the active
    bounds, whose slack is zero, and the violated ones) is summed exactly. The margin,
    ``1e-10`` of the terms' size, is four orders over the two sums' rounding (``T`` adds
    of double precision), so a row it passes over is met exactly too, and the choice and
    its slack are the dense scan's to the bit (ties go to the lower row, as there)."""
    t = x.shape[0]
    p = -1
    worst = -tol
    # +-u and +-(u_k - u_{k-1}): their coefficients are +-1, so each slack is the band's
    # sum written out (a product by +-1 is exact), without reading C
    for k in range(t):
        s = -b[k] + x[k]
        if s < worst:
            worst = s
            p = k
    for k in range(t):
        s = -b[t + k] - x[k]
        if s < worst:
            worst = s
            p = t + k
    for k in range(t):
        s = -b[2 * t + k] + x[k] if k == 0 else (-b[2 * t + k] - x[k - 1]) + x[k]
        if s < worst:
            worst = s
            p = 2 * t + k
    for k in range(t):
        s = -b[3 * t + k] - x[k] if k == 0 else (-b[3 * t + k] + x[k - 1]) - x[k]
        if s < worst:
            worst = s
            p = 3 * t + k
    if b.shape[0] == 4 * t:
        return p, worst
    x_abs = 0.0
    for i in range(t):
        x_abs = max(x_abs, abs(x[i]))
    size_v = 0.0                # the largest row's sum of |coefficients|, times |x|'s max
    size_a = 0.0
    for i in range(t):
        size_v += abs(c_mat[5 * t - 1, i])
        size_a += abs(c_mat[7 * t - 1, i])
    size_v *= x_abs
    size_a *= x_abs
    forced = np.empty((2, t))   # the forced speed and acceleration at steps 1..T
    zp = 0.0
    zv = 0.0
    za = 0.0
    for k in range(t):
        u = x[k]
        np_ = model[0, 0] * zp + model[0, 1] * zv + model[0, 2] * za + model[3, 0] * u
        nv = model[1, 0] * zp + model[1, 1] * zv + model[1, 2] * za + model[3, 1] * u
        na = model[2, 0] * zp + model[2, 1] * zv + model[2, 2] * za + model[3, 2] * u
        zp, zv, za = np_, nv, na
        forced[0, k] = zv
        forced[1, k] = za
    for block in range(4):      # +-v_k, then +-a_k, in row order
        comp = block // 2
        sign = 1.0 if block % 2 == 0 else -1.0
        size = size_v if comp == 0 else size_a
        for k in range(t):
            con = (4 + block) * t + k
            if sign * forced[comp, k] - b[con] < worst + 1e-10 * (abs(b[con]) + size):
                s = _row_slack(c_mat, band, b, x, con)
                if s < worst:
                    worst = s
                    p = con
    return p, worst


@njit(cache=True)
def project(jt: np.ndarray, c_mat: np.ndarray, band: np.ndarray, p: int,
            d: np.ndarray) -> None:
    """``d = J' n_p`` for constraint row ``p``."""
    lo, hi = band[p, 0], band[p, 1]
    n_p = c_mat[p]
    n = jt.shape[0]
    for k in range(n):
        d[k] = 0.0
    for i in range(lo, hi):     # each d[k] summed over i in order, the sums side by side
        ni = n_p[i]
        for k in range(n):
            d[k] += jt[k, i] * ni


@njit(cache=True)
def _on_active_set(jt: np.ndarray, r_mat: np.ndarray, g: np.ndarray, b: np.ndarray,
                   active: np.ndarray, q: int, x: np.ndarray, mult: np.ndarray) -> None:
    """The minimum with the rows ``active[:q]`` (factored in ``jt``, ``r_mat``) held as
    equalities, into ``x``, and their multipliers into ``mult[:q]``. With ``J' N = [R; 0]``
    (N: the active rows as columns) and ``J' H = J^-1``: ``w = R^-T b_A``,
    ``x = J [w; -(J' g)_2]`` and the multipliers ``R^-1 (w + (J' g)_1)``."""
    n = g.shape[0]
    e = np.zeros(n)
    # e = J' g, each e[k] summed over i in order; the sums side by side (i outer), so
    # they do not wait on one another
    for i in range(n):
        gi = g[i]
        for k in range(n):
            e[k] += jt[k, i] * gi
    w = np.zeros(q)             # forward substitution by columns: each w[k]'s terms in order
    for k in range(q):
        w[k] = b[active[k]]
    for i in range(q):
        w[i] /= r_mat[i, i]
        wi = w[i]
        row = r_mat[i]
        for k in range(i + 1, q):
            w[k] -= row[k] * wi
    for i in range(n):
        x[i] = 0.0
    for k in range(n):
        row = jt[k]
        coef = w[k] if k < q else -e[k]
        for i in range(n):
            x[i] += row[i] * coef
    for k in range(q - 1, -1, -1):
        acc = w[k] + e[k]
        for i in range(k + 1, q):
            acc -= r_mat[k, i] * mult[i]
        mult[k] = acc / r_mat[k, k]


@njit(cache=True)
def solve_qp(jt_init: np.ndarray, g: np.ndarray, c_mat: np.ndarray, band: np.ndarray,
             model: np.ndarray, b: np.ndarray, x: np.ndarray, tol: float, max_iter: int,
             active: np.ndarray, n_guess: int, jt: np.ndarray,
             r_mat: np.ndarray) -> tuple[int, int, int]:
    """Minimise ``1/2 x' H x + g' x`` subject to ``C x >= b`` (``c_mat``: one row a
    constraint, nonzero only in columns ``band[row, 0] <= i < band[row, 1]``, the
    generator's bounds in :func:`most_violated`'s layout; ``model`` its ``A`` over ``B``) for
    ``H``'s
    transposed inverse factor ``jt_init`` (``L^-1``, :func:`inverse_factor`'s transpose; not
    changed). ``active[:n_guess]``: rows guessed to be the optimal active set, tried first,
    with their factorisation in the work arrays ``jt`` (n, n) and ``r_mat`` (n, n) (as a
    solve leaves them: pass the last solve's active count to try its active set again);
    whatever the guess, the answer is the optimum (the guess only sets where the method
    starts). Writes the solution into ``x``, its active rows into ``active`` and their
    factorisation into ``jt`` and ``r_mat``; returns ``(status, iterations, active count)``
    (iteration 0: the guess held). A constraint counts as met at ``C_i x - b_i >= -tol``
    (``tol`` absolute)."""
    n = g.shape[0]
    d = np.zeros(n)
    mult = np.zeros(n)
    z = np.zeros(n)
    r = np.zeros(n)
    q = n_guess
    if q > 0:
        # warm start: the guess's equality-constrained minimum, less the rows whose
        # multipliers come out negative (most negative first), is a state of the method: the
        # minimum over a set of rows held active with non-negative multipliers
        while True:
            _on_active_set(jt, r_mat, g, b, active, q, x, mult)
            scale = 1.0
            for k in range(q):
                scale = max(scale, abs(mult[k]))
            l = -1
            lowest = -1e-12 * scale
            for k in range(q):
                if mult[k] < lowest:
                    lowest = mult[k]
                    l = k
            if l < 0:
                break
            _drop(jt, r_mat, active, mult, q, l)
            q -= 1
        for k in range(q):
            mult[k] = max(mult[k], 0.0)
    else:
        jt[:, :] = jt_init
        r_mat[:, :] = 0.0
        _on_active_set(jt, r_mat, g, b, active, 0, x, mult)   # the unconstrained minimum
    it = 0
    while True:
        # step 1: the most violated constraint
        p, slack = most_violated(c_mat, band, model, b, x, tol)
        if p < 0:
            return SOLVED, it, q
        mult_p = 0.0
        lo_p, hi_p = band[p, 0], band[p, 1]
        n_p = c_mat[p]
        while True:
            it += 1
            if it > max_iter:
                return MAX_ITER, it, q
            # step 2: directions. d = J' n_p; primal z = J2 d2; dual r = R^-1 d1
            project(jt, c_mat, band, p, d)
            for i in range(n):
                z[i] = 0.0
            zz = 0.0
            for k in range(q, n):
                row = jt[k]
                dk = d[k]
                zz += dk * dk
                for i in range(n):
                    z[i] += row[i] * dk
            zn = 0.0
            for i in range(lo_p, hi_p):
                zn += z[i] * n_p[i]
            for k in range(q - 1, -1, -1):
                acc = d[k]
                for i in range(k + 1, q):
                    acc -= r_mat[k, i] * r[i]
                r[k] = acc / r_mat[k, k]
            # partial step: the largest dual step keeping the multipliers non-negative
            t1 = math.inf
            l = -1
            for k in range(q):
                if r[k] > 0.0:
                    ratio = mult[k] / r[k]
                    if ratio < t1:
                        t1 = ratio
                        l = k
            # full step: the primal step that makes constraint p hold with equality
            t2 = math.inf
            if zz > 1e-14 and zn > 0.0:
                t2 = -slack / zn
            t = min(t1, t2)
            if t == math.inf:
                return INFEASIBLE, it, q
            for k in range(q):
                mult[k] -= t * r[k]
            mult_p += t
            if t2 == math.inf:
                # dual step only: drop the blocking constraint and try again
                _drop(jt, r_mat, active, mult, q, l)
                q -= 1
                continue
            for i in range(n):
                x[i] += t * z[i]
            if t == t2:
                # full step: p joins the active set
                if not _add(jt, r_mat, d, q):
                    return DEGENERATE, it, q
                active[q] = p
                mult[q] = mult_p
                q += 1
                break
            # partial step: drop the blocking constraint, p is still violated
            _drop(jt, r_mat, active, mult, q, l)
            q -= 1
            acc = -b[p]
            for i in range(lo_p, hi_p):
                acc += n_p[i] * x[i]
            slack = acc
            if slack >= -tol:
                break


@njit(cache=True)
def solve_axes(j_all, mt, k_mat, phi, c_mat, band, model, x0, ref, u_prev, u_max, s, v_max,
               a_max, tol, max_iter, plan, guess, n_guess, jt_work, r_work, jerk_term):
    """The MPC generator's three condensed axis problems (:class:`.condensed.CondensedQP`
    holds the arrays and documents them): form each axis's ``g`` and ``b``, solve from its
    last active set, write the plan. An axis whose bounds cannot all hold (the model's own
    state can leave the bounds' recursively feasible set: a jerk of 9 m/s^3 at 9 m/s^2 cannot
    be ramped down at 0.1 a step before the acceleration passes 12) is solved again with its
    jerk and jerk-rate bounds only, which always admit a plan, and the status says
    :data:`RELAXED`; the generator's model clips its speed and acceleration to the bounds
    anyway. In this module with :func:`solve_qp` because Numba's cache of a kernel is not
    invalidated when a kernel it calls from another file changes. ``jerk_term`` (3,): each
    axis's ``2 p_i j_i`` for an input cost on the jerk's departure from ``j_i``
    (:attr:`.mpc.MPCConfig.jerk_reference`), taken from every entry of ``g``; zeros leave
    ``g`` as it was, bit for bit."""
    t = plan.shape[0]
    rows = c_mat.shape[0]
    g = np.zeros(t)
    b = np.zeros(rows)
    x = np.zeros(t)
    iterations = 0
    active = 0
    relaxed = False
    for axis in range(3):
        xa = x0[axis]
        um, sa = u_max[axis], s[axis]
        # g = K x0 - sum_s M_s r_s, each g[kk] summed in the written order (the start
        # state's terms, then each component's over the horizon); the sums side by side
        for kk in range(t):
            acc = 0.0
            for c in range(3):
                acc += k_mat[kk, c] * xa[c]
            g[kk] = acc
        for comp in range(3):
            for jj in range(t):
                rj = ref[jj, axis, comp]
                mcol = mt[comp, jj]
                for kk in range(t):
                    g[kk] -= mcol[kk] * rj
        if jerk_term[axis] != 0.0:
            for kk in range(t):
                g[kk] -= jerk_term[axis]
        for kk in range(t):
            # the bounds' right-hand sides; the speed and acceleration ones less the
            # start state's free response
            fv = 0.0
            fa = 0.0
            for c in range(3):
                fv += phi[1, kk, c] * xa[c]
                fa += phi[2, kk, c] * xa[c]
            b[kk] = -um
            b[t + kk] = -um
            b[2 * t + kk] = -sa
            b[3 * t + kk] = -sa
            b[4 * t + kk] = -v_max - fv
            b[5 * t + kk] = -v_max + fv
            b[6 * t + kk] = -a_max - fa
            b[7 * t + kk] = -a_max + fa
        b[2 * t] += u_prev[axis]
        b[3 * t] -= u_prev[axis]
        # first from the last solve's active set, as it was (its factorisation is kept)
        status, it, q = solve_qp(j_all[axis], g, c_mat, band, model, b, x, tol, max_iter,
                                 guess[axis], n_guess[axis], jt_work[axis], r_work[axis])
        if status == INFEASIBLE:
            inputs = 4 * t                  # the jerk and jerk-rate rows come first
            status, it2, q = solve_qp(j_all[axis], g, c_mat[:inputs], band[:inputs],
                                      model, b[:inputs], x, tol, max_iter,
                                      guess[axis], 0,
                                      jt_work[axis], r_work[axis])
            it += it2
            if status == SOLVED:
                relaxed = True
        iterations += it
        active += q
        if status != SOLVED:
            n_guess[axis] = 0
            return status, iterations, active
        n_guess[axis] = q
        for kk in range(t):
            plan[kk, axis] = x[kk]
    return (RELAXED if relaxed else SOLVED), iterations, active


@njit(cache=True)
def _relative_kernel(x0: np.ndarray, ref_p: np.ndarray, ref_v: np.ndarray, ref_a: np.ndarray,
                     start: np.ndarray, origin: np.ndarray, ref: np.ndarray) -> None:
    """The problem relative to the start's position: ``start`` (3 axes, [p, v, a]) is
    ``x0`` with zero positions, ``origin`` its positions, ``ref`` (T, 3 axes, 3) the
    reference with ``ref_p - origin``."""
    for i in range(3):
        origin[i] = x0[i, 0]
        start[i, 0] = 0.0
        start[i, 1] = x0[i, 1]
        start[i, 2] = x0[i, 2]
    for k in range(ref.shape[0]):
        for i in range(3):
            ref[k, i, 0] = ref_p[k, i] - origin[i]
            ref[k, i, 1] = ref_v[k, i]
            ref[k, i, 2] = ref_a[k, i]


@njit(cache=True)
def _advance_kernel(x: np.ndarray, u_prev: np.ndarray, u: np.ndarray, s: np.ndarray,
                    u_max: np.ndarray, v_max: float, a_max: float, a_mat: np.ndarray,
                    b_vec: np.ndarray, x_next: np.ndarray, u_next: np.ndarray) -> None:
    """The model's step under input ``u``: ``u`` clipped to the jerk-change bound around
    ``u_prev`` and to ``u_max`` (into ``u_next``), then ``x A^T + u b^T`` (products summed
    left to right, as NumPy's does) with the speed and acceleration clipped (``x_next``)."""
    for i in range(3):
        ui = min(max(u[i], u_prev[i] - s[i]), u_prev[i] + s[i])
        u_next[i] = min(max(ui, -u_max[i]), u_max[i])
        for k in range(3):
            x_next[i, k] = (x[i, 0] * a_mat[k, 0] + x[i, 1] * a_mat[k, 1]
                            + x[i, 2] * a_mat[k, 2]) + u_next[i] * b_vec[k]
        x_next[i, 1] = min(max(x_next[i, 1], -v_max), v_max)
        x_next[i, 2] = min(max(x_next[i, 2], -a_max), a_max)


@njit(cache=True)
def generator_step(j_all, mt, k_mat, phi, c_mat, band, model, state, ref_p, ref_v, ref_a,
                   u_prev, u_max, s, v_max, a_max, tol, max_iter, plan, guess, n_guess,
                   jt_work, r_work, jerk_term, x_next, u_next):
    """One step of the generator in a single call, what :meth:`.mpc.MPCGenerator.step` does
    with the active-set solver: the problem relative to the model ``state``'s position
    (:func:`_relative_kernel`), the three axes solved (:func:`solve_axes`, the plan into
    ``plan``) and, when that solved, the model advanced by the plan's first input
    (:func:`_advance_kernel`, into ``x_next`` and ``u_next``). Returns :func:`solve_axes`'s
    ``(status, iterations, active count)``; on a failed solve nothing is advanced."""
    t = plan.shape[0]
    start = np.empty((3, 3))
    origin = np.empty(3)
    ref = np.empty((t, 3, 3))
    _relative_kernel(state, ref_p, ref_v, ref_a, start, origin, ref)
    status, iterations, active = solve_axes(j_all, mt, k_mat, phi, c_mat, band, model, start,
                                            ref, u_prev, u_max, s, v_max, a_max, tol,
                                            max_iter, plan, guess, n_guess, jt_work, r_work,
                                            jerk_term)
    if status == SOLVED or status == RELAXED:
        _advance_kernel(state, u_prev, plan[0], s, u_max, v_max, a_max, model[:3], model[3],
                        x_next, u_next)
    return status, iterations, active
