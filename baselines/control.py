"""Tracking controllers: SE(3) with rotor-drag compensation (Faessler et al., RA-L 2018;
Lee et al.), the same without drag terms, and a PX4-style cascaded PID. Plain NumPy.

Each takes the child's navigation state and a reference ``(p, v, a, j, psi, psi_dot)`` in W
and returns the collective thrust (N) and body rates (rad/s) of the environment's ``ctbr``
interface.

**SE(3) with drag** (design document, "Tracking controller")::

    a_des = -K_pos (p - p_ref) - K_vel (v - v_ref) + a_ref - a_rd + g z_W
    a_rd  = -R_ref D R_ref^T v_ref
    z_des = a_des / |a_des|,  x_des = normalise(y_C x z_des),  y_des = z_des x x_des
    f/m   = a_des . z_B,      e_R = 1/2 vee(R_des^T R - R^T R_des)
    omega = -K_R e_R + R^T R_des omega_ref

``R_ref`` and ``omega_ref`` come from the differential flatness of the quadrotor with rotor
drag (Faessler et al.): with ``alpha = a + g z_W + d_x v`` and ``beta = a + g z_W + d_y v``,
``x_B = normalise(y_C x alpha)``, ``y_B = normalise(beta x x_B)``, ``z_B = x_B x y_B``.
``omega_ref`` is the derivative of that map along the reference (``v' = a``, ``a' = j``,
``psi' = psi_dot``), taken by a central difference of the exact map over +-1 ms: the same body
rates as Faessler's closed-form expressions, without their special cases.

Gains: Table 2 gives ``K_R = 1.0``. With the attitude loop that slow the position loop
(``K_pos = 6.78``) is not stable in our simulation: the 1 rad/s attitude bandwidth sits below
the 2.6 rad/s position bandwidth. The paper's Gazebo controller ran the attitude loop inside
PX4 with its own gains; we keep Table 2's position and velocity gains and use
``K_R = (8, 8, 3)`` rad/s per rad (see ``tests/test_controllers.py`` for the measurement).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerial_recovery_env.config import GRAVITY
from aerial_recovery_env.quadrotor import drag_acceleration

FloatArray = NDArray[np.float64]
Z_W = np.array([0.0, 0.0, 1.0])


def _unit(v: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


def _vee(m: FloatArray) -> FloatArray:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    # np.cross costs ~15 us on 3-vectors; the controller takes a dozen a step
    return np.array(_cross3(a, b))


@dataclass(frozen=True)
class Reference:
    """A point of the reference trajectory (W, SI)."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    jerk: FloatArray
    yaw: float = 0.0
    yaw_rate: float = 0.0


@dataclass(frozen=True)
class Command:
    thrust: float
    """Collective thrust (N)."""
    body_rate: FloatArray
    """Body rates (rad/s, FLU)."""


def flat_attitude(acc: FloatArray, vel: FloatArray, yaw: float,
                  drag: tuple[float, float, float]) -> tuple[FloatArray, float]:
    """Attitude R_WB and mass-normalised thrust (m/s^2) of the flat outputs with rotor drag."""
    dx, dy, dz = drag
    ax, ay, az = acc.tolist()
    vx, vy, vz = vel.tolist()
    az += GRAVITY
    # plain floats: NumPy's per-call cost dwarfs the arithmetic on 3-vectors
    alpha = (ax + dx * vx, ay + dx * vy, az + dx * vz)
    beta = (ax + dy * vx, ay + dy * vy, az + dy * vz)
    y_c = (-math.sin(yaw), math.cos(yaw), 0.0)
    x_b = _unit3(_cross3(y_c, alpha))
    y_b = _unit3(_cross3(beta, x_b))
    z_b = _cross3(x_b, y_b)
    r = np.array([[x_b[0], y_b[0], z_b[0]], [x_b[1], y_b[1], z_b[1]],
                  [x_b[2], y_b[2], z_b[2]]])
    return r, z_b[0] * (ax + dz * vx) + z_b[1] * (ay + dz * vy) + z_b[2] * (az + dz * vz)


def _cross3(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit3(v: tuple[float, float, float]) -> tuple[float, float, float]:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n) if n > 1e-9 else (0.0, 0.0, 1.0)


def flat_body_rates(ref: Reference, drag: tuple[float, float, float],
                    h: float = 1e-3, r0: FloatArray | None = None) -> FloatArray:
    """Body rates (rad/s) of the flat trajectory through ``ref`` (snap taken as zero);
    ``r0``: its attitude at ``ref`` if already known."""
    rp, _ = flat_attitude(ref.acceleration + ref.jerk * h, ref.velocity + ref.acceleration * h,
                          ref.yaw + ref.yaw_rate * h, drag)
    rm, _ = flat_attitude(ref.acceleration - ref.jerk * h, ref.velocity - ref.acceleration * h,
                          ref.yaw - ref.yaw_rate * h, drag)
    if r0 is None:
        r0, _ = flat_attitude(ref.acceleration, ref.velocity, ref.yaw, drag)
    w = r0.T @ (rp - rm) / (2.0 * h)
    return _vee(0.5 * (w - w.T))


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
        self._kp = np.asarray(self.gains.k_pos)
        self._kv = np.asarray(self.gains.k_vel)
        self._kr = np.asarray(self.gains.k_r)

    def reset(self) -> None:
        pass

    def __call__(self, p: FloatArray, v: FloatArray, r: FloatArray, ref: Reference,
                 dt: float = 0.01) -> Command:
        r_ref, _ = flat_attitude(ref.acceleration, ref.velocity, ref.yaw, self.drag)
        a_rd = drag_acceleration(r_ref, ref.velocity, self.drag)
        a_des = (-self._kp * (p - ref.position) - self._kv * (v - ref.velocity)
                 + ref.acceleration - a_rd + GRAVITY * Z_W)
        z_des = _unit(a_des)
        y_c = np.array([-math.sin(ref.yaw), math.cos(ref.yaw), 0.0])
        x_des = _unit(_cross(y_c, z_des))
        y_des = _cross(z_des, x_des)
        r_des = np.column_stack([x_des, y_des, z_des])
        thrust = self.mass * float(a_des @ r[:, 2])
        e_r = 0.5 * _vee(r_des.T @ r - r.T @ r_des)
        w_ref = flat_body_rates(ref, self.drag, r0=r_ref)
        omega = -self._kr * e_r + r.T @ r_des @ w_ref
        return Command(max(thrust, 0.0), omega)


@dataclass(frozen=True)
class PIDGains:
    """PX4 multicopter defaults (MPC_XY_P, MPC_Z_P, MPC_*_VEL_*_ACC, MC_*_P)."""

    pos_p: tuple[float, float, float] = (0.95, 0.95, 1.0)
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)
    vel_i: tuple[float, float, float] = (0.4, 0.4, 2.0)
    vel_d: tuple[float, float, float] = (0.2, 0.2, 0.0)
    att_p: tuple[float, float, float] = (6.5, 6.5, 2.8)
    vel_i_limit: float = 5.0


class CascadedPID:
    """PX4-style cascade: position P with velocity feedforward -> velocity PID ->
    thrust vector -> attitude P -> body rates. No acceleration or drag feedforward."""

    def __init__(self, mass: float, gains: PIDGains | None = None) -> None:
        self.mass = mass
        self.gains = gains or PIDGains()
        self.reset()

    def reset(self) -> None:
        self._i = np.zeros(3)
        self._prev_err: FloatArray | None = None

    def __call__(self, p: FloatArray, v: FloatArray, r: FloatArray, ref: Reference,
                 dt: float = 0.01) -> Command:
        g = self.gains
        v_sp = np.asarray(g.pos_p) * (ref.position - p) + ref.velocity
        err = v_sp - v
        self._i = np.clip(self._i + np.asarray(g.vel_i) * err * dt, -g.vel_i_limit,
                          g.vel_i_limit)
        d = np.zeros(3) if self._prev_err is None else (err - self._prev_err) / dt
        self._prev_err = err
        a_sp = np.asarray(g.vel_p) * err + self._i + np.asarray(g.vel_d) * d
        a_des = a_sp + GRAVITY * Z_W
        z_des = _unit(a_des)
        y_c = np.array([-math.sin(ref.yaw), math.cos(ref.yaw), 0.0])
        x_des = _unit(_cross(y_c, z_des))
        r_des = np.column_stack([x_des, _cross(z_des, x_des), z_des])
        thrust = self.mass * float(a_des @ r[:, 2])
        e_r = 0.5 * _vee(r_des.T @ r - r.T @ r_des)
        return Command(max(thrust, 0.0), -np.asarray(g.att_p) * e_r)


Controller = Any
"""A tracking controller: ``reset()`` and ``__call__(p, v, r, ref, dt) -> Command``."""

CONTROLLERS: dict[str, Callable[[float, tuple[float, float, float]], Controller]] = {
    "se3_drag": lambda mass, drag: SE3Controller(mass, drag),
    "se3": lambda mass, drag: SE3Controller(mass, (0.0, 0.0, 0.0)),
    "pid": lambda mass, drag: CascadedPID(mass),
}
"""Controller factories by name: ``factory(mass, drag) -> controller`` for the vehicle's
nominal mass (kg) and rotor drag (1/s)."""


def register_controller(name: str,
                        factory: Callable[[float, tuple[float, float, float]], Controller]
                        ) -> None:
    """Make ``name`` a controller choice (of the reference policy and the CLI)."""
    CONTROLLERS[name] = factory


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
