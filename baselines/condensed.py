"""The MPC generator's QP condensed per axis and solved exactly (:mod:`.qp`).

With the states eliminated through the model, axis ``i``'s states at steps 1..T are
``X_s = Phi_s x0 + Gamma_s u`` for each component ``s`` (position, velocity, acceleration),
so its cost ``sum_s (X_s - r_s)' W_s (X_s - r_s) + p_i (u - j_i)'(u - j_i)`` (``j_i``: the
reference's jerk, zero in the paper's cost) is ``1/2 u' H u + g' u`` (up to a constant) with::

    H = 2 (sum_s Gamma_s' W_s Gamma_s + p_i I),   g = sum_s M_s (Phi_s x0 - r_s) - 2 p_i j_i,
    M_s = 2 Gamma_s' W_s

and its bounds are ``C u >= b``: the jerk bound, the jerk-rate bound from the input applied
last, and the speed and acceleration bounds at steps 1..T. ``H`` and ``C`` are fixed for a set
of weights; each solve only forms ``b`` and, by the model's Riccati recursion (:mod:`.qp`),
the unconstrained minimum ``-H^-1 g`` without forming ``g``.
"""

from __future__ import annotations

import numpy as np

from .qp import STATUS, generator_step, inverse_factor, lq_gains, solve_axes


def responses(a_mat: np.ndarray, b_vec: np.ndarray, horizon: int) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """``Phi`` (3 components, T, 3) and ``Gamma`` (3 components, T, T) of the triple
    integrator: component ``s`` at step ``k + 1`` is ``Phi[s, k] @ x0 + Gamma[s, k] @ u``."""
    t = horizon
    phi = np.zeros((3, t, 3))
    gam = np.zeros((3, t, t))
    power = np.eye(3)
    impulse = [b_vec.copy()]            # A^j B
    for _ in range(1, t):
        impulse.append(a_mat @ impulse[-1])
    for k in range(t):
        power = a_mat @ power           # A^(k+1)
        phi[:, k, :] = power
        for j in range(k + 1):
            gam[:, k, j] = impulse[k - j]
    return phi, gam


def constraint_matrix(gam: np.ndarray) -> np.ndarray:
    """``C`` (8T, T): rows ``+-u``, ``+-(u_k - u_{k-1})`` (``u_{-1}`` in ``b``), ``+-v_k``,
    ``+-a_k``, in that order."""
    t = gam.shape[1]
    eye = np.eye(t)
    diff = eye - np.eye(t, k=-1)
    return np.ascontiguousarray(np.vstack([eye, -eye, diff, -diff, gam[1], -gam[1],
                                           gam[2], -gam[2]]))


class CondensedQP:
    """The three axes' condensed problems for one model and set of bounds; weights may
    change (:meth:`set_weights`), which refactors ``H``."""

    def __init__(self, a_mat: np.ndarray, b_vec: np.ndarray, horizon: int,
                 p: tuple[float, float, float], u_max: tuple[float, float, float],
                 s: tuple[float, float, float], v_max: float, a_max: float, tol: float,
                 max_iter: int) -> None:
        self.t = horizon
        self.phi, self.gam = responses(a_mat, b_vec, horizon)
        self.c_mat = constraint_matrix(self.gam)
        self.model = np.ascontiguousarray(np.vstack([a_mat, b_vec]))   # A over B
        nonzero = self.c_mat != 0.0
        self.band = np.array([[np.argmax(r), len(r) - np.argmax(r[::-1])] for r in nonzero],
                             dtype=np.int64)
        self.p = np.asarray(p, dtype=float)
        self.two_p = 2.0 * self.p
        """``2 p``: the product NumPy's ``2 p j`` makes of the jerk term."""
        self._no_jerk = np.zeros(3)
        self.u_max = np.asarray(u_max, dtype=float)
        self.s = np.asarray(s, dtype=float)
        self.v_max, self.a_max = float(v_max), float(a_max)
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.last = np.array([-1, 0, 0], dtype=np.int64)
        """The last solve's status code (-1: none yet), iterations and active bounds (the
        compiled pipeline books into it too)."""
        self._weights: tuple | None = None

    def reset(self, q: tuple[float, ...], q_final: tuple[float, ...]) -> None:
        """A new episode with these weights; the active-set guess is forgotten, so an
        episode never depends on the ones before it."""
        self.set_weights(q, q_final)
        self._forget()

    def _forget(self) -> None:
        """No active-set guess (and so no factorisation of one) for the next solve."""
        t = self.t
        self.guess = np.zeros((3, t), dtype=np.int64)
        self.n_guess = np.full(3, -1, dtype=np.int64)
        """Each axis's guessed active count; -1: no factorisation in the work arrays (with 0,
        ``jt_work`` holds one with none active: any rotation of ``H``'s inverse factor)."""
        self.jt_work = np.zeros((3, t, t))
        self.r_work = np.zeros((3, t, t))

    def set_weights(self, q: tuple[float, ...], q_final: tuple[float, ...]) -> None:
        if (tuple(q), tuple(q_final)) == self._weights:
            return
        self._weights = (tuple(q), tuple(q_final))
        self._forget()                  # a guess's factorisation is of the old weights
        t = self.t
        w = np.tile(np.asarray(q, dtype=float), (t, 1))   # (T, 3 components)
        w[-1] = q_final
        self.wts = np.ascontiguousarray(w)
        """The state weights ``W`` a step and component (T, 3), which the kernels' Riccati
        recursion reads."""
        m = [2.0 * self.gam[s].T * w[:, s] for s in range(3)]      # M_s = 2 Gamma_s' W_s
        h_core = sum(m[s] @ self.gam[s] for s in range(3))
        self.j = np.ascontiguousarray(np.stack(
            [inverse_factor(h_core + 2.0 * self.p[i] * np.eye(t)) for i in range(3)]))
        self.lq = np.empty((3, t, 7))
        """Each axis's Riccati gains (3, T, 7) for its unconstrained minimum
        (:func:`.qp.lq_gains`)."""
        for i in range(3):
            lq_gains(self.model, self.wts, float(self.p[i]), self.lq[i])

    def solve(self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray,
              origin: np.ndarray | None = None,
              jerk: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """Start ``x0`` (3 axes, [p, v, a]), reference ``ref`` (T, 3 axes, 3 components), last input
        ``u_prev`` (3,); ``origin`` is unused; ``jerk`` (3,): the reference's jerk that the input
        cost weighs the plan's against (None: zero, the paper's cost). Each axis first tries the
        last solve's active set (with its factorisation kept), then works on from there if that is
        not optimal: in a receding horizon the active bounds keep their place in the horizon (a jerk
        ramp at its rate bound from step 1 to 38, solve after solve), and a guess that holds costs a
        few matrix-vector products. Returns ``(status, plan (T, 3))``; ``status`` is
        :data:`.qp.SOLVED`, :data:`.qp.RELAXED` (an axis solved without its speed and acceleration
        bounds, which could not all hold) or the first failing axis's code."""
        plan = np.zeros((self.t, 3))
        out = solve_axes(self.j, self.wts, self.lq, self.phi, self.c_mat, self.band, self.model,
                          np.ascontiguousarray(x0),
                          np.ascontiguousarray(ref), np.ascontiguousarray(u_prev), self.u_max,
                          self.s, self.v_max, self.a_max, self.tol, self.max_iter, plan,
                          self.guess, self.n_guess, self.jt_work, self.r_work,
                          self._jerk_term(jerk))
        return self.record(out), plan

    def step(self, state: np.ndarray, ref_p: np.ndarray, ref_v: np.ndarray, ref_a: np.ndarray,
             u_prev: np.ndarray, jerk: np.ndarray | None, u_max: np.ndarray,
             x_next: np.ndarray, u_next: np.ndarray) -> tuple[int, np.ndarray]:
        """The generator's whole step from its model ``state`` (3 axes, [p, v, a]) towards
        the reference (each (T, 3), absolute positions): :meth:`solve` on the problem
        relative to the state's position, then, if it solved, the model advanced by the
        plan's first input into ``x_next`` (3, 3) and ``u_next`` (3,) (the jerk clipped to
        ``u_max`` and the jerk-rate bound around ``u_prev``), in one compiled call
        (:func:`.qp.generator_step`). Returns ``(status, plan (T, 3))``."""
        plan = np.zeros((self.t, 3))
        out = generator_step(self.j, self.wts, self.lq, self.phi, self.c_mat, self.band,
                             self.model, state, ref_p, ref_v, ref_a, u_prev, u_max,
                             self.s, self.v_max, self.a_max, self.tol, self.max_iter, plan,
                             self.guess, self.n_guess, self.jt_work, self.r_work,
                             self._jerk_term(jerk), x_next, u_next)
        return self.record(out), plan

    def _jerk_term(self, jerk: np.ndarray | None) -> np.ndarray:
        """Each axis's ``2 p_i j_i`` for the kernels (zeros without a reference jerk)."""
        return self._no_jerk if jerk is None else self.two_p * jerk

    def record(self, out: tuple[int, int, int]) -> int:
        """Keep a solve's ``(status, iterations, active count)``; its status code."""
        self.last[:] = out
        return out[0]

    @property
    def status(self) -> str:
        """The last solve's status (``unsolved`` before one)."""
        code = int(self.last[0])
        return "unsolved" if code < 0 else STATUS[code]

    @property
    def iterations(self) -> int:
        """The last solve's iterations."""
        return int(self.last[1])

    @property
    def active(self) -> int:
        """The last solve's active bounds, over the three axes."""
        return int(self.last[2])
