"""Tracking controllers: SE(3) with rotor-drag compensation (Faessler et al., RA-L 2018;
Lee et al.) and the same without drag terms; the registry of laws by name, with the
PX4-style cascaded PID of :mod:`.pid`.

The SE(3) law and its flat attitude are one compiled kernel (Numba, ``docs/design.md``,
"Speed"): ~32 us a call as NumPy on 3-vectors, ~1 us compiled. Its sums run in the order
NumPy's BLAS (OpenBLAS's generic kernels, which the golden episodes pin) sums them: dot and
3 x 3 products left to right, norms as ``(x0^2 + x2^2) + x1^2``: the same bit for bit.

Each maps the child's navigation state and a reference ``(p, v, a, j, psi, psi_dot)`` in W
to the ``ctbr`` command: collective thrust (N) and body rates (rad/s).

**SE(3) with drag** (design document, "Tracking controller")::

    a_des = -K_pos (p - p_ref) - K_vel (v - v_ref) + a_ref - a_rd + g z_W
    a_rd  = -R_ref D R_ref^T v_ref
    z_des = a_des / |a_des|,  x_des = normalise(y_C x z_des),  y_des = z_des x x_des
    f/m   = a_des . z_B,      e_R = 1/2 vee(R_des^T R - R^T R_des)
    omega = -K_R e_R + R^T R_des omega_ref

``R_ref`` and ``omega_ref`` come from the differential flatness of the quadrotor with rotor
drag (Faessler et al.): with ``alpha = a + g z_W + d_x v`` and ``beta = a + g z_W + d_y v``,
``x_B = normalise(y_C x alpha)``, ``y_B = normalise(beta x x_B)``, ``z_B = x_B x y_B``.
``omega_ref``, the map's derivative along the reference (``v' = a, a' = j, psi' = psi_dot``),
is a central difference of the exact map over +-1 ms: Faessler's body rates, no special cases.

Gains: with Table 2's ``K_R = 1.0`` the position loop (``K_pos = 6.78``) is not stable here:
the 1 rad/s attitude bandwidth sits below the 2.6 rad/s position bandwidth (the paper's
Gazebo controller ran the attitude loop inside PX4 with its own gains). We keep Table 2's
position and velocity gains and use ``K_R = (8, 8, 3)`` rad/s per rad (tests/test_controllers.py).
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from aerial_recovery_env.config import GRAVITY

from .kalman import predict_trajectory

FloatArray = NDArray[np.float64]
Z_W = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Reference:
    """A point of the reference trajectory (W, SI)."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    jerk: FloatArray
    yaw: float = 0.0
    yaw_rate: float = 0.0

    def ahead(self, tau: float) -> Reference:
        """The point ``tau`` (s) further along, its jerk (and yaw rate) held (eqs 24-26)."""
        (p,), (v,), (a,) = predict_trajectory(self.position, self.velocity, self.acceleration,
                                              self.jerk, tau, 1)
        return Reference(p, v, a, self.jerk, self.yaw + tau * self.yaw_rate, self.yaw_rate)


@dataclass(frozen=True)
class Command:
    """Collective thrust (N) and body rates (rad/s, FLU)."""

    thrust: float
    body_rate: FloatArray


def flat_attitude(acc: FloatArray, vel: FloatArray, yaw: float,
                  drag: tuple[float, float, float]) -> tuple[FloatArray, float]:
    """Attitude R_WB and mass-normalised thrust (m/s^2) of the flat outputs with rotor drag."""
    r = np.empty((3, 3))
    ax, ay, az = acc.tolist()
    vx, vy, vz = vel.tolist()
    thrust = _flat_kernel(ax, ay, az, vx, vy, vz, float(yaw), *(float(d) for d in drag), r)
    return r, thrust


def flat_body_rates(ref: Reference, drag: tuple[float, float, float],
                    h: float = 1e-3, r0: FloatArray | None = None) -> FloatArray:
    """Body rates (rad/s) of the flat trajectory through ``ref`` (zero snap; ``r0``: its R)."""
    if r0 is None:
        r0, _ = flat_attitude(ref.acceleration, ref.velocity, ref.yaw, drag)
    out = np.empty(3)
    _flat_rates_kernel(np.asarray(ref.velocity, dtype=float),
                       np.asarray(ref.acceleration, dtype=float),
                       np.asarray(ref.jerk, dtype=float), float(ref.yaw), float(ref.yaw_rate),
                       np.asarray(drag, dtype=float), float(h), np.asarray(r0, dtype=float),
                       out)
    return out


@njit(cache=True)
def _flat_kernel(ax: float, ay: float, az: float, vx: float, vy: float, vz: float,
                 yaw: float, dx: float, dy: float, dz: float, r: FloatArray) -> float:
    """The flat map (module docstring): R_WB into ``r``, returns the thrust per mass."""
    az = az + GRAVITY
    alx, aly, alz = ax + dx * vx, ay + dx * vy, az + dx * vz
    bex, bey, bez = ax + dy * vx, ay + dy * vy, az + dy * vz
    ycx, ycy = -math.sin(yaw), math.cos(yaw)
    # x_B = normalise(y_C x alpha), y_B = normalise(beta x x_B), z_B = x_B x y_B
    xbx, xby, xbz = _unit_kernel(ycy * alz - 0.0 * aly, 0.0 * alx - ycx * alz,
                                 ycx * aly - ycy * alx, False)
    ybx, yby, ybz = _unit_kernel(bey * xbz - bez * xby, bez * xbx - bex * xbz,
                                 bex * xby - bey * xbx, False)
    zbx, zby, zbz = xby * ybz - xbz * yby, xbz * ybx - xbx * ybz, xbx * yby - xby * ybx
    r[0, 0], r[0, 1], r[0, 2] = xbx, ybx, zbx
    r[1, 0], r[1, 1], r[1, 2] = xby, yby, zby
    r[2, 0], r[2, 1], r[2, 2] = xbz, ybz, zbz
    return zbx * (ax + dz * vx) + zby * (ay + dz * vy) + zbz * (az + dz * vz)


@njit(cache=True)
def _unit_kernel(x: float, y: float, z: float, pairwise: bool) -> tuple[float, float, float]:
    """``v / |v|`` (z_W below 1e-9); ``pairwise``: the norm summed as NumPy's is."""
    n = math.sqrt((x * x + z * z) + y * y) if pairwise else math.sqrt(x * x + y * y + z * z)
    if n > 1e-9:
        return x / n, y / n, z / n
    return 0.0, 0.0, 1.0


@njit(cache=True)
def _flat_rates_kernel(vel: FloatArray, acc: FloatArray, jerk: FloatArray, yaw: float,
                       yaw_rate: float, drag: FloatArray, h: float, r0: FloatArray,
                       out: FloatArray) -> None:
    """Body rates of the flat map into ``out``: ``vee(skew(R0^T dR/dt))`` with ``dR/dt``
    a central difference over +-``h`` along ``v' = a, a' = j, psi' = psi_dot``."""
    rp, rm = np.empty((3, 3)), np.empty((3, 3))
    _flat_kernel(acc[0] + jerk[0] * h, acc[1] + jerk[1] * h, acc[2] + jerk[2] * h,
                 vel[0] + acc[0] * h, vel[1] + acc[1] * h, vel[2] + acc[2] * h,
                 yaw + yaw_rate * h, drag[0], drag[1], drag[2], rp)
    _flat_kernel(acc[0] - jerk[0] * h, acc[1] - jerk[1] * h, acc[2] - jerk[2] * h,
                 vel[0] - acc[0] * h, vel[1] - acc[1] * h, vel[2] - acc[2] * h,
                 yaw - yaw_rate * h, drag[0], drag[1], drag[2], rm)
    w = np.empty((3, 3))
    h2 = 2.0 * h
    for i in range(3):
        for j in range(3):
            w[i, j] = (r0[0, i] * (rp[0, j] - rm[0, j]) + r0[1, i] * (rp[1, j] - rm[1, j])
                       + r0[2, i] * (rp[2, j] - rm[2, j])) / h2
    out[0] = 0.5 * (w[2, 1] - w[1, 2])
    out[1] = 0.5 * (w[0, 2] - w[2, 0])
    out[2] = 0.5 * (w[1, 0] - w[0, 1])


@njit(cache=True)
def _se3_kernel(p: FloatArray, v: FloatArray, r: FloatArray, ref_p: FloatArray,
                ref_v: FloatArray, ref_a: FloatArray, ref_j: FloatArray, yaw: float,
                yaw_rate: float, drag: FloatArray, kp: FloatArray, kv: FloatArray,
                kr: FloatArray, mass: float, min_lift: float, at_command: bool,
                out: FloatArray) -> None:
    """The SE(3) law with drag (module docstring): thrust (N), body rates into ``out``;
    ``a_des``'s vertical component held at ``min_lift`` (m/s^2) or more; ``at_command``:
    the desired attitude from the flat map at ``a_des`` (:attr:`SE3Controller.drag_at_command`)."""
    r_ref = np.empty((3, 3))
    _flat_kernel(ref_a[0], ref_a[1], ref_a[2], ref_v[0], ref_v[1], ref_v[2], yaw,
                 drag[0], drag[1], drag[2], r_ref)
    a_des = np.empty(3)
    r_des = np.empty((3, 3))
    if at_command:
        # the flat map at the commanded acceleration and the reference's velocity: the
        # attitude whose thrust and drag together give a_des; min_lift bounds the map's
        # vertical part a_des_z + g
        for i in range(3):
            a_des[i] = -kp[i] * (p[i] - ref_p[i]) - kv[i] * (v[i] - ref_v[i]) + ref_a[i]
        if a_des[2] + GRAVITY < min_lift:
            a_des[2] = min_lift - GRAVITY
        lift = _flat_kernel(a_des[0], a_des[1], a_des[2], ref_v[0], ref_v[1], ref_v[2], yaw,
                            drag[0], drag[1], drag[2], r_des)
        thrust = mass * lift * (r_des[0, 2] * r[0, 2] + r_des[1, 2] * r[1, 2]
                                + r_des[2, 2] * r[2, 2])
    else:
        a_rd = np.empty(3)
        _rotor_drag_kernel(r_ref, ref_v, drag, a_rd)
        for i in range(3):
            a_des[i] = (-kp[i] * (p[i] - ref_p[i]) - kv[i] * (v[i] - ref_v[i]) + ref_a[i]
                        - a_rd[i] + (GRAVITY if i == 2 else 0.0))
        if a_des[2] < min_lift:
            a_des[2] = min_lift
        zx, zy, zz = _unit_kernel(a_des[0], a_des[1], a_des[2], True)
        ycx, ycy = -math.sin(yaw), math.cos(yaw)
        xx, xy, xz = _unit_kernel(ycy * zz - 0.0 * zy, 0.0 * zx - ycx * zz,
                                  ycx * zy - ycy * zx, True)
        r_des[0, 0], r_des[0, 1], r_des[0, 2] = xx, zy * xz - zz * xy, zx
        r_des[1, 0], r_des[1, 1], r_des[1, 2] = xy, zz * xx - zx * xz, zy
        r_des[2, 0], r_des[2, 1], r_des[2, 2] = xz, zx * xy - zy * xx, zz
        thrust = mass * (a_des[0] * r[0, 2] + a_des[1] * r[1, 2] + a_des[2] * r[2, 2])
    w_ref = np.empty(3)
    _flat_rates_kernel(ref_v, ref_a, ref_j, yaw, yaw_rate, drag, 1e-3, r_ref, w_ref)
    rt_rd = np.empty((3, 3))  # R^T R_des (its transpose is R_des^T R)
    for i in range(3):
        for j in range(3):
            rt_rd[i, j] = r[0, i] * r_des[0, j] + r[1, i] * r_des[1, j] + r[2, i] * r_des[2, j]
    out[0] = max(thrust, 0.0)
    for i in range(3):
        k, m = (i + 2) % 3, (i + 1) % 3  # e_R = 1/2 vee(R_des^T R - R^T R_des)
        e_r = 0.5 * (_rd_t_r(r_des, r, k, m) - rt_rd[k, m])
        out[1 + i] = -kr[i] * e_r + (rt_rd[i, 0] * w_ref[0] + rt_rd[i, 1] * w_ref[1]
                                     + rt_rd[i, 2] * w_ref[2])


def model_acceleration(r: FloatArray, v: FloatArray, thrust: float, mass: float,
                       drag: tuple[float, float, float]) -> FloatArray:
    """The nominal model's acceleration (m/s^2, W) under ``thrust`` (N) at attitude ``r``,
    velocity ``v``: thrust, gravity, rotor drag ``-R D R^T v`` in still air (compiled)."""
    out = np.empty(3)
    _model_acceleration_kernel(np.asarray(r, dtype=float), np.asarray(v, dtype=float),
                               float(thrust) / float(mass), _drag_vector(drag), out)
    return out


def _drag_vector(drag: Any) -> FloatArray:
    """``drag`` as a float64 array; a tuple's (the configurations') made once, read-only."""
    return _tuple_vector(drag) if isinstance(drag, tuple) else np.asarray(drag, dtype=float)


@functools.lru_cache(maxsize=32)
def _tuple_vector(values: tuple) -> FloatArray:
    out = np.asarray(values, dtype=float)
    out.setflags(write=False)
    return out


@njit(cache=True)
def _model_acceleration_kernel(r: FloatArray, v: FloatArray, f: float, drag: FloatArray,
                               out: FloatArray) -> None:
    """``f z_B - g z_W - R D R^T v`` into ``out``, summed as NumPy's expression was."""
    _rotor_drag_kernel(r, v, drag, out)
    for i in range(3):
        out[i] = (f * r[i, 2] - (GRAVITY if i == 2 else 0.0)) + out[i]


@njit(cache=True)
def _rotor_drag_kernel(r: FloatArray, v: FloatArray, drag: FloatArray,
                       out: FloatArray) -> None:
    """Rotor-drag acceleration ``-R D R^T v`` into ``out``, summed as NumPy's products
    are (:func:`aerial_recovery_env.quadrotor.drag_acceleration`, the simulator's)."""
    body = np.empty(3)  # D R^T v
    for i in range(3):
        body[i] = drag[i] * (r[0, i] * v[0] + r[1, i] * v[1] + r[2, i] * v[2])
    for i in range(3):
        out[i] = -(r[i, 0] * body[0] + r[i, 1] * body[1] + r[i, 2] * body[2])


@njit(cache=True)
def _rd_t_r(r_des: FloatArray, r: FloatArray, i: int, j: int) -> float:
    """Entry (i, j) of R_des^T R, summed as NumPy's product sums it."""
    return r_des[0, i] * r[0, j] + r_des[1, i] * r[1, j] + r_des[2, i] * r[2, j]


@dataclass(frozen=True)
class SE3Gains:
    k_pos: tuple[float, float, float] = (6.78, 6.78, 13.5)
    k_vel: tuple[float, float, float] = (3.0, 3.0, 6.0)
    k_r: tuple[float, float, float] = (8.0, 8.0, 3.0)


class SE3Controller:
    """Geometric tracking controller; ``drag=(0, 0, 0)`` gives the variant without drag."""

    def __init__(self, mass: float, drag: tuple[float, float, float] = (0.45, 0.35, 0.0),
                 gains: SE3Gains | None = None) -> None:
        self.mass = mass
        self.drag = tuple(float(d) for d in drag)
        self.gains = gains or SE3Gains()
        self.law = np.empty((4, 3))
        """The law's rotor drag (1/s) and its position, velocity and attitude gains, one row
        each, as its kernel reads them (kept up to date by the setters)."""
        self._set_law()
        self.min_lift = -math.inf
        """Least vertical ``a_des`` (m/s^2, gravity's in): -inf, Table 2's law (min_lift)."""
        self.drag_at_command = False
        """Where the rotor drag is inverted: False, Table 2's law, at the reference's flat
        attitude (``a_rd`` in ``a_des``, module docstring); True, at the attitude commanded:
        ``R_des`` and the thrust are the flat map with drag of ``a_des`` (feedback and
        ``a_ref``, gravity and drag left out) at the reference's velocity, so the drag that
        the feedback's own tilt changes is inverted with it (:meth:`set_drag_at_command`)."""

    def reset(self) -> None:
        pass

    def set_min_lift(self, min_lift: float) -> None:
        """Bound ``a_des``'s vertical component from below (m/s^2, in [0, g))."""
        if not 0.0 <= min_lift < GRAVITY:
            raise ValueError(f"min_lift must be in [0, {GRAVITY}) m/s^2, got {min_lift!r}")
        self.min_lift = float(min_lift)

    def set_drag_at_command(self, on: bool) -> None:
        """Invert the rotor drag at the commanded attitude (True) or the reference's (False,
        Table 2's law); see :attr:`drag_at_command`."""
        if not isinstance(on, bool):
            raise ValueError(f"drag_at_command must be True or False, got {on!r}")
        self.drag_at_command = on

    def set_horizontal_gains(self, k_pos: float, k_vel: float) -> None:
        """Replace the x and y position and velocity gains (1/s^2, 1/s)."""
        if not (k_pos > 0.0 and k_vel > 0.0):
            raise ValueError(f"horizontal_gains must be two positive gains (k_pos 1/s^2, "
                             f"k_vel 1/s), got ({k_pos}, {k_vel})")
        g = self.gains
        self.gains = SE3Gains((k_pos, k_pos, g.k_pos[2]), (k_vel, k_vel, g.k_vel[2]), g.k_r)
        self._set_law()

    def _set_law(self) -> None:
        g = self.gains
        self.law[:] = (self.drag, g.k_pos, g.k_vel, g.k_r)

    def __call__(self, p: FloatArray, v: FloatArray, r: FloatArray, ref: Reference,
                 dt: float = 0.01) -> Command:
        out = np.empty(4)
        _se3_kernel(_f64(p), _f64(v), _f64(r), _f64(ref.position), _f64(ref.velocity),
                    _f64(ref.acceleration), _f64(ref.jerk), float(ref.yaw),
                    float(ref.yaw_rate), self.law[0], self.law[1], self.law[2], self.law[3],
                    float(self.mass), self.min_lift, self.drag_at_command, out)
        return Command(float(out[0]), out[1:])


def _f64(a: Any) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


Controller = Any
"""A tracking controller: ``reset()`` and ``__call__(p, v, r, ref, dt) -> Command``."""

CONTROLLERS: dict[str, Callable[[float, tuple[float, float, float]], Controller]] = {
    "se3_drag": lambda mass, drag: SE3Controller(mass, drag),
    "se3": lambda mass, drag: SE3Controller(mass, (0.0, 0.0, 0.0)),
    "pid": lambda mass, drag: _pid(mass),
}
"""Controller factories by name: ``factory(mass, drag) -> controller`` for the vehicle's
nominal mass (kg) and rotor drag (1/s)."""


def _pid(mass: float) -> Controller:
    from .pid import CascadedPID  # it builds on this module's Reference and Command

    return CascadedPID(mass)


def register_controller(name: str,
                        factory: Callable[[float, tuple[float, float, float]], Controller]
                        ) -> None:
    """Make ``name`` a controller choice (of the reference policy and the CLI)."""
    CONTROLLERS[name] = factory


def tune_se3(controller: Controller, horizontal_gains: Sequence[float] | None = None,
             min_lift: float | None = None, drag_at_command: bool | None = None) -> None:
    """Set the SE(3) law's horizontal gains ``(k_pos, k_vel)``, its ``min_lift`` and where it
    inverts the rotor drag (:class:`SE3Controller`); None leaves each as it is. Another law
    takes none of them."""
    for name, value in (("horizontal_gains", horizontal_gains), ("min_lift", min_lift),
                        ("drag_at_command", drag_at_command)):
        if value is not None and not isinstance(controller, SE3Controller):
            raise ValueError(f"{name} applies to the SE(3) controllers, not "
                             f"{type(controller).__name__}")
    if horizontal_gains is not None:
        gains = tuple(horizontal_gains)
        if len(gains) != 2:
            raise ValueError(f"horizontal_gains must be (k_pos, k_vel), got {gains!r}")
        controller.set_horizontal_gains(*gains)
    if min_lift is not None:
        controller.set_min_lift(min_lift)
    if drag_at_command is not None:
        controller.set_drag_at_command(drag_at_command)


def make_controller(controller: str | Controller, mass: float,
                    drag: tuple[float, float, float]) -> Controller:
    """A controller by registry name, or a copy of a controller instance (each pipeline
    keeps its own state)."""
    if isinstance(controller, str):
        if controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r}; choose one of "
                             f"{', '.join(CONTROLLERS)}")
        return CONTROLLERS[controller](mass, drag)
    if not (callable(controller) and hasattr(controller, "reset")):
        raise TypeError(f"a controller must be a name in {', '.join(CONTROLLERS)} or an "
                        f"object with reset() and __call__(p, v, r, ref, dt); got "
                        f"{controller!r}")
    return copy.deepcopy(controller)
