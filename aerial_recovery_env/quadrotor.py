"""The child quadrotor's actuation and onboard inner loop. Plain Python/NumPy, no PyBullet.

What is here:

* rotor geometry and the allocation matrix (collective thrust and body torques from the four
  rotor thrusts) and its inverse, the mixer, with saturation handling that keeps attitude
  authority (roll and pitch first, then collective, yaw last, as PX4's mixer does);
* the first-order motor lag and rotor saturation;
* the onboard body-rate PI(D) controller, run at the physics rate;
* the force model of SPEC section 3 (thrust along body z, rotor drag on the air-relative
  velocity, gravity) and the rigid-body state derivative of the paper's equation 1, so the
  physics can be tested without the simulator.

The physics hot path (:meth:`Quadrotor.substep`) works on Python floats: at 500 Hz per
environment, tiny NumPy arrays cost more in call overhead than the arithmetic they do.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import GRAVITY, QuadrotorParams
from .rotations import hat

FloatArray = NDArray[np.float64]

ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)
"""Reaction-torque sign on the airframe (+z) of each rotor: FL, FR, RR, RL."""


def rotor_positions(arm_length: float) -> FloatArray:
    """Rotor hub positions in the body frame (FLU), shape (4, 3): FL, FR, RR, RL (X layout)."""
    a = arm_length / math.sqrt(2.0)
    return np.array([[a, a, 0.0], [a, -a, 0.0], [-a, -a, 0.0], [-a, a, 0.0]])


def allocation_matrix(params: QuadrotorParams) -> FloatArray:
    """``M`` with ``[T, tau_x, tau_y, tau_z] = M @ f`` for rotor thrusts ``f`` (N); (4, 4)."""
    pos = rotor_positions(params.arm_length)
    c = params.moment_ratio
    return np.array(
        [np.ones(4), pos[:, 1], -pos[:, 0], [c * s for s in ROTOR_SPIN]], dtype=float
    )


def mix(params: QuadrotorParams, thrust: float, torque: ArrayLike) -> FloatArray:
    """Rotor thrusts (N, shape (4,)) that realise ``thrust`` (N) and ``torque`` (N m, body).

    Without saturation this is ``inv(allocation_matrix) @ [thrust, *torque]``. When the rotors
    cannot deliver it, roll/pitch torque is kept first (scaled down only if even zero
    collective cannot hold it), the collective is shifted to make room, and the yaw torque
    gets what headroom is left. Each thrust lies in ``[f_min, f_max]``.
    """
    tx, ty, tz = (float(x) for x in torque)
    return np.array(_mix_scalar(params.arm_length / math.sqrt(2.0), params.moment_ratio,
                                params.thrust_coefficient * params.min_rotor_speed**2,
                                params.max_rotor_thrust, float(thrust), tx, ty, tz))


def _mix_scalar(a: float, c: float, f_min: float, f_max: float, thrust: float,
                tx: float, ty: float, tz: float) -> tuple[float, float, float, float]:
    # inverse allocation for the X layout: f_i = T/4 + (y_i tx - x_i ty)/(4 a^2) + s_i tz/(4 c)
    kr = 1.0 / (4.0 * a)
    p0 = kr * (tx - ty)      # FL: x=+a, y=+a
    p1 = kr * (-tx - ty)     # FR: x=+a, y=-a
    p2 = -p0                 # RR
    p3 = -p1                 # RL
    span = f_max - f_min
    rp_hi = abs(p0) if abs(p0) > abs(p1) else abs(p1)
    rp_lo = -rp_hi  # the roll/pitch parts are symmetric about zero
    if rp_hi - rp_lo > span:
        scale = span / (rp_hi - rp_lo)
        p0, p1, p2, p3 = p0 * scale, p1 * scale, p2 * scale, p3 * scale
        rp_hi, rp_lo = rp_hi * scale, rp_lo * scale
    base = thrust * 0.25
    if base + rp_hi > f_max:
        base = f_max - rp_hi
    if base + rp_lo < f_min:
        base = f_min - rp_lo
    y = tz / (4.0 * c) if c > 0.0 else 0.0  # +y on FL, RR; -y on FR, RL
    f0, f1, f2, f3 = base + p0, base + p1, base + p2, base + p3
    if y != 0.0:
        # largest share k in [0, 1] of the yaw part that keeps every rotor in bounds
        k = 1.0
        for f, s in ((f0, y), (f1, -y), (f2, y), (f3, -y)):
            if s > 0.0 and f + s > f_max:
                k = min(k, max(0.0, (f_max - f) / s))
            elif s < 0.0 and f + s < f_min:
                k = min(k, max(0.0, (f_min - f) / s))
        y *= k
        f0, f1, f2, f3 = f0 + y, f1 - y, f2 + y, f3 - y
    # rounding can leave a rotor a hair outside its range
    return (f_min if f0 < f_min else f_max if f0 > f_max else f0,
            f_min if f1 < f_min else f_max if f1 > f_max else f1,
            f_min if f2 < f_min else f_max if f2 > f_max else f2,
            f_min if f3 < f_min else f_max if f3 > f_max else f3)


def _clamp(x: float, lim: float) -> float:
    return -lim if x < -lim else lim if x > lim else x


class Quadrotor:
    """Motor states and the onboard rate loop of one child quadrotor.

    Holds the rotor speeds (rad/s) and the rate integrator; everything else is passed in.
    """

    def __init__(self, params: QuadrotorParams) -> None:
        self.params = params
        self._a = params.arm_length / math.sqrt(2.0)
        self._c = params.moment_ratio
        self._kf = params.thrust_coefficient
        self._f_min = params.thrust_coefficient * params.min_rotor_speed**2
        self._f_max = params.max_rotor_thrust
        self._jx, self._jy, self._jz = params.inertia
        self.rotor_speeds = [0.0, 0.0, 0.0, 0.0]
        self.rotor_commands = [0.0, 0.0, 0.0, 0.0]
        self._integral = [0.0, 0.0, 0.0]
        self._lag_alpha = 0.0
        self._lag_dt = -1.0

    def reset(self, rotor_speed: float = 0.0) -> None:
        """All rotors at ``rotor_speed`` (rad/s), integrator cleared."""
        self.rotor_speeds = [rotor_speed] * 4
        self.rotor_commands = [rotor_speed] * 4
        self._integral = [0.0, 0.0, 0.0]

    # --- inner loop -------------------------------------------------------------------
    def actuate(self, thrust: float, rate_des: tuple[float, float, float] | None,
                omega_b: tuple[float, float, float],
                dt: float) -> tuple[float, float, float, float]:
        """One physics step of the onboard loop and the motors; returns the wrench.

        With ``rate_des`` (rad/s, FLU) the body-rate PI loop computes the torque
        ``J (Kp e + Ki int e) + omega x J omega`` and the mixer turns it and the collective
        ``thrust`` (N) into rotor-speed commands; with ``None`` the commands set by
        :meth:`command_rotor_speeds` stand. Then the first-order motor lag advances by ``dt``
        (exact discretisation) and the collective thrust (N, +z_B) and body torque (N m) of the
        new rotor speeds are returned.
        """
        if rate_des is not None:
            p = self.params
            kp, ki, lim = p.rate_kp, p.rate_ki, p.rate_integral_limit
            wx, wy, wz = omega_b
            ex, ey, ez = rate_des[0] - wx, rate_des[1] - wy, rate_des[2] - wz
            ix, iy, iz = self._integral
            ix, iy, iz = _clamp(ix + ex * dt, lim), _clamp(iy + ey * dt, lim), _clamp(
                iz + ez * dt, lim)
            self._integral = [ix, iy, iz]
            jx, jy, jz = self._jx, self._jy, self._jz
            # gyroscopic term omega x (J omega)
            tx = jx * (kp[0] * ex + ki[0] * ix) + (jz - jy) * wy * wz
            ty = jy * (kp[1] * ey + ki[1] * iy) + (jx - jz) * wz * wx
            tz = jz * (kp[2] * ez + ki[2] * iz) + (jy - jx) * wx * wy
            f = _mix_scalar(self._a, self._c, self._f_min, self._f_max, thrust, tx, ty, tz)
            kf = self._kf
            self.rotor_commands = [math.sqrt(f[0] / kf), math.sqrt(f[1] / kf),
                                   math.sqrt(f[2] / kf), math.sqrt(f[3] / kf)]
        if dt != self._lag_dt:
            self._lag_alpha = 1.0 - math.exp(-dt / self.params.motor_time_constant)
            self._lag_dt = dt
        al = self._lag_alpha
        c0, c1, c2, c3 = self.rotor_commands
        w0, w1, w2, w3 = self.rotor_speeds
        w0 += al * (c0 - w0)
        w1 += al * (c1 - w1)
        w2 += al * (c2 - w2)
        w3 += al * (c3 - w3)
        self.rotor_speeds = [w0, w1, w2, w3]
        return self.wrench()

    def command_rotor_speeds(self, speeds: tuple[float, ...]) -> None:
        """Direct rotor-speed commands (rad/s), clipped to the rotor's range."""
        lo, hi = self.params.min_rotor_speed, self.params.max_rotor_speed
        self.rotor_commands = [min(max(float(s), lo), hi) for s in speeds]

    def wrench(self) -> tuple[float, float, float, float]:
        """Collective thrust (N) and body torque (N m) of the current rotor speeds."""
        kf = self._kf
        w0, w1, w2, w3 = self.rotor_speeds
        f0, f1, f2, f3 = kf * w0 * w0, kf * w1 * w1, kf * w2 * w2, kf * w3 * w3
        a, c = self._a, self._c
        return (f0 + f1 + f2 + f3,
                a * (f0 - f1 - f2 + f3),
                a * (-f0 - f1 + f2 + f3),
                c * (f0 - f1 + f2 - f3))


def drag_acceleration(r: ArrayLike, v_rel: ArrayLike, drag: ArrayLike) -> FloatArray:
    """Rotor-drag acceleration ``-R D R^T v_rel`` (m/s^2, world) for air-relative ``v_rel``."""
    r = np.asarray(r, dtype=float)
    return -(r @ (np.asarray(drag, dtype=float) * (r.T @ np.asarray(v_rel, dtype=float))))


def state_derivative(params: QuadrotorParams, p: ArrayLike, v: ArrayLike, r: ArrayLike,
                     omega_b: ArrayLike, thrust: float, torque_b: ArrayLike,
                     wind: ArrayLike = (0.0, 0.0, 0.0)) -> tuple[FloatArray, ...]:
    """The paper's equation 1 with air-relative rotor drag.

    Returns ``(p', v', R', omega')`` for position ``p`` (m, W), velocity ``v`` (m/s, W),
    attitude ``R`` (R_WB), body rates ``omega_b`` (rad/s), collective ``thrust`` (N) and body
    torque (N m). The simulator applies the same forces through PyBullet.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(omega_b, dtype=float)
    j = np.asarray(params.inertia, dtype=float)
    v_dot = (np.array([0.0, 0.0, -GRAVITY]) + (thrust / params.mass) * r[:, 2]
             + drag_acceleration(r, v - np.asarray(wind, dtype=float), params.rotor_drag))
    r_dot = r @ hat(w)
    w_dot = (np.asarray(torque_b, dtype=float) - np.cross(w, j * w)) / j
    return v.copy(), v_dot, r_dot, w_dot


def steady_flight_attitude(params: QuadrotorParams, velocity: ArrayLike, acceleration: ArrayLike,
                           heading: float, wind: ArrayLike = (0.0, 0.0, 0.0)
                           ) -> tuple[FloatArray, float]:
    """Attitude ``R_WB`` and collective thrust (N) that hold ``acceleration`` (m/s^2, W) at
    ``velocity`` (m/s, W) against gravity and rotor drag, nose towards ``heading`` (rad).

    The drag depends on the attitude, so the thrust direction is found by fixed-point
    iteration (it converges in a few steps for drag coefficients below about 1/s).
    """
    v_rel = np.asarray(velocity, dtype=float) - np.asarray(wind, dtype=float)
    a_need = np.asarray(acceleration, dtype=float) + np.array([0.0, 0.0, GRAVITY])
    x_c = np.array([math.cos(heading), math.sin(heading), 0.0])
    r = np.eye(3)
    a_des = a_need
    for _ in range(8):
        a_des = a_need - drag_acceleration(r, v_rel, params.rotor_drag)
        z = a_des / np.linalg.norm(a_des)
        y = np.cross(z, x_c)
        y /= np.linalg.norm(y)
        r = np.column_stack([np.cross(y, z), y, z])
    return r, params.mass * float(np.linalg.norm(a_des))
