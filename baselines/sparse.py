"""The MPC generator's QP as one sparse problem over all three axes, solved with OSQP (the
paper's solver; the ``paper`` preset's, and ``MPCConfig(solver="osqp")``).

The decision vector is ``z = [x_0..x_T (all axes), u_0..u_{T-1} (all axes)]`` with the
dynamics as equality rows. The matrices are built once (a fresh OSQP workspace on them per
episode); each step only the vectors change (start state, reference, previous input) and
OSQP is warm-started from the last solution, shifted one step on.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from .qp import MAX_ITER, SOLVED


class SparseQP:
    """The three axes' problem for OSQP; the same interface as
    :class:`.condensed.CondensedQP`."""

    def __init__(self, a_mat: np.ndarray, b_vec: np.ndarray, horizon: int,
                 p: tuple[float, float, float], u_max: tuple[float, float, float],
                 s: tuple[float, float, float], v_max: float, a_max: float, eps: float,
                 max_iter: int, extra: dict) -> None:
        self.t = t = horizon
        self.a_mat, self.b_vec = a_mat, b_vec
        self.p, self.s = p, np.asarray(s, dtype=float)
        self.nx = 3 * 3 * (t + 1)   # 3 axes x 3 states x (T+1)
        self.nu = 3 * t
        self.settings = dict(verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter,
                             polishing=False, warm_starting=True, scaling=0)
        # scaling=0: OSQP's Ruiz equilibration doubles the ADMM iterations on this problem
        # (50 -> 25 median on a circling recovery, 0.63 -> 0.37 ms a solve; measured)
        # OSQP tests its residuals every 25 iterations (its default), so a warm-started solve
        # that meets the tolerance after ~10 runs on to 25 and is more accurate than asked;
        # checking every 5 (0.42 -> 0.26 ms a solve) lost 2 of 50 circling recoveries that
        # the 25-iteration solves land (seeds 2013, 2014), and restoring the accuracy with a
        # tighter tolerance costs more iterations than it saves: the default stays (measured)
        self.settings.update(extra)
        self.iterations, self.status = 0, "unsolved"
        self._ref_idx = np.array([[[self.xi(i, k, s) for s in range(3)] for i in range(3)]
                                  for k in range(1, t + 1)])
        self._build(u_max, v_max, a_max)
        self._solver = None

    def xi(self, axis: int, k: int, comp: int) -> int:
        """Index of state component ``comp`` of ``axis`` at step ``k`` in ``z``."""
        return (k * 3 + axis) * 3 + comp

    def ui(self, axis: int, k: int) -> int:
        """Index of ``axis``'s input at step ``k`` in ``z``."""
        return self.nx + k * 3 + axis

    def _diagonal(self, q: tuple[float, ...], q_final: tuple[float, ...]) -> np.ndarray:
        t = self.t
        diag = np.zeros(self.nx + self.nu)
        for k in range(1, t + 1):
            w = q_final if k == t else q
            for i in range(3):
                for s in range(3):
                    diag[self.xi(i, k, s)] = w[s]
        for k in range(t):
            for i in range(3):
                diag[self.ui(i, k)] = self.p[i]
        return diag

    def _build(self, u_max, v_max: float, a_max: float) -> None:
        t, s_max = self.t, self.s
        rows, cols, vals, lo, hi = [], [], [], [], []

        def row(entries, low, high):
            r = len(lo)
            for col, val in entries:
                rows.append(r)
                cols.append(col)
                vals.append(val)
            lo.append(low)
            hi.append(high)

        for i in range(3):                       # x_0 = x_init (rows 0..8)
            for s in range(3):
                row([(self.xi(i, 0, s), 1.0)], 0.0, 0.0)
        for k in range(t):                       # x_{k+1} - A x_k - B u_k = 0
            for i in range(3):
                for s in range(3):
                    row([(self.xi(i, k + 1, s), 1.0)]
                        + [(self.xi(i, k, s2), -self.a_mat[s, s2]) for s2 in range(3)
                           if self.a_mat[s, s2] != 0.0]
                        + [(self.ui(i, k), -self.b_vec[s])], 0.0, 0.0)
        for k in range(t):                       # input bounds
            for i in range(3):
                row([(self.ui(i, k), 1.0)], -u_max[i], u_max[i])
        self.rate0 = slice(len(lo), len(lo) + 3)  # u_0 - u_prev: u_prev enters the bounds
        for i in range(3):
            row([(self.ui(i, 0), 1.0)], -s_max[i], s_max[i])
        for k in range(1, t):
            for i in range(3):
                row([(self.ui(i, k), 1.0), (self.ui(i, k - 1), -1.0)], -s_max[i], s_max[i])
        for k in range(1, t + 1):                # speed and acceleration bounds
            for i in range(3):
                for s, bound in ((1, v_max), (2, a_max)):
                    row([(self.xi(i, k, s), 1.0)], -bound, bound)
        n = self.nx + self.nu
        self._a_csc = sp.csc_matrix((vals, (rows, cols)), shape=(len(lo), n))
        self._l0, self._u0 = np.array(lo), np.array(hi)

    def set_weights(self, q: tuple[float, ...], q_final: tuple[float, ...]) -> None:
        diag = self._diagonal(q, q_final)
        self._ref_w = -2.0 * diag[self._ref_idx]
        self._p_diag = diag
        if self._solver is not None:
            self._solver.update(Px=2.0 * diag[np.flatnonzero(diag)])

    def reset(self, q: tuple[float, ...], q_final: tuple[float, ...]) -> None:
        """A fresh OSQP workspace with these weights: OSQP adapts its step size (rho) as it
        solves, so reusing a workspace across episodes would make an episode depend on the
        ones before it."""
        self._solver = None
        self.set_weights(q, q_final)
        self._l, self._u = self._l0.copy(), self._u0.copy()
        self._q = np.zeros(self.nx + self.nu)
        self._solver = osqp.OSQP()
        self._solver.setup(sp.diags(2.0 * self._p_diag).tocsc(), self._q, self._a_csc,
                           self._l, self._u, **self.settings)
        self._last_z = None
        self._last_origin = np.zeros(3)

    def solve(self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray,
              origin: np.ndarray, jerk: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """As :meth:`.condensed.CondensedQP.solve`; ``origin`` (the start position the
        problem is relative to) shifts the warm start."""
        t = self.t
        q = self._q
        q[self._ref_idx] = self._ref_w * ref
        q[self.nx:] = 0.0 if jerk is None else np.tile(-2.0 * np.asarray(self.p) * jerk, t)
        self._l[:9] = x0.reshape(-1)
        self._u[:9] = x0.reshape(-1)
        self._l[self.rate0] = u_prev - self.s
        self._u[self.rate0] = u_prev + self.s
        self._solver.update(q=q, l=self._l, u=self._u)
        if self._last_z is not None:
            self._solver.warm_start(x=self._shifted(self._last_z, origin - self._last_origin))
        res = self._solver.solve(raise_error=False)
        self.status, self.iterations = res.info.status, res.info.iter
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            self._last_z = None
            return MAX_ITER, np.zeros((t, 3))
        self._last_z, self._last_origin = res.x.copy(), origin
        return SOLVED, res.x[self.nx:].reshape(t, 3)

    def _shifted(self, z: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """Last solution moved one step on (the usual MPC warm start), positions re-expressed
        from the new origin; the last state and input are held."""
        t = self.t
        xs = z[:self.nx].reshape(t + 1, 3, 3).copy()
        us = z[self.nx:].reshape(t, 3).copy()
        xs[:-1], xs[-1] = xs[1:], xs[-1] @ self.a_mat.T + np.outer(us[-1], self.b_vec)
        us[:-1] = us[1:]
        xs[:, :, 0] -= shift
        return np.concatenate([xs.reshape(-1), us.reshape(-1)])
