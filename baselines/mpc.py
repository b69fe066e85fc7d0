"""The linear MPC trajectory generator (paper section 3.3, Table 2), solved with OSQP.

Three decoupled axes, each a triple integrator with state ``[p, v, a]`` and jerk input,
sampled at ``dt``::

    x_{k+1} = A x_k + B u_k,  A = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]],
                              B = [dt^3/6, dt^2/2, dt]

    minimise  sum_{k=1..T} e_k' Q e_k + sum_{k=0..T-1} u_k' P u_k    (e_T weighted by Q_final)
    s.t.      |u_k| <= u_max,  |u_k - u_{k-1}| <= S (u_{-1}: the input applied last step),
              |v_k| <= v_max,  |a_k| <= a_max   (k = 1..T; the start state is given)

Reading of the paper's Q = diag(6000, 3000, 1800): the weights of the position, velocity and
acceleration errors of each axis against the reference trajectory (the paper does not say).

The sparse QP over ``z = [x_0..x_T (all axes), u_0..u_{T-1} (all axes)]`` is built once
(a fresh OSQP workspace on it per episode); each step only the vectors change (start state,
reference, previous input) and OSQP is warm-started from the last solution. A solve that does
not end ``solved`` is counted in :attr:`MPCGenerator.failures` and its output is never used:
the generator falls back to the tail of its last good plan (or, without one, to holding the
jerk), clipped to the bounds.

The generator runs its own closed-loop simulation of the model (the paper's Fig 8): the state
it hands the tracking controller is the model's next state under the first planned input, not
the measured state. It resynchronises to the measured state when the two drift further apart
than :attr:`MPCConfig.resync_distance` (the paper is silent on this; a take-off from rest or a
tag-loss climb can otherwise leave the model far from the vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MPCConfig:
    """Table 2 of the paper.

    With these weights the generator works off a 0.5 m position offset in about 5 s (it
    weighs velocity and acceleration errors heavily against the position error; measured in
    ``tests/test_mpc.py::test_table2_weights_work_off_offsets_slowly``). Lighter velocity and
    acceleration weights converge faster but drive the generator to its acceleration bound on
    a long approach, where its bounds are not recursively feasible (the jerk may change by
    only 0.1 m/s^3 a step) and the solves turn infeasible; we keep Table 2."""

    dt: float = 0.01
    horizon: int = 40
    q: tuple[float, float, float] = (6000.0, 3000.0, 1800.0)
    q_final: tuple[float, float, float] = (6000.0, 3000.0, 1800.0)
    p: tuple[float, float, float] = (5.0, 5.0, 5.0)
    """Input (jerk) weight of the x, y and z axes."""
    s: tuple[float, float, float] = (0.1, 0.1, 0.1)
    """Largest jerk change per step (m/s^3) of each axis."""
    u_max: tuple[float, float, float] = (12.0, 12.0, 5.0)
    """Jerk bound (m/s^3) of each axis."""
    a_max: float = 12.0
    v_max: float = 20.0
    resync_distance: float = 2.0
    """Model-to-vehicle position gap (m) beyond which the model restarts from the vehicle."""
    anchor_distance: float | None = None
    """Gap (m) beyond which the model's position and velocity are moved onto the vehicle's,
    its acceleration, last jerk and plan kept (:meth:`MPCGenerator.anchor`); None: never.
    The labelling mode for imitation (``baselines.reference.labeller``) sets it, so that the
    advice follows the state the child is in rather than a plan it has left."""
    eps: float = 1e-3
    """OSQP absolute and relative tolerance. With the paper's weights the problem is poorly
    conditioned (with OSQP's default scaling about 275 iterations a solve at 1e-4, 50 at 1e-3,
    measured on a circling recovery); 1e-3 changes the Table 5 errors by under 1 mm. The
    applied input is clipped to the exact bounds either way."""
    max_iter: int = 20000
    extra: dict = field(default_factory=dict)
    """Further OSQP settings."""



def model_matrices(dt: float) -> tuple[FloatArray, FloatArray]:
    a = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    b = np.array([dt**3 / 6, dt**2 / 2, dt])
    return a, b


@dataclass
class MPCOutput:
    """The generator's reference for the tracking controller (all (3,) in W)."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    jerk: FloatArray
    solved: bool


class MPCGenerator:
    """OSQP MPC over three axes with its own model state."""

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.cfg = c = config or MPCConfig()
        t = c.horizon
        self.nx = 3 * 3 * (t + 1)   # 3 axes x 3 states x (T+1)
        self.nu = 3 * t
        self.a_mat, self.b_vec = model_matrices(c.dt)
        # named slices of the stacked decision vector
        self.x_slice = slice(0, self.nx)
        self.u_slice = slice(self.nx, self.nx + self.nu)
        self._build()
        self.reset()

    # index helpers: state (axis i, step k, component s), input (axis i, step k)
    def xi(self, axis: int, k: int, comp: int) -> int:
        return (k * 3 + axis) * 3 + comp

    def ui(self, axis: int, k: int) -> int:
        return self.nx + k * 3 + axis

    def _cost_diagonal(self, q: tuple[float, ...], q_final: tuple[float, ...]) -> FloatArray:
        """The diagonal of the cost over ``z`` for state weights ``q`` (steps 1..T-1) and
        ``q_final`` (step T); the input weights are the configuration's."""
        c, t = self.cfg, self.cfg.horizon
        diag = np.zeros(self.nx + self.nu)
        for k in range(1, t + 1):
            w = q_final if k == t else q
            for i in range(3):
                for s in range(3):
                    diag[self.xi(i, k, s)] = w[s]
        for k in range(t):
            for i in range(3):
                diag[self.ui(i, k)] = c.p[i]
        return diag

    def _build(self) -> None:
        c, t = self.cfg, self.cfg.horizon
        n = self.nx + self.nu
        diag = self._cost_diagonal(c.q, c.q_final)
        self._ref_idx = np.array([[[self.xi(i, k, s) for s in range(3)] for i in range(3)]
                                  for k in range(1, t + 1)])
        self._config_weights = (tuple(c.q), tuple(c.q_final))
        self._use_weights(self._config_weights, diag)
        self._p_nonzero = np.flatnonzero(diag)
        p_mat = sp.diags(2.0 * diag).tocsc()
        rows, cols, vals = [], [], []
        lo, hi = [], []
        r = 0
        # initial state: x_0 = x_init (rows 0..8)
        self.init_rows = slice(0, 9)
        for i in range(3):
            for s in range(3):
                rows.append(r)
                cols.append(self.xi(i, 0, s))
                vals.append(1.0)
                lo.append(0.0)
                hi.append(0.0)
                r += 1
        # dynamics: x_{k+1} - A x_k - B u_k = 0
        for k in range(t):
            for i in range(3):
                for s in range(3):
                    rows.append(r)
                    cols.append(self.xi(i, k + 1, s))
                    vals.append(1.0)
                    for s2 in range(3):
                        if self.a_mat[s, s2] != 0.0:
                            rows.append(r)
                            cols.append(self.xi(i, k, s2))
                            vals.append(-self.a_mat[s, s2])
                    rows.append(r)
                    cols.append(self.ui(i, k))
                    vals.append(-self.b_vec[s])
                    lo.append(0.0)
                    hi.append(0.0)
                    r += 1
        # input bounds
        for k in range(t):
            for i in range(3):
                rows.append(r)
                cols.append(self.ui(i, k))
                vals.append(1.0)
                lo.append(-c.u_max[i])
                hi.append(c.u_max[i])
                r += 1
        # input rate: u_0 - u_prev (rows below carry u_prev in their bounds), u_k - u_{k-1}
        self.rate0_rows = slice(r, r + 3)
        for i in range(3):
            rows.append(r)
            cols.append(self.ui(i, 0))
            vals.append(1.0)
            lo.append(-c.s[i])
            hi.append(c.s[i])
            r += 1
        for k in range(1, t):
            for i in range(3):
                rows += [r, r]
                cols += [self.ui(i, k), self.ui(i, k - 1)]
                vals += [1.0, -1.0]
                lo.append(-c.s[i])
                hi.append(c.s[i])
                r += 1
        # state bounds on v and a for k = 1..T
        for k in range(1, t + 1):
            for i in range(3):
                for s, bound in ((1, c.v_max), (2, c.a_max)):
                    rows.append(r)
                    cols.append(self.xi(i, k, s))
                    vals.append(1.0)
                    lo.append(-bound)
                    hi.append(bound)
                    r += 1
        a_mat = sp.csc_matrix((vals, (rows, cols)), shape=(r, n))
        self._l = np.array(lo)
        self._u = np.array(hi)
        self._s = np.asarray(c.s)
        self._q = np.zeros(n)
        self._p_mat, self._a_csc = p_mat, a_mat
        self._l0, self._u0 = self._l.copy(), self._u.copy()

    def _new_solver(self) -> None:
        """A fresh OSQP workspace on the matrices built once: OSQP adapts its step size
        (rho) as it solves, so reusing a workspace across episodes would make an episode
        depend on the ones before it."""
        c = self.cfg
        self._l, self._u = self._l0.copy(), self._u0.copy()
        self._solver = osqp.OSQP()
        # scaling=0: OSQP's Ruiz equilibration doubles the ADMM iterations on this problem
        # (50 -> 25 median on a circling recovery, 0.63 -> 0.37 ms a solve; measured)
        # OSQP tests its residuals every 25 iterations (its default), so a warm-started solve
        # that meets the tolerance after ~10 runs on to 25 and is more accurate than asked;
        # checking every 5 (0.42 -> 0.26 ms a solve) lost 2 of 50 circling recoveries that
        # the 25-iteration solves land (seeds 2013, 2014), and restoring the accuracy with a
        # tighter tolerance costs more iterations than it saves: the default stays (measured)
        settings = dict(verbose=False, eps_abs=c.eps, eps_rel=c.eps, max_iter=c.max_iter,
                        polishing=False, warm_starting=True, scaling=0)
        settings.update(c.extra)
        # a copy of the cost matrix: OSQP writes set_weights' updates into the one it is given
        self._solver.setup(self._p_mat.copy(), self._q, self._a_csc, self._l, self._u,
                           **settings)

    def set_weights(self, q: tuple[float, float, float],
                    q_final: tuple[float, float, float] | None = None) -> None:
        """Weigh the position, velocity and acceleration errors by ``q`` (and the last step by
        ``q_final``, default ``q``) from the next solve on; the solver keeps its warm start
        and refactors once. Every weight must be positive (the cost's pattern is fixed)."""
        q_final = q if q_final is None else q_final
        weights = (tuple(float(w) for w in q), tuple(float(w) for w in q_final))
        if weights == self._weights:
            return
        if min(weights[0] + weights[1]) <= 0.0:
            raise ValueError(f"MPC weights must be positive, got q={q}, q_final={q_final}")
        diag = self._use_weights(weights)
        self._solver.update(Px=2.0 * diag[self._p_nonzero])

    def _use_weights(self, weights: tuple[tuple[float, ...], tuple[float, ...]],
                     diag: FloatArray | None = None) -> FloatArray:
        """The cost's linear term follows ``weights`` (``diag``: their cost diagonal, if
        already computed); returns the diagonal."""
        diag = self._cost_diagonal(*weights) if diag is None else diag
        self._weights = weights
        self._ref_w = -2.0 * diag[self._ref_idx]
        return diag

    # ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Fresh episode: model state, counters, the configuration's weights and the solver's
        warm start, so an episode never depends on the ones before it."""
        self._q[:] = 0.0
        if self._weights != self._config_weights:
            self._use_weights(self._config_weights)   # the fresh workspace has their matrix
        self._new_solver()
        self._last_z: FloatArray | None = None
        self._last_origin = np.zeros(3)
        self.last_iterations = 0
        self.failures = 0
        self.solves = 0
        self.last_status = "unsolved"
        self.state = np.zeros((3, 3))   # model state per axis [p, v, a]
        self.u_prev = np.zeros(3)
        self.started = False
        self._plan: FloatArray | None = None  # last good input plan (T, 3)

    def sync(self, position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
             jerk: FloatArray | None = None) -> None:
        """Restart the model from the vehicle's state (bounds respected); ``jerk`` is the
        input it is taken to be flying with (zero if None)."""
        c = self.cfg
        self.state[:, 0] = position
        self.state[:, 1] = np.clip(velocity, -c.v_max, c.v_max)
        self.state[:, 2] = np.clip(acceleration, -c.a_max, c.a_max)
        self.u_prev[:] = 0.0 if jerk is None else np.clip(jerk, -np.asarray(c.u_max),
                                                          np.asarray(c.u_max))
        self._plan = None
        self.started = True

    def anchor(self, position: FloatArray, velocity: FloatArray) -> None:
        """Move the model's position and velocity onto the vehicle's, keeping its
        acceleration, the jerk limiter's memory and the warm start (unlike :meth:`sync`,
        which restarts all of them)."""
        self.state[:, 0] = position
        self.state[:, 1] = np.clip(velocity, -self.cfg.v_max, self.cfg.v_max)

    def solve(self, ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray,
              x0: FloatArray | None = None) -> tuple[bool, FloatArray]:
        """Solve from ``x0`` (3 axes x [p, v, a]; default: the model state) towards the
        reference over the horizon (each (T, 3): steps 1..T). Returns ``(solved, plan)``
        with the input plan (T, 3); ``plan`` is the solver's output only when solved."""
        t = self.cfg.horizon
        x0 = (self.state if x0 is None else np.asarray(x0, dtype=float)).copy()
        # solve in positions relative to the start: the model is translation invariant and
        # OSQP's tolerances are relative to the size of the data, so 80 m of absolute
        # position would cost decimetres of accuracy
        origin = x0[:, 0].copy()
        x0[:, 0] = 0.0
        ref = np.stack([np.asarray(ref_p) - origin, ref_v, ref_a], axis=-1)  # (T, 3, 3)
        q = self._q
        q[self._ref_idx] = self._ref_w * ref
        self._l[self.init_rows] = x0.reshape(-1)
        self._u[self.init_rows] = x0.reshape(-1)
        self._l[self.rate0_rows] = self.u_prev - self._s
        self._u[self.rate0_rows] = self.u_prev + self._s
        self._solver.update(q=q, l=self._l, u=self._u)
        if self._last_z is not None:
            self._solver.warm_start(x=self._shifted(self._last_z, origin - self._last_origin))
        res = self._solver.solve(raise_error=False)
        self.solves += 1
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        self.last_status = res.info.status
        self.last_iterations = res.info.iter
        if not ok:
            self.failures += 1
            self._last_z = None
            return False, np.zeros((t, 3))
        self._last_z, self._last_origin = res.x.copy(), origin
        return True, res.x[self.u_slice].reshape(t, 3)

    def _shifted(self, z: FloatArray, shift: FloatArray) -> FloatArray:
        """Last solution moved one step on (the usual MPC warm start), positions re-expressed
        from the new origin; the last state and input are held."""
        t = self.cfg.horizon
        xs = z[self.x_slice].reshape(t + 1, 3, 3).copy()
        us = z[self.u_slice].reshape(t, 3).copy()
        xs[:-1], xs[-1] = xs[1:], xs[-1] @ self.a_mat.T + np.outer(us[-1], self.b_vec)
        us[:-1] = us[1:]
        xs[:, :, 0] -= shift
        return np.concatenate([xs.reshape(-1), us.reshape(-1)])

    def step(self, ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray,
             measured_p: FloatArray, measured_v: FloatArray,
             measured_a: FloatArray) -> MPCOutput:
        """One 100 Hz step: solve, advance the model by the first input, return the
        model's next state as the tracking reference."""
        c = self.cfg
        if not self.started or np.linalg.norm(self.state[:, 0] - measured_p) > c.resync_distance:
            self.sync(measured_p, measured_v, measured_a)
        elif (c.anchor_distance is not None
              and np.linalg.norm(self.state[:, 0] - measured_p) > c.anchor_distance):
            self.anchor(measured_p, measured_v)
        ok, plan = self.solve(ref_p, ref_v, ref_a)
        if ok:
            self._plan = plan
            # the solver meets the bounds to its tolerance; the applied input meets them
            u = np.clip(plan[0], self.u_prev - self._s, self.u_prev + self._s)
            u = np.clip(u, -np.asarray(c.u_max), np.asarray(c.u_max))
        else:
            # fall back on the last good plan, shifted; never on a failed solution
            if self._plan is not None and len(self._plan) > 1:
                self._plan = self._plan[1:]
                u = self._plan[0]
            else:
                u = self.u_prev.copy()
            u = np.clip(u, self.u_prev - self._s, self.u_prev + self._s)
            u = np.clip(u, -np.asarray(c.u_max), np.asarray(c.u_max))
        x = self.state
        x_next = x @ self.a_mat.T + np.outer(u, self.b_vec)
        x_next[:, 1] = np.clip(x_next[:, 1], -c.v_max, c.v_max)
        x_next[:, 2] = np.clip(x_next[:, 2], -c.a_max, c.a_max)
        self.state = x_next
        self.u_prev = u.copy()
        return MPCOutput(x_next[:, 0].copy(), x_next[:, 1].copy(), x_next[:, 2].copy(),
                         u.copy(), ok)

    def rollout(self, x0: FloatArray, plan: FloatArray) -> FloatArray:
        """Model states (T+1, 3 axes, 3) under an input plan (T, 3) from ``x0`` (3, 3)."""
        xs = [np.asarray(x0, dtype=float)]
        for u in plan:
            xs.append(xs[-1] @ self.a_mat.T + np.outer(u, self.b_vec))
        return np.array(xs)
