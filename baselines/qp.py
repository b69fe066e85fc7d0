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
multipliers are known. OSQP's ADMM on the sparse problem needs tens of iterations for its
1e-3 tolerance. ``H``'s inverse factor ``J = L^-T`` (``H = L L'``) is computed once per set
of weights (:func:`inverse_factor`), and so are the Riccati gains (:func:`lq_gains`).

What a step costs is kept to the problem's structure:

- the unconstrained minimum ``-H^-1 g`` comes from the model's Riccati recursion
  (:func:`unconstrained`), ``O(T)`` on a few kilobytes, the three axes side by side; ``g``
  itself is never formed;
- the minimum on a guessed active set is ``xu + J_1 R^-T (b_A - N' xu)`` (range space:
  :func:`_on_active_set`), the active rows' short bands and two ``q x q`` triangular
  solves rather than two products with the whole factor;
- the search for the most violated bound writes out the +-1 rows and screens the speed
  and acceleration rows by the model's recursion (:func:`most_violated`);
- an axis with no bound active keeps its (rotated) factor from solve to solve instead of
  copying the initial one back.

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
        h = math.sqrt(cc * cc + ss * ss)    # hypot, a C library call, costs twice
        if not 1e-150 < h < 1e150:          # where the squares could under- or overflow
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
        h = math.sqrt(cc * cc + ss * ss)    # hypot, a C library call, costs twice
        if not 1e-150 < h < 1e150:          # where the squares could under- or overflow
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


@njit(cache=True, inline="always")
def _row_slack(c_mat: np.ndarray, band: np.ndarray, b: np.ndarray, x: np.ndarray,
               con: int) -> float:
    """``C_con x - b_con``, summed over the row's band in order from ``-b_con``. Inlined
    where it is called: a kernel call a row cost three times its sums (595 ns against 209
    for 36 rows)."""
    acc = -b[con]
    n_p = c_mat[con]
    for i in range(band[con, 0], band[con, 1]):
        acc += n_p[i] * x[i]
    return acc


@njit(cache=True)
def most_violated(c_mat: np.ndarray, band: np.ndarray, model: np.ndarray, b: np.ndarray,
                  x: np.ndarray, tol: float, forced: np.ndarray) -> tuple[int, float]:
    """The row with the largest violation of ``C x >= b`` beyond ``tol`` and its slack
    (``-1`` if none), for :func:`.condensed.constraint_matrix`'s ``C``: ``4T`` rows of
    ``+-u`` and ``+-(u_k - u_{k-1})``, then (when ``b`` has ``8T`` rows) ``+-v_k`` and
    ``+-a_k``, the model's forced speed and acceleration at steps 1..T. ``model`` (4, 3):
    the model's ``A`` over its ``B``; ``forced`` (2, T): scratch for that response.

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
    # sum written out (a product by +-1 is exact), without reading C; the four blocks
    # scanned side by side (four running minima that do not wait on one another), then
    # taken in row order, the first of equal slacks kept, as one scan in row order would
    w0 = w1 = w2 = w3 = -tol
    p0 = p1 = p2 = p3 = -1
    s = -b[0] + x[0]
    if s < w0:
        w0, p0 = s, 0
    s = -b[t] - x[0]
    if s < w1:
        w1, p1 = s, t
    s = -b[2 * t] + x[0]
    if s < w2:
        w2, p2 = s, 2 * t
    s = -b[3 * t] - x[0]
    if s < w3:
        w3, p3 = s, 3 * t
    for k in range(1, t):
        xk, xp = x[k], x[k - 1]
        s = -b[k] + xk
        if s < w0:
            w0, p0 = s, k
        s = -b[t + k] - xk
        if s < w1:
            w1, p1 = s, t + k
        s = (-b[2 * t + k] - xp) + xk
        if s < w2:
            w2, p2 = s, 2 * t + k
        s = (-b[3 * t + k] + xp) - xk
        if s < w3:
            w3, p3 = s, 3 * t + k
    p, worst = p0, w0
    if w1 < worst:
        p, worst = p1, w1
    if w2 < worst:
        p, worst = p2, w2
    if w3 < worst:
        p, worst = p3, w3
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
def _on_active_set(r_mat: np.ndarray, xu: np.ndarray, c_mat: np.ndarray, band: np.ndarray,
                   b: np.ndarray, active: np.ndarray, q: int, mult: np.ndarray, c: np.ndarray,
                   inv: np.ndarray) -> None:
    """The multipliers (into ``mult[:q]``) of the minimum with the rows ``active[:q]``
    (factored in ``r_mat`` and the work factor ``jt``) held as equalities, from the
    unconstrained minimum ``xu = -H^-1 g``, and into ``c`` what :func:`_point` makes that
    minimum of. With ``J' N = [R; 0]`` (N: the active rows as columns), ``J``'s first ``q``
    columns are ``J_1 = H^-1 N R^-1``, so ``c = R^-T (b_A - N' xu)`` gives the minimum
    ``xu + J_1 c`` and the multipliers ``R^-1 c``: the active rows' short bands and two
    ``q x q`` triangular solves, not the products with the whole factor that ``J [R^-T b_A;
    -(J' g)_2]`` takes (``inv``: scratch for ``R``'s diagonal's reciprocals)."""
    n = xu.shape[0]
    for k in range(q):          # b_A - N' xu; the +-1 rows' sums as :func:`most_violated`
        con = active[k]         # writes them (the same bits as :func:`_row_slack`'s, and
        if con < n:             # no row of C or its band read from memory)
            acc = -b[con] + xu[con]
        elif con < 2 * n:
            acc = -b[con] - xu[con - n]
        elif con < 3 * n:
            j = con - 2 * n
            acc = -b[con] + xu[0] if j == 0 else (-b[con] - xu[j - 1]) + xu[j]
        elif con < 4 * n:
            j = con - 3 * n
            acc = -b[con] - xu[0] if j == 0 else (-b[con] + xu[j - 1]) - xu[j]
        else:
            acc = _row_slack(c_mat, band, b, xu, con)
        c[k] = -acc
    for k in range(q):          # R's diagonal's reciprocals, so that no division waits
        inv[k] = 1.0 / r_mat[k, k]      # in the substitutions' chains
    for i in range(q):          # c = R^-T c by columns: each c[k]'s terms in order
        ci = c[i] * inv[i]
        c[i] = ci
        row = r_mat[i]
        for k in range(i + 1, q):
            c[k] -= row[k] * ci
    for k in range(q):
        mult[k] = c[k]
    for k in range(q - 1, -1, -1):
        mk = mult[k] * inv[k]
        mult[k] = mk
        for i in range(k):
            mult[i] -= r_mat[i, k] * mk


@njit(cache=True)
def _point(jt: np.ndarray, xu: np.ndarray, c: np.ndarray, q: int, x: np.ndarray) -> None:
    """The minimum on the active set, ``x = xu + J_1 c`` (:func:`_on_active_set`'s ``c``)."""
    n = xu.shape[0]
    for i in range(n):
        x[i] = xu[i]
    for k in range(q):
        row = jt[k]
        ck = c[k]
        for i in range(n):
            x[i] += row[i] * ck


@njit(cache=True)
def _back_substitute(r_mat: np.ndarray, rhs: np.ndarray, q: int, out: np.ndarray) -> None:
    """``out[:q] = R^-1 rhs[:q]`` by columns: each entry, once found, is taken from the ones
    above it side by side, so the updates do not wait on one another as a row's running sum
    would."""
    for k in range(q):
        out[k] = rhs[k]
    for k in range(q - 1, -1, -1):
        ok = out[k] / r_mat[k, k]
        out[k] = ok
        for i in range(k):
            out[i] -= r_mat[i, k] * ok


@njit(cache=True)
def lq_gains(model: np.ndarray, wts: np.ndarray, p: float, out: np.ndarray) -> None:
    """The Riccati recursion of one axis's unconstrained problem (the model ``A`` over ``B``,
    the state weights ``wts`` (T, 3), the input weight ``p``), into ``out`` (T, 7): for each
    step's input ``k``, ``1 / (p + B' P B)``, the feedback ``K = B' P A / (p + B' P B)`` and
    ``h = A' P B``, with ``P`` the cost-to-go's Hessian from step ``k + 1`` on
    (``P = W_T`` at the horizon's end, then ``W_k + A' P (A - B K)``). Each product summed
    in its written order."""
    t = wts.shape[0]
    pm = np.zeros((3, 3))
    for i in range(3):
        pm[i, i] = wts[t - 1, i]
    pb = np.empty(3)
    bpa = np.empty(3)
    closed = np.empty((3, 3))
    pc = np.empty((3, 3))
    for k in range(t - 1, -1, -1):
        for i in range(3):
            pb[i] = (pm[i, 0] * model[3, 0] + pm[i, 1] * model[3, 1]) + pm[i, 2] * model[3, 2]
        gamma = p + ((model[3, 0] * pb[0] + model[3, 1] * pb[1]) + model[3, 2] * pb[2])
        for j in range(3):      # B' P A = (P B)' A, P symmetric
            bpa[j] = (pb[0] * model[0, j] + pb[1] * model[1, j]) + pb[2] * model[2, j]
        out[k, 0] = 1.0 / gamma
        for j in range(3):
            out[k, 1 + j] = bpa[j] / gamma
            out[k, 4 + j] = bpa[j]      # A' P B
        if k == 0:
            break
        for i in range(3):      # A - B K
            for j in range(3):
                closed[i, j] = model[i, j] - model[3, i] * out[k, 1 + j]
        for i in range(3):      # P (A - B K)
            for j in range(3):
                pc[i, j] = ((pm[i, 0] * closed[0, j] + pm[i, 1] * closed[1, j])
                            + pm[i, 2] * closed[2, j])
        for i in range(3):      # W_k + A' P (A - B K)
            for j in range(3):
                acc = (model[0, i] * pc[0, j] + model[1, i] * pc[1, j]) + model[2, i] * pc[2, j]
                pm[i, j] = acc + (wts[k - 1, i] if i == j else 0.0)


@njit(cache=True)
def unconstrained(lq: np.ndarray, wts: np.ndarray, model: np.ndarray, x0: np.ndarray,
                  ref: np.ndarray, pj: np.ndarray, sv: np.ndarray, xu: np.ndarray) -> None:
    """Each axis's unconstrained minimum ``xu[axis] = -H^-1 g`` by the Riccati recursion's
    affine part (:func:`lq_gains`' gains): from the horizon's end, ``c_k = (p j + B' s_{k+1})
    / (p + B' P B)`` and ``s_k = W_k r_k + A' s_{k+1} - h_k c_k`` (``s_T = W_T r_T``); then
    forwards from the start ``x0[axis]``, ``u_k = c_k - K_k X_k`` and ``X_{k+1} = A X_k + B
    u_k``. ``O(T)`` on a few kilobytes, where ``-H^-1 g`` is ``T^2`` products over ``H^-1``;
    the three axes side by side, so that their chains of dependent products overlap.
    ``ref`` (T, 3 axes, 3 components): the reference relative to the start; ``pj`` (3,):
    ``p`` times the reference's jerk (0: the paper's cost); ``sv`` (3, 3): scratch."""
    t = xu.shape[1]
    for a in range(3):
        for c in range(3):
            sv[a, c] = wts[t - 1, c] * ref[t - 1, a, c]
    for k in range(t - 1, -1, -1):
        for a in range(3):
            s0, s1, s2 = sv[a, 0], sv[a, 1], sv[a, 2]
            lk = lq[a, k]
            ck = (pj[a] + ((model[3, 0] * s0 + model[3, 1] * s1) + model[3, 2] * s2)) * lk[0]
            xu[a, k] = ck
            if k == 0:
                continue
            n0 = (model[0, 0] * s0 + model[1, 0] * s1) + model[2, 0] * s2
            n1 = (model[0, 1] * s0 + model[1, 1] * s1) + model[2, 1] * s2
            n2 = (model[0, 2] * s0 + model[1, 2] * s1) + model[2, 2] * s2
            sv[a, 0] = (wts[k - 1, 0] * ref[k - 1, a, 0] + n0) - lk[4] * ck
            sv[a, 1] = (wts[k - 1, 1] * ref[k - 1, a, 1] + n1) - lk[5] * ck
            sv[a, 2] = (wts[k - 1, 2] * ref[k - 1, a, 2] + n2) - lk[6] * ck
    for a in range(3):
        for c in range(3):
            sv[a, c] = x0[a, c]
    for k in range(t):
        for a in range(3):
            y0, y1, y2 = sv[a, 0], sv[a, 1], sv[a, 2]
            lk = lq[a, k]
            u = xu[a, k] - ((lk[1] * y0 + lk[2] * y1) + lk[3] * y2)
            xu[a, k] = u
            sv[a, 0] = ((model[0, 0] * y0 + model[0, 1] * y1) + model[0, 2] * y2) + model[3, 0] * u
            sv[a, 1] = ((model[1, 0] * y0 + model[1, 1] * y1) + model[1, 2] * y2) + model[3, 1] * u
            sv[a, 2] = ((model[2, 0] * y0 + model[2, 1] * y1) + model[2, 2] * y2) + model[3, 2] * u


@njit(cache=True)
def solve_qp(jt_init: np.ndarray, xu: np.ndarray, c_mat: np.ndarray, band: np.ndarray,
             model: np.ndarray, b: np.ndarray, x: np.ndarray, tol: float, max_iter: int,
             active: np.ndarray, n_guess: int, jt: np.ndarray,
             r_mat: np.ndarray, work: np.ndarray) -> tuple[int, int, int]:
    """Minimise ``1/2 x' H x + g' x`` subject to ``C x >= b`` (``c_mat``: one row a
    constraint, nonzero only in columns ``band[row, 0] <= i < band[row, 1]``, the
    generator's bounds in :func:`most_violated`'s layout; ``model`` its ``A`` over ``B``),
    given its unconstrained minimum ``xu = -H^-1 g`` and ``H``'s transposed inverse factor
    ``jt_init`` (``L^-1``, :func:`inverse_factor`'s transpose; not changed).
    ``active[:n_guess]``: rows guessed to be the optimal active set, tried first, with their
    factorisation in the work arrays ``jt`` (n, n) and ``r_mat`` (n, n) (as a solve leaves
    them: pass the last solve's active count to try its active set again; 0 where it ended
    with none active, ``jt`` then any rotation of the factor; -1 to start the work arrays
    from ``jt_init``); whatever the guess, the answer is the optimum (the guess only sets
    where the method starts). Writes the solution into ``x``, its active rows into
    ``active`` and their factorisation into ``jt`` and ``r_mat``; returns ``(status,
    iterations, active count)`` (iteration 0: the guess held). A constraint counts as met
    at ``C_i x - b_i >= -tol`` (``tol`` absolute). ``work`` (6, n): scratch."""
    n = xu.shape[0]
    d, mult, z, r = work[0], work[1], work[2], work[3]
    forced = work[4:6]
    q = n_guess
    if q > 0:
        # warm start: the guess's equality-constrained minimum, less the rows whose
        # multipliers come out negative (most negative first), is a state of the method: the
        # minimum over a set of rows held active with non-negative multipliers
        while True:
            _on_active_set(r_mat, xu, c_mat, band, b, active, q, mult, z, d)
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
        _point(jt, xu, z, q, x)     # (once the multipliers hold)
        for k in range(q):
            mult[k] = max(mult[k], 0.0)
    else:
        if q < 0:               # no factorisation in the work arrays yet
            jt[:, :] = jt_init
            r_mat[:, :] = 0.0
            q = 0
        for i in range(n):                                  # the unconstrained minimum
            x[i] = xu[i]
    it = 0
    while True:
        # step 1: the most violated constraint
        p, slack = most_violated(c_mat, band, model, b, x, tol, forced)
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
            _back_substitute(r_mat, d, q, r)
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
            slack = _row_slack(c_mat, band, b, x, p)
            if slack >= -tol:
                break


@njit(cache=True)
def solve_axes(j_all, wts, lq, phi, c_mat, band, model, x0, ref, u_prev, u_max, s, v_max,
               a_max, tol, max_iter, plan, guess, n_guess, jt_work, r_work, jerk_term):
    """The MPC generator's three condensed axis problems (:class:`.condensed.CondensedQP`
    holds the arrays and documents them): find each axis's unconstrained minimum and ``b``,
    solve from its last active set, write the plan. An axis whose bounds cannot all hold (the
    model's own state can leave the bounds' recursively feasible set: a jerk of 9 m/s^3 at
    9 m/s^2 cannot be ramped down at 0.1 a step before the acceleration passes 12) is solved
    again with its jerk and jerk-rate bounds only, which always admit a plan, and the status says
    :data:`RELAXED`; the generator's model clips its speed and acceleration to the bounds
    anyway. In this module with :func:`solve_qp` because Numba's cache of a kernel is not
    invalidated when a kernel it calls from another file changes. ``jerk_term`` (3,): each
    axis's ``2 p_i j_i`` for an input cost on the jerk's departure from ``j_i``
    (:attr:`.mpc.MPCConfig.jerk_reference`), the gradient's ``-2 p_i j_i`` (zeros: the paper's
    cost)."""
    t = plan.shape[0]
    rows = c_mat.shape[0]
    # every scratch array in one allocation (each of its own cost 30-80 ns)
    block = np.empty(10 * t + rows + 12)
    xu = block[:3 * t].reshape((3, t))
    x = block[3 * t:4 * t]
    work = block[4 * t:10 * t].reshape((6, t))     # solve_qp's
    b = block[10 * t:10 * t + rows]
    pj = block[10 * t + rows:10 * t + rows + 3]
    sv = block[10 * t + rows + 3:].reshape((3, 3))
    for axis in range(3):
        pj[axis] = 0.5 * jerk_term[axis]
    # the unconstrained minima (the Riccati recursion)
    unconstrained(lq, wts, model, x0, ref, pj, sv, xu)
    iterations = 0
    active = 0
    relaxed = False
    for axis in range(3):
        xa = x0[axis]
        um, sa = u_max[axis], s[axis]
        # the bounds' right-hand sides, the speed and acceleration ones less the start
        # state's free response
        for kk in range(t):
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
        status, it, q = solve_qp(j_all[axis], xu[axis], c_mat, band, model, b, x, tol,
                                 max_iter, guess[axis], n_guess[axis], jt_work[axis],
                                 r_work[axis], work)
        if status == INFEASIBLE:
            inputs = 4 * t                  # the jerk and jerk-rate rows come first
            status, it2, q = solve_qp(j_all[axis], xu[axis], c_mat[:inputs], band[:inputs],
                                      model, b[:inputs], x, tol, max_iter,
                                      guess[axis], 0,
                                      jt_work[axis], r_work[axis], work)
            it += it2
            if status == SOLVED:
                relaxed = True
        iterations += it
        active += q
        if status != SOLVED:
            n_guess[axis] = -1      # (its work arrays made again at the next solve)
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
def generator_step(j_all, wts, lq, phi, c_mat, band, model, state, ref_p, ref_v, ref_a,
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
    status, iterations, active = solve_axes(j_all, wts, lq, phi, c_mat, band, model, start,
                                            ref, u_prev, u_max, s, v_max, a_max, tol,
                                            max_iter, plan, guess, n_guess, jt_work, r_work,
                                            jerk_term)
    if status == SOLVED or status == RELAXED:
        _advance_kernel(state, u_prev, plan[0], s, u_max, v_max, a_max, model[:3], model[3],
                        x_next, u_next)
    return status, iterations, active
