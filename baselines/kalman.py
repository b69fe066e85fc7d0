"""Kalman filter on the platform's state, and the paper's trajectory prediction (eqs 24-26).

Per axis the state is ``[p, v, a, j, b]``: the platform centre's position, velocity,
acceleration and jerk under a constant-jerk model (the paper's), plus ``b``, the offset of the
radio-link position from the child's own navigation frame. The three axes are independent and
share one model, so the filter runs them side by side (state (5, 3), covariance (3, 5, 5)).

Why the offset state: the radio position is the mother's GPS, the child's position is its own
GPS, and each drifts by some 0.15 m (design document, "Sensors"); the difference is a
slowly varying bias the paper does not model. The tag, seen from the child, measures the
platform directly in the child's navigation frame (its own position plus the camera's
relative vector), which is the
frame the controller flies in. So the filter estimates the platform in that frame: vision
measures ``p``, the radio measures ``p + b``. Before the tag is seen ``b`` keeps its prior and
the radio carries ``p``; once the tag is seen ``b`` becomes observable and the radio's drift
stops leaking into the landing.

Latency: a measurement taken ``tau`` seconds ago is compared with the current state
propagated back by the model, ``p(t - tau) = p - v tau + a tau^2/2 - j tau^3/6`` (and likewise
for the velocity), the standard way to fuse a delayed measurement without a state history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .stored import stored

FloatArray = NDArray[np.float64]
N = 5  # p, v, a, j, b


@dataclass(frozen=True)
class KalmanConfig:
    """Noise model of :class:`PlatformKalmanFilter` (SI units, per axis)."""

    snap_psd: float = 0.05
    """Power spectral density of the white snap driving the jerk (m^2/s^7)."""
    vertical_snap_psd: float | None = None
    """The same for the vertical axis alone (None = ``snap_psd``)."""
    bias_psd: float = 1e-3
    """PSD of the random walk of the radio offset (m^2/s)."""
    radio_position_std: float = 0.12
    """Radio position error (m): the two GPSs' fast errors, inflated for their correlation."""
    radio_velocity_std: float = 0.08
    """Radio velocity error (m/s)."""
    vision_std_floor: float = 0.03
    """Vision position error at zero range (m)."""
    vision_std_per_m: float = 0.015
    """Vision position error growth with range (m per m)."""
    initial_position_std: float = 5.0
    initial_velocity_std: float = 3.0
    initial_acceleration_std: float = 2.0
    initial_jerk_std: float = 1.0
    initial_bias_std: float = 0.3

    @property
    def axis_snap_psds(self) -> tuple[float, float, float]:
        """The snap PSD of the x, y and z axes."""
        z = self.snap_psd if self.vertical_snap_psd is None else self.vertical_snap_psd
        return self.snap_psd, self.snap_psd, z


def transition(dt: float) -> FloatArray:
    """Constant-jerk transition for ``[p, v, a, j, b]`` over ``dt`` (the paper's eqs 24-26)."""
    f = np.eye(N)
    f[0, 1], f[0, 2], f[0, 3] = dt, dt**2 / 2, dt**3 / 6
    f[1, 2], f[1, 3] = dt, dt**2 / 2
    f[2, 3] = dt
    return f


def process_noise(dt: float, snap_psd: float, bias_psd: float) -> FloatArray:
    """Discrete process noise of white snap (continuous PSD ``snap_psd``) on the jerk chain
    and a random walk of PSD ``bias_psd`` on the offset."""
    q = np.zeros((N, N))
    # integral of Phi(s) G G^T Phi(s)^T over [0, dt] for G = e_j
    powers = np.array([3, 2, 1, 0])  # p ~ s^3/6, v ~ s^2/2, a ~ s, j ~ 1
    fact = np.array([6.0, 2.0, 1.0, 1.0])
    for i in range(4):
        for k in range(4):
            e = powers[i] + powers[k]
            q[i, k] = snap_psd * dt ** (e + 1) / ((e + 1) * fact[i] * fact[k])
    q[4, 4] = bias_psd * dt
    return q


def delayed_row(tau: float, derivative: int) -> FloatArray:
    """Measurement row for the position (0) or velocity (1) as it was ``tau`` seconds ago."""
    if derivative == 0:
        return np.array([1.0, -tau, tau**2 / 2, -(tau**3) / 6, 0.0])
    return np.array([0.0, 1.0, -tau, tau**2 / 2, 0.0])


class PlatformKalmanFilter:
    """Constant-jerk Kalman filter of the platform centre, fusing radio and vision."""

    initialised = stored("flags", 0, bool, "Whether the first radio message has started the "
                         "filter.")
    vision_seen = stored("flags", 1, bool, "Whether a tag fix has updated the filter.")

    def __init__(self, config: KalmanConfig | None = None) -> None:
        self.config = config or KalmanConfig()
        self.x = np.zeros((N, 3))
        self.p = np.zeros((3, N, N))
        self.flags = np.zeros(2)
        """:attr:`initialised` and :attr:`vision_seen` (1.0: true), where the compiled
        tracker (:func:`baselines.tracker._track_kernel`) reads and sets them."""
        self._dt = -1.0
        self._f = np.eye(N)
        self._q = np.zeros((3, N, N))

    def reset(self) -> None:
        self.__init__(self.config)

    def initialise(self, position: FloatArray, velocity: FloatArray) -> None:
        self.x[:] = 0.0
        self.x[0], self.x[1] = position, velocity
        self.p[:] = self.initial_covariance()
        self.initialised = True

    def initial_covariance(self) -> FloatArray:
        """(5, 5): the covariance :meth:`initialise` starts each axis from."""
        c = self.config
        d = np.array([c.initial_position_std, c.initial_velocity_std, c.initial_acceleration_std,
                      c.initial_jerk_std, c.initial_bias_std]) ** 2
        return np.diag(d)

    def model(self, dt: float) -> tuple[FloatArray, FloatArray]:
        """The transition (5, 5) and the process noise (3, 5, 5) over ``dt`` (kept for the
        last ``dt`` asked)."""
        if dt != self._dt:
            c = self.config
            self._f = transition(dt)
            self._q = np.stack([process_noise(dt, s, c.bias_psd) for s in c.axis_snap_psds])
            self._dt = dt
        return self._f, self._q

    def predict(self, dt: float) -> None:
        if not self.initialised:
            return
        f, q = self.model(dt)
        x, p = np.empty((N, 3)), np.empty((3, N, N))
        _predict_kernel(f, self.x, self.p, q, x, p)
        self.x, self.p = x, p

    def _update(self, h: FloatArray, z: FloatArray, var: float) -> FloatArray:
        """Scalar-measurement update on each axis with row ``h`` (5,), values ``z`` (3,),
        the covariance in Joseph form (it keeps P symmetric positive definite). Returns the
        normalised innovation squared per axis."""
        p, nis = np.empty((3, N, N)), np.empty(3)
        _update_kernel(h, np.asarray(z, dtype=np.float64), float(var), self.x, self.p, p, nis)
        self.p = p
        return nis

    def update_radio(self, position: FloatArray, velocity: FloatArray, age: float) -> None:
        """Radio fix of the platform (m, m/s, in W) measured ``age`` seconds ago."""
        if not self.initialised:
            self.initialise(position, velocity)
            return
        c = self.config
        h = delayed_row(age, 0)
        h[4] = 1.0  # the radio position carries the GPS offset
        self._update(h, position, c.radio_position_std**2)
        self._update(delayed_row(age, 1), velocity, c.radio_velocity_std**2)

    def update_vision(self, position: FloatArray, age: float, range_m: float) -> None:
        """Tag fix of the platform centre (m, W, in the child's navigation frame), taken
        ``age`` seconds ago at ``range_m`` metres. Ignored until the first radio message has
        started the filter (a tag fix carries no velocity)."""
        c = self.config
        if not self.initialised:
            return  # the radio starts the filter: vision alone knows no velocity
        std = c.vision_std_floor + c.vision_std_per_m * range_m
        self._update(delayed_row(age, 0), position, std**2)
        self.vision_seen = True

    # --- outputs ----------------------------------------------------------------------
    @property
    def position(self) -> FloatArray:
        return self.x[0].copy()

    @property
    def velocity(self) -> FloatArray:
        return self.x[1].copy()

    @property
    def acceleration(self) -> FloatArray:
        return self.x[2].copy()

    @property
    def jerk(self) -> FloatArray:
        return self.x[3].copy()

    @property
    def radio_offset(self) -> FloatArray:
        return self.x[4].copy()

    @property
    def horizontal_std(self) -> float:
        """The larger of the x and y position standard deviations (m)."""
        return math.sqrt(max(self.p[0, 0, 0], self.p[1, 0, 0]))

    @property
    def covariance(self) -> FloatArray:
        """(3, 5, 5): per axis, over ``[p, v, a, j, b]``."""
        return self.p.copy()


def predict_trajectory(p: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray, dt: float,
                       steps: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The paper's eqs 24-26 iterated ``steps`` times: positions, velocities and
    accelerations at ``dt, 2 dt, ...`` ahead, each of shape (steps, 3)."""
    ps, vs, as_ = np.empty((steps, 3)), np.empty((steps, 3)), np.empty((steps, 3))
    p, v, a = np.array(p, dtype=float), np.array(v, dtype=float), np.array(a, dtype=float)
    for k in range(steps):
        p = p + v * dt + a * dt**2 / 2 + j * dt**3 / 6
        v = v + a * dt + j * dt**2 / 2
        a = a + j * dt
        ps[k], vs[k], as_[k] = p, v, a
    return ps, vs, as_


@njit(cache=True)
def _predict_kernel(f: FloatArray, x: FloatArray, p: FloatArray, q: FloatArray,
                    x_out: FloatArray, p_out: FloatArray) -> None:
    """``F x`` and ``F P F^T + Q`` per axis, products summed left to right as NumPy's (the
    pinned BLAS kernels) sum them: 1.2 us a step where NumPy's three products took 3."""
    n = f.shape[0]
    fpf = np.empty((n, n))
    for i in range(n):
        for c in range(3):
            s = f[i, 0] * x[0, c]
            for k in range(1, n):
                s += f[i, k] * x[k, c]
            x_out[i, c] = s
    for a in range(3):
        _congruence(f, p[a], fpf)
        for i in range(n):
            for j in range(n):
                p_out[a, i, j] = fpf[i, j] + q[a, i, j]


@njit(cache=True)
def _congruence(m: FloatArray, p: FloatArray, out: FloatArray) -> None:
    """``M P M^T`` into ``out``, ``(M P) M^T`` with each product summed left to right, as
    NumPy's (the pinned BLAS kernels) sums ``m @ p @ m.T``."""
    n = m.shape[0]
    mp = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = m[i, 0] * p[0, j]
            for k in range(1, n):
                acc += m[i, k] * p[k, j]
            mp[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = mp[i, 0] * m[j, 0]
            for k in range(1, n):
                acc += mp[i, k] * m[j, k]
            out[i, j] = acc


@njit(cache=True)
def _dot5_two_lanes(a: FloatArray, b: FloatArray) -> float:
    """``a . b`` for five entries in the order of the pinned gemv kernel's rows outside its
    blocks of four (:func:`_update_kernel`): even and odd terms in two lanes, the lanes
    added, the fifth term last."""
    return ((a[0] * b[0] + a[2] * b[2]) + (a[1] * b[1] + a[3] * b[3])) + a[4] * b[4]


@njit(cache=True)
def _update_kernel(h: FloatArray, z: FloatArray, var: float, x: FloatArray, p: FloatArray,
                   p_out: FloatArray, nis: FloatArray) -> None:
    """Per axis: ``PH = P H^T``, ``S = H P H^T + var``, ``K = PH / S``, ``x += K (z - H x)``
    (in ``x``), ``P' = (I - K H) P (I - K H)^T + var K K^T`` symmetrised (in ``p_out``) and
    the normalised innovation squared (in ``nis``); every product summed in the order NumPy's
    (under the pinned OpenBLAS kernels) sums it, so the episodes are the same bit for bit.
    ``P H^T`` and ``(P H^T) H^T`` were NumPy's matrix-vector products, BLAS's gemv, whose
    order is not one tree of the five products over all rows: the kernel takes a matrix's
    rows four at a time, each summed left to right, and the rest in two lanes
    (:func:`_dot5_two_lanes`), so ``P H^T``'s rows 0-3 are left to right and row 4 and each
    axis's ``S`` in lanes (0 mismatches in 540,000 random rows; ``tests/test_kalman.py``)."""
    n = h.shape[0]
    ph = np.empty((3, n))
    s = np.empty(3)
    for a in range(3):
        for i in range(4):
            acc = p[a, i, 0] * h[0]
            for k in range(1, n):
                acc += p[a, i, k] * h[k]
            ph[a, i] = acc
        ph[a, 4] = _dot5_two_lanes(p[a, 4], h)
        s[a] = _dot5_two_lanes(ph[a], h) + var
    hx = np.empty(3)
    for c in range(3):
        acc = h[0] * x[0, c]
        for k in range(1, n):
            acc += h[k] * x[k, c]
        hx[c] = acc
    gain, ikh, full = np.empty(n), np.empty((n, n)), np.empty((n, n))
    for a in range(3):
        innov = z[a] - hx[a]
        for i in range(n):
            gain[i] = ph[a, i] / s[a]
            x[i, a] += gain[i] * innov
        for i in range(n):
            for j in range(n):
                ikh[i, j] = (1.0 if i == j else 0.0) - gain[i] * h[j]
        _congruence(ikh, p[a], full)
        for i in range(n):
            for j in range(n):
                full[i, j] += var * gain[i] * gain[j]
        for i in range(n):
            for j in range(n):
                p_out[a, i, j] = 0.5 * (full[i, j] + full[j, i])
        nis[a] = innov**2 / s[a]


def window_powers(taus: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``taus^2 / 2`` and ``taus^3 / 6``, the powers :func:`predict_window` weighs with (by
    NumPy: its t**3 is not t * t * t, nor libm's pow, in the last bit)."""
    t = np.asarray(taus, dtype=float)
    return t**2 / 2, t**3 / 6


def predict_window(p: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray,
                   taus: FloatArray, powers: tuple[FloatArray, FloatArray] | None = None
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions, velocities and accelerations (each (len(taus), 3)) at the times ``taus``
    (s) ahead under the constant-jerk model: the closed form of iterating eqs 24-26, which is
    exact for it (``tests/test_kalman.py`` checks the two agree). ``powers``: the times'
    :func:`window_powers`, when a caller keeps them for a window it predicts over again."""
    t = np.asarray(taus, dtype=float)
    # the powers by NumPy, the rest compiled: the NumPy expression cost ~14 us a step
    half, sixth = window_powers(t) if powers is None else powers
    out = np.empty((3, len(t), 3))
    _window_kernel(np.asarray(p, dtype=float), np.asarray(v, dtype=float),
                   np.asarray(a, dtype=float), np.asarray(j, dtype=float), t, half, sixth, out)
    return out[0], out[1], out[2]


@njit(cache=True)
def _window_kernel(p: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray,
                   t: FloatArray, half: FloatArray, sixth: FloatArray, out: FloatArray) -> None:
    """``p + t v + t^2/2 a + t^3/6 j``, ``v + t a + t^2/2 j``, ``a + t j`` into ``out``,
    summed left to right as NumPy's expression is."""
    for k in range(t.shape[0]):
        for i in range(3):
            out[0, k, i] = p[i] + t[k] * v[i] + half[k] * a[i] + sixth[k] * j[i]
            out[1, k, i] = v[i] + t[k] * a[i] + half[k] * j[i]
            out[2, k, i] = a[i] + t[k] * j[i]
