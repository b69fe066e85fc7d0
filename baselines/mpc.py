"""The linear MPC trajectory generator (paper section 3.3, Table 2).

Three decoupled axes, each a triple integrator with state ``[p, v, a]`` and jerk input,
sampled at ``dt``::

    x_{k+1} = A x_k + B u_k,  A = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]],
                              B = [dt^3/6, dt^2/2, dt]

    minimise  sum_{k=1..T} e_k' Q e_k + sum_{k=0..T-1} u_k' P u_k    (e_T weighted by Q_final)
    s.t.      |u_k| <= u_max,  |u_k - u_{k-1}| <= S (u_{-1}: the input applied last step),
              |v_k| <= v_max,  |a_k| <= a_max   (k = 1..T; the start state is given)

Reading of the paper's Q = diag(6000, 3000, 1800): the weights of the position, velocity and
acceleration errors of each axis against the reference trajectory (the paper does not say).

Two solvers of the same problem (:attr:`MPCConfig.solver`): by default each axis's problem
condensed to its inputs and solved exactly by a dual active-set method
(:mod:`baselines.condensed`, :mod:`baselines.qp`); or the three axes as one sparse QP for
OSQP, built once and warm-started (:mod:`baselines.sparse`). A solve that does not end
``solved`` is counted in :attr:`MPCGenerator.failures` and its output is never used: the
generator falls back to the tail of its last good plan (or, without one, to holding the
jerk), clipped to the bounds. Where the speed and acceleration bounds cannot all hold, the
active-set solver plans without them (:attr:`MPCGenerator.relaxed`); OSQP's solve fails.

The generator runs its own closed-loop simulation of the model (the paper's Fig 8): the state
it hands the tracking controller is the model's next state under the first planned input, not
the measured state. It resynchronises to the measured state when the two drift further apart
than :attr:`MPCConfig.resync_distance` (the paper is silent on this; a take-off from rest or a
tag-loss climb can otherwise leave the model far from the vehicle).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .condensed import CondensedQP
from .qp import RELAXED, SOLVED, _advance_kernel, _relative_kernel
from .sparse import SparseQP
from .tally import Tally

FloatArray = NDArray[np.float64]
SOLVERS = ("active-set", "osqp")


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
    """The solver's iteration limit (OSQP's ADMM iterations; the active-set method's
    steps)."""
    extra: dict = field(default_factory=dict)
    """Further OSQP settings."""
    solver: str = "active-set"
    """``active-set`` (the default): each axis's condensed QP solved exactly by a dual
    active-set method (:mod:`baselines.condensed`), 8x faster than OSQP; ``osqp``: the three
    axes as one sparse QP for OSQP to the tolerance ``eps`` (:mod:`baselines.sparse`; the
    previous default). The same problem; their closed loops land alike with the tracking
    guard (:attr:`~baselines.settings.PolicyConfig.track_guard`; ``docs/design.md``,
    "Speed"), and without it the exact solutions could drive the generator's model into a
    growing oscillation that OSQP's lagging solutions damped."""
    jerk_reference: bool = False
    """Whether the input cost weighs each planned jerk against the reference's jerk
    (``p (u - j_ref)^2``, ``j_ref`` handed to :meth:`MPCGenerator.step`) rather than against
    zero, the paper's ``p u^2``. On a turn the platform's jerk is not zero (``w^2 v`` on a
    circle of rate ``w``: 1.35 m/s^3 on a 15 m/s circle of 50 m), and the paper's cost
    holds the plan's jerk short of it, so the generator runs ahead of the target."""
    active_set_tol: float = 1e-9
    """Absolute violation (in the constraint's units) at which the active-set method counts
    a bound as met."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"mpc.solver must be one of {', '.join(SOLVERS)}, got "
                             f"{self.solver!r}")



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


class MPCGenerator(Tally):
    """The MPC over three axes with its own model state; the QP is solved by the backend
    :attr:`MPCConfig.solver` names. Its counters and last good plan are kept in arrays
    (:class:`~baselines.tally.Tally`), which the compiled pipeline books into too."""

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.cfg = c = config or MPCConfig()
        self.a_mat, self.b_vec = model_matrices(c.dt)
        args = (self.a_mat, self.b_vec, c.horizon, c.p, c.u_max, c.s, c.v_max, c.a_max)
        if c.solver == "osqp":
            self._qp: CondensedQP | SparseQP = SparseQP(*args, c.eps, c.max_iter, c.extra)
        else:
            self._qp = CondensedQP(*args, c.active_set_tol, c.max_iter)
        self._s = np.asarray(c.s, dtype=float)
        self._u_max = np.asarray(c.u_max, dtype=float)
        self._config_weights = (tuple(c.q), tuple(c.q_final))
        Tally.__init__(self, c.horizon)
        self.reset()

    def set_weights(self, q: tuple[float, float, float],
                    q_final: tuple[float, float, float] | None = None) -> None:
        """Weigh the position, velocity and acceleration errors by ``q`` (and the last step by
        ``q_final``, default ``q``) from the next solve on; the solver refactors once (OSQP
        keeps its warm start). Every weight must be positive."""
        q_final = q if q_final is None else q_final
        weights = (tuple(float(w) for w in q), tuple(float(w) for w in q_final))
        if weights == self._weights:
            return
        if min(weights[0] + weights[1]) <= 0.0:
            raise ValueError(f"MPC weights must be positive, got q={q}, q_final={q_final}")
        self._weights = weights
        self._qp.set_weights(*weights)

    # ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Fresh episode: model state, counters, the configuration's weights and the solver's
        state, so an episode never depends on the ones before it."""
        self._weights = self._config_weights
        self._qp.reset(*self._config_weights)
        self.tally[:] = 0
        self.last_status = "unsolved"
        self.state = np.zeros((3, 3))   # model state per axis [p, v, a]
        self.u_prev = np.zeros(3)
        self._plan = None

    def sync(self, position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
             jerk: FloatArray | None = None) -> None:
        """Restart the model from the vehicle's state (bounds respected); ``jerk`` is the
        input it is taken to be flying with (zero if None)."""
        self._restart(slice(None), position, velocity, acceleration, jerk)
        self.started = True

    def _restart(self, axes: slice, position: FloatArray, velocity: FloatArray,
                 acceleration: FloatArray, jerk: FloatArray | None) -> None:
        """Set the model's ``axes`` to that state (bounds respected) flying with ``jerk``
        (zero if None), and forget the warm start."""
        c = self.cfg
        u_max = np.asarray(c.u_max)[axes]
        self.state[axes, 0] = position[axes]
        self.state[axes, 1] = np.clip(velocity[axes], -c.v_max, c.v_max)
        self.state[axes, 2] = np.clip(acceleration[axes], -c.a_max, c.a_max)
        self.u_prev[axes] = 0.0 if jerk is None else np.clip(jerk[axes], -u_max, u_max)
        self._plan = None

    def restart_if_off(self, position: FloatArray, velocity: FloatArray,
                       acceleration: FloatArray, limit: float | None, dt: float,
                       jerk: FloatArray | None = None,
                       vehicle: FloatArray | None = None) -> float:
        """The horizontal gap (m) between the model's next position and ``position`` (the
        reference's first point); past ``limit`` (None: never) the model's horizontal axes
        restart on that point (``position - dt velocity``, ``velocity``, ``acceleration``,
        flying with ``jerk``, zero if None; bounds respected), its vertical axis and the
        warm start kept, and the gap is then 0. The restart also looks ahead: it fires
        where the gap carried over the horizon at the model's velocity relative to the
        reference's passes ``limit`` (a swing crosses its reference fast). No restart where
        the ``vehicle``'s position is over half :attr:`MPCConfig.resync_distance` from the
        point (the model would be synchronised back onto the vehicle within a few steps,
        and the two would take turns). Under the jerk-rate bound a model off its reference
        by a velocity can swing without end (``docs/design.md``, "The reference
        pipeline")."""
        x = self.state
        ex = x[0, 0] + dt * x[0, 1] - position[0]
        ey = x[1, 0] + dt * x[1, 1] - position[1]
        gap = math.hypot(ex, ey)
        if limit is None:
            return gap
        c = self.cfg
        ahead = c.horizon * c.dt
        if math.hypot(ex + ahead * (x[0, 1] - velocity[0]),
                      ey + ahead * (x[1, 1] - velocity[1])) <= limit and gap <= limit:
            return gap
        if vehicle is not None and math.hypot(vehicle[0] - position[0], vehicle[1]
                                              - position[1]) > 0.5 * c.resync_distance:
            return gap
        position, velocity = np.asarray(position), np.asarray(velocity)
        self._restart(slice(0, 2), position - dt * velocity, velocity,
                      np.asarray(acceleration), None if jerk is None else np.asarray(jerk))
        self.restarts += 1
        return 0.0

    def anchor(self, position: FloatArray, velocity: FloatArray) -> None:
        """Move the model's position and velocity onto the vehicle's, keeping its
        acceleration, the jerk limiter's memory and the warm start (unlike :meth:`sync`,
        which restarts all of them)."""
        self.state[:, 0] = position
        self.state[:, 1] = np.clip(velocity, -self.cfg.v_max, self.cfg.v_max)

    def solve(self, ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray,
              x0: FloatArray | None = None,
              ref_j: FloatArray | None = None) -> tuple[bool, FloatArray]:
        """Solve from ``x0`` (3 axes x [p, v, a]; default: the model state) towards the
        reference over the horizon (each (T, 3): steps 1..T). Returns ``(solved, plan)``
        with the input plan (T, 3); ``plan`` is the solver's output only when solved.
        ``ref_j`` (3,): the reference's jerk, which the input cost weighs the plan's against
        where :attr:`MPCConfig.jerk_reference` is set (ignored otherwise)."""
        # solve in positions relative to the start: the model is translation invariant and
        # OSQP's tolerances are relative to the size of the data, so 80 m of absolute
        # position would cost decimetres of accuracy
        start, origin = np.empty((3, 3)), np.empty(3)
        ref = np.empty((len(ref_v), 3, 3))  # (T, 3 axes, [p, v, a])
        _relative_kernel(self.state if x0 is None else np.asarray(x0, dtype=float),
                         np.asarray(ref_p, dtype=float), np.asarray(ref_v, dtype=float),
                         np.asarray(ref_a, dtype=float), start, origin, ref)
        status, plan = self._qp.solve(start, ref, self.u_prev, origin, self._jerk(ref_j))
        if not self._count(status):
            return False, np.zeros((self.cfg.horizon, 3))
        return True, plan

    def step(self, ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray,
             measured_p: FloatArray, measured_v: FloatArray,
             measured_a: FloatArray | Callable[[], FloatArray],
             ref_j: FloatArray | None = None) -> MPCOutput:
        """One 100 Hz step: solve, advance the model by the first input, return the
        model's next state as the tracking reference (``ref_j``: as :meth:`solve`).
        ``measured_a`` may be a function of no arguments that gives it: it is only read
        when the model restarts on the vehicle."""
        c = self.cfg
        gap = norm3(self.state[:, 0] - measured_p)
        if not self.started or gap > c.resync_distance:
            self.sync(measured_p, measured_v,
                      measured_a() if callable(measured_a) else measured_a)
        elif c.anchor_distance is not None and gap > c.anchor_distance:
            self.anchor(measured_p, measured_v)
        x_next, u_next = np.empty((3, 3)), np.empty(3)
        if isinstance(self._qp, CondensedQP):
            # the same solve and advance in one compiled call (the active-set solver)
            status, plan = self._qp.step(
                self.state, np.asarray(ref_p, dtype=float), np.asarray(ref_v, dtype=float),
                np.asarray(ref_a, dtype=float), self.u_prev, self._jerk(ref_j), self._u_max,
                x_next, u_next)
            ok = self._count(status)
            if ok:
                self._plan = plan
                return self._advanced(x_next, u_next, ok)
        else:
            ok, plan = self.solve(ref_p, ref_v, ref_a, ref_j=ref_j)
        if ok:
            self._plan = plan
            u = plan[0]  # the solver meets the bounds to its tolerance; the applied input
            # meets them exactly (the kernel clips it)
        else:
            # fall back on the last good plan, shifted; never on a failed solution
            if self._plan is not None and len(self._plan) > 1:
                self._plan = self._plan[1:]
                u = self._plan[0]
            else:
                u = self.u_prev
        _advance_kernel(self.state, self.u_prev, np.asarray(u, dtype=float), self._s,
                        self._u_max, float(c.v_max), float(c.a_max), self.a_mat, self.b_vec,
                        x_next, u_next)
        return self._advanced(x_next, u_next, ok)

    def _advanced(self, x_next: FloatArray, u_next: FloatArray, ok: bool) -> MPCOutput:
        """Take the advanced model state and input; their output."""
        self.state = x_next
        self.u_prev = u_next
        pva = x_next.T.copy()   # one copy: its rows are the output's position, velocity, ...
        return MPCOutput(pva[0], pva[1], pva[2], u_next.copy(), ok)

    def solver_last(self) -> np.ndarray:
        """The active-set solver's last outcome (status code, iterations, active bounds;
        :attr:`~baselines.condensed.CondensedQP.last`), for a compiled step to book into."""
        assert isinstance(self._qp, CondensedQP)
        return self._qp.last

    def problem(self) -> tuple | None:
        """The active-set solver's problem and the generator's state for a compiled step
        (:mod:`baselines.fused`): the condensed matrices, the warm start, ``2 p``, the jerk-rate
        and jerk bounds and the last good plan (None without one); None for OSQP."""
        qp = self._qp
        if not isinstance(qp, CondensedQP):
            return None
        return (qp.j, qp.wts, qp.lq, qp.phi, qp.c_mat, qp.band, qp.model, qp.guess, qp.n_guess,
                qp.jt_work, qp.r_work, qp.two_p, self._s, self._u_max, self._plan)

    def account(self, status: int, iterations: int, active: int, plan: FloatArray,
                reset: bool, shifted: bool, restarted: bool) -> None:
        """Book a step the compiled pipeline flew (:mod:`baselines.fused`) as :meth:`step`
        books its own: the solve's outcome (the active-set solver's), the new plan where it
        solved, the last one forgotten where the model was ``reset`` (restarted on the
        reference or resynchronised) or ``shifted`` where the fallback flew its next input,
        and a horizontal restart counted."""
        if restarted:
            self.restarts += 1
        if reset:
            self._plan = None
        self.started = True
        assert isinstance(self._qp, CondensedQP)
        self._qp.record((status, iterations, active))
        if self._count(status):
            self._plan = plan
        elif shifted:
            self._plan = self._plan[1:]

    def _jerk(self, ref_j: FloatArray | None) -> FloatArray | None:
        """The reference jerk the input cost reads (None where it reads none)."""
        return (np.asarray(ref_j, dtype=float) if self.cfg.jerk_reference and ref_j is not None
                else None)

    def _count(self, status: int) -> bool:
        """Count a solve that ended ``status``; whether its plan may fly."""
        self.solves += 1
        self.last_status, self.last_iterations = self._qp.status, self._qp.iterations
        if status == RELAXED:
            self.relaxed += 1
        elif status != SOLVED:
            self.failures += 1
            return False
        return True

    def rollout(self, x0: FloatArray, plan: FloatArray) -> FloatArray:
        """Model states (T+1, 3 axes, 3) under an input plan (T, 3) from ``x0`` (3, 3)."""
        xs = [np.asarray(x0, dtype=float)]
        for u in plan:
            xs.append(xs[-1] @ self.a_mat.T + np.outer(u, self.b_vec))
        return np.array(xs)


def norm3(d: FloatArray) -> float:
    """``|d|`` of a 3-vector, summed as NumPy's norm is under the pinned BLAS kernels."""
    x, y, z = d.tolist()
    return math.sqrt((x * x + z * z) + y * y)


def norm2(d: FloatArray) -> float:
    """``|d[:2]|``, the horizontal length of a vector, as NumPy's norm of the slice is."""
    x, y = float(d[0]), float(d[1])
    return math.sqrt(x * x + y * y)
