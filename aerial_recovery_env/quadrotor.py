"""The child quadrotor's dynamics: actuation, onboard inner loop and force model, in one place.

Plain Python/NumPy, no PyBullet (the simulator module integrates what this module computes).

* rotor geometry and the allocation matrix (collective thrust and body torques from the four
  rotor thrusts) and its inverse, the mixer, with saturation handling that keeps attitude
  authority (roll and pitch first, then collective, yaw last, as PX4's mixer does);
* the first-order motor lag and rotor saturation;
* the onboard body-rate PI controller, run at the physics rate (:class:`Quadrotor`);
* the force and torque model (design document, "The child"): thrust along body z, scaled by
  ground effect and axial inflow; rotor drag ``-m R D R^T v_rel`` on the velocity relative to
  the air, the mother's downwash included; gravity; the body torque of the rotors
  (:func:`body_wrench_w`, :class:`ChildDynamics`); and the rigid-body state derivative of the
  paper's equation 1 built on the same force function (:func:`state_derivative`), so the
  physics can be tested without the simulator.

The physics hot path (the function :meth:`ChildDynamics.control_step` returns) works on
Python floats: at 500 Hz per environment, tiny NumPy arrays cost more in call overhead than
the arithmetic they do.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import GRAVITY, QuadrotorParams
from .rotations import hat, quat_to_rot_rows
from .wind import downwash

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
        g0, g1, g2, g3 = f0 + y, f1 - y, f2 + y, f3 - y
        if (g0 > f_max or g1 > f_max or g2 > f_max or g3 > f_max
                or g0 < f_min or g1 < f_min or g2 < f_min or g3 < f_min):
            # largest share k in [0, 1] of the yaw part that keeps every rotor in bounds
            k = 1.0
            for f, s in ((f0, y), (f1, -y), (f2, y), (f3, -y)):
                if s > 0.0 and f + s > f_max:
                    k = min(k, max(0.0, (f_max - f) / s))
                elif s < 0.0 and f + s < f_min:
                    k = min(k, max(0.0, (f_min - f) / s))
            y *= k
            g0, g1, g2, g3 = f0 + y, f1 - y, f2 + y, f3 - y
        f0, f1, f2, f3 = g0, g1, g2, g3
    # rounding can leave a rotor a hair outside its range
    return (f_min if f0 < f_min else f_max if f0 > f_max else f0,
            f_min if f1 < f_min else f_max if f1 > f_max else f1,
            f_min if f2 < f_min else f_max if f2 > f_max else f2,
            f_min if f3 < f_min else f_max if f3 > f_max else f3)


class Quadrotor:
    """Motor states and the onboard rate loop of one child quadrotor.

    Holds the rotor speeds (rad/s) and the rate integrator; everything else is passed in.
    The rate loop and the mixer use ``params`` (the nominal vehicle, as the autopilot knows
    it); the motors respond with ``motor_time_constant`` and make thrust with
    ``rotor_gains`` times the nominal thrust coefficient (the vehicle flown, default the
    nominal one).
    """

    def __init__(self, params: QuadrotorParams, motor_time_constant: float | None = None,
                 rotor_gains: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
                 ) -> None:
        self.params = params
        self._a = params.arm_length / math.sqrt(2.0)
        self._c = params.moment_ratio
        self._kf = params.thrust_coefficient
        self._f_min = params.thrust_coefficient * params.min_rotor_speed**2
        self._f_max = params.max_rotor_thrust
        self._jx, self._jy, self._jz = params.inertia
        self._kp, self._ki = params.rate_kp, params.rate_ki
        self._ilim = params.rate_integral_limit
        self._tau = (params.motor_time_constant if motor_time_constant is None
                     else motor_time_constant)
        kf = params.thrust_coefficient
        self._kf_rotor = (kf * rotor_gains[0], kf * rotor_gains[1], kf * rotor_gains[2],
                          kf * rotor_gains[3])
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
            wx, wy, wz = omega_b
            ex, ey, ez = rate_des[0] - wx, rate_des[1] - wy, rate_des[2] - wz
            lim = self._ilim
            ix, iy, iz = self._integral
            # the integrator, clamped to +-lim (inline: this runs 500 times a second)
            ix, iy, iz = ix + ex * dt, iy + ey * dt, iz + ez * dt
            ix = -lim if ix < -lim else lim if ix > lim else ix
            iy = -lim if iy < -lim else lim if iy > lim else iy
            iz = -lim if iz < -lim else lim if iz > lim else iz
            self._integral = [ix, iy, iz]
            jx, jy, jz = self._jx, self._jy, self._jz
            kpx, kpy, kpz = self._kp
            kix, kiy, kiz = self._ki
            # gyroscopic term omega x (J omega)
            tx = jx * (kpx * ex + kix * ix) + (jz - jy) * wy * wz
            ty = jy * (kpy * ey + kiy * iy) + (jx - jz) * wz * wx
            tz = jz * (kpz * ez + kiz * iz) + (jy - jx) * wx * wy
            f = _mix_scalar(self._a, self._c, self._f_min, self._f_max, thrust, tx, ty, tz)
            kf, sqrt = self._kf, math.sqrt
            c0, c1, c2, c3 = (sqrt(f[0] / kf), sqrt(f[1] / kf), sqrt(f[2] / kf),
                              sqrt(f[3] / kf))
            self.rotor_commands = [c0, c1, c2, c3]
        else:
            c0, c1, c2, c3 = self.rotor_commands
        if dt != self._lag_dt:
            self._lag_alpha = 1.0 - math.exp(-dt / self._tau)
            self._lag_dt = dt
        al = self._lag_alpha
        w0, w1, w2, w3 = self.rotor_speeds
        w0 += al * (c0 - w0)
        w1 += al * (c1 - w1)
        w2 += al * (c2 - w2)
        w3 += al * (c3 - w3)
        self.rotor_speeds = [w0, w1, w2, w3]
        # the collective thrust and body torque of the new speeds
        k0, k1, k2, k3 = self._kf_rotor
        f0, f1, f2, f3 = k0 * w0 * w0, k1 * w1 * w1, k2 * w2 * w2, k3 * w3 * w3
        a, c = self._a, self._c
        return (f0 + f1 + f2 + f3,
                a * (f0 - f1 - f2 + f3),
                a * (-f0 - f1 + f2 + f3),
                c * (f0 - f1 + f2 - f3))

    def command_rotor_speeds(self, speeds: tuple[float, ...]) -> None:
        """Direct rotor-speed commands (rad/s), clipped to the rotor's range."""
        lo, hi = self.params.min_rotor_speed, self.params.max_rotor_speed
        self.rotor_commands = [min(max(float(s), lo), hi) for s in speeds]


class RateGyro:
    """What the autopilot's rate loop reads instead of the true body rate: the true rate plus
    a bias (a random walk from a random start) plus white noise, through a first-order
    low-pass at ``cutoff`` Hz (exact discretisation), once per physics step of ``dt``.

    White noise of density ``noise_density`` sampled at 1/dt has the per-sample std
    ``noise_density / sqrt(dt)``; the bias walks by ``bias_walk sqrt(dt)`` per step. The
    noise for a control step is drawn in one block (:meth:`draw`).
    """

    def __init__(self, noise_density: float, bias: float, bias_walk: float, cutoff: float,
                 dt: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.sigma = noise_density / math.sqrt(dt)
        self.walk = bias_walk * math.sqrt(dt)
        self.bias = (bias * rng.standard_normal(3)).tolist()
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * dt) if cutoff > 0.0 else 1.0
        self.filtered: list[float] | None = None
        self._block: list[list[float]] = []

    @classmethod
    def of(cls, sc: Any, dt: float, rng: np.random.Generator) -> RateGyro | None:
        """The scenario's gyro (None when it sets none: the loop reads the true rate)."""
        if (sc.gyro_noise_density > 0.0 or sc.gyro_bias > 0.0 or sc.gyro_bias_walk > 0.0
                or sc.gyro_cutoff > 0.0):
            return cls(sc.gyro_noise_density, sc.gyro_bias, sc.gyro_bias_walk, sc.gyro_cutoff,
                       dt, rng)
        return None

    def draw(self, substeps: int) -> None:
        """The noise (and bias steps) of the next ``substeps`` physics steps."""
        self._block = self.rng.standard_normal((substeps, 6)).tolist()

    def measure(self, k: int, omega_b: tuple[float, float, float]) -> tuple[float, float, float]:
        """The reading at physics step ``k`` of the block, true body rate ``omega_b``."""
        n = self._block[k]
        b, s, w = self.bias, self.sigma, self.walk
        b[0] += w * n[3]
        b[1] += w * n[4]
        b[2] += w * n[5]
        raw = (omega_b[0] + b[0] + s * n[0], omega_b[1] + b[1] + s * n[1],
               omega_b[2] + b[2] + s * n[2])
        f = self.filtered
        if f is None:
            self.filtered = list(raw)
        else:
            a = self.alpha
            f[0] += a * (raw[0] - f[0])
            f[1] += a * (raw[1] - f[1])
            f[2] += a * (raw[2] - f[2])
        y = self.filtered
        return (y[0], y[1], y[2])


class ChildDynamics:
    """The child's force and torque model for the physics loop.

    Composes the onboard rate loop and motors (:attr:`actuator`, a :class:`Quadrotor`), the
    air's effects at the child (wind, the mother's downwash, ground effect and axial inflow,
    from :class:`~aerial_recovery_env.wind.AirModel`) and :func:`body_wrench_w`. The simulator
    calls the function that :meth:`control_step` returns once per physics step with the
    child's state and applies the force and torque it gives.
    """

    def __init__(self, nominal: QuadrotorParams, plant: Any = None) -> None:
        self.gyro: RateGyro | None = None
        """The rate loop's gyro model (None: it reads the true body rate)."""
        self.set_plant(nominal, plant)

    def set_plant(self, nominal: QuadrotorParams, plant: Any = None) -> None:
        """The vehicle to fly: ``plant`` (a :class:`~aerial_recovery_env.plant.Plant`; None
        = the nominal vehicle itself) under an autopilot tuned for ``nominal``. Fresh motors
        and rate loop."""
        self.params = nominal if plant is None else plant.params
        """The flown vehicle's parameters (its mass and drag make the forces)."""
        if plant is None:
            self.actuator = Quadrotor(nominal)
        else:
            self.actuator = Quadrotor(nominal, plant.params.motor_time_constant,
                                      plant.rotor_gains)

    @property
    def rotor_speeds(self) -> list[float]:
        return self.actuator.rotor_speeds

    def control_step(self, thrust: float, rates: tuple[float, float, float] | None,
                     rotor_cmd: tuple[float, ...] | None, wind: tuple[float, float, float],
                     mother: Any, air: Any, platform_size: float, dt: float,
                     captured: bool, first_substep: int = 0) -> Callable[..., tuple | None]:
        """Set up one control step and return its physics-step function.

        ``thrust`` (N) and ``rates`` (rad/s) for the rate loop, or ``rotor_cmd`` (rad/s) for
        direct motor commands; ``wind`` (m/s, W) for this control step; ``mother`` the
        :class:`~aerial_recovery_env.mother.MotherState` at its start (her platform coasts at
        its velocity over the step). The returned ``substep(k, pos, quat, vel, angw)`` takes
        physics step ``k``'s child state (PyBullet's tuples: position, quaternion, velocity
        and angular velocity in W), runs the rate loop and motors for ``dt`` and returns
        ``(force_w, torque_w, rx, ry, h_over)``: the wrench to apply and the CoG relative to
        the platform centre (W x, y; height along her normal). While ``captured`` the motors
        still run but it returns None: nothing is applied. ``first_substep`` offsets ``k``
        when a control step is flown in pieces (a command arriving within it).
        """
        m = self.params.mass
        drag_force = (m * self.params.rotor_drag[0], m * self.params.rotor_drag[1],
                      m * self.params.rotor_drag[2])
        wnx, wny, wnz = wind
        weight = m * GRAVITY
        pp, zp, vp = mother.platform_position, mother.rotation[:, 2], mother.platform_velocity
        xp, yp = mother.rotation[:, 0], mother.rotation[:, 1]
        half_size = 0.5 * platform_size
        local_air = air.local
        quad = self.actuator
        if rotor_cmd is not None:
            quad.command_rotor_speeds(rotor_cmd)
        gyro = self.gyro if rates is not None else None

        def substep(k: int, pos: tuple, quat: tuple, vel: tuple, angw: tuple) -> tuple | None:
            r = quat_to_rot_rows(*quat)
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
            if rates is not None:
                wb = (r00 * angw[0] + r10 * angw[1] + r20 * angw[2],
                      r01 * angw[0] + r11 * angw[1] + r21 * angw[2],
                      r02 * angw[0] + r12 * angw[1] + r22 * angw[2])
                if gyro is not None:
                    wb = gyro.measure(k, wb)
            else:
                wb = angw
            tz_b, tqx, tqy, tqz = quad.actuate(thrust, rates, wb, dt)
            if captured:
                return None
            # the child relative to the platform centre (coasting over the control step),
            # for the air near the platform and for the contact checks
            tk = (k + first_substep) * dt
            rx = pos[0] - pp[0] - vp[0] * tk
            ry = pos[1] - pp[1] - vp[1] * tk
            rz = pos[2] - pp[2] - vp[2] * tk
            h_over = rx * zp[0] + ry * zp[1] + rz * zp[2]
            vrx, vry, vrz = vel[0] - wnx, vel[1] - wny, vel[2] - wnz
            if local_air:
                px = rx * xp[0] + ry * xp[1] + rz * xp[2]
                py = rx * yp[0] + ry * yp[1] + rz * yp[2]
                # downwash: the air moves down, so the child's air-relative velocity rises
                vrz += downwash(h_over, math.hypot(px, py), air.wake_speed, air.wake_radius)
                over = abs(px) <= half_size and abs(py) <= half_size and h_over > -0.2
                # axial inflow from vertical air motion only: the edgewise flow of forward
                # flight is in the paper's thrust and rotor-drag model already
                tz_b *= air.thrust_factor(h_over if over else pos[2], r22 * vrz)
            force, torque = body_wrench_w(r, tz_b, (tqx, tqy, tqz), (vrx, vry, vrz),
                                          drag_force, weight)
            return force, torque, rx, ry, h_over

        return substep


def drag_acceleration(r: ArrayLike, v_rel: ArrayLike, drag: ArrayLike) -> FloatArray:
    """Rotor-drag acceleration ``-R D R^T v_rel`` (m/s^2, world) for air-relative ``v_rel``."""
    r = np.asarray(r, dtype=float)
    return -(r @ (np.asarray(drag, dtype=float) * (r.T @ np.asarray(v_rel, dtype=float))))


def body_wrench_w(r: tuple[float, ...], thrust: float, torque_b: tuple[float, float, float],
                  v_rel: tuple[float, float, float], drag_force: tuple[float, float, float],
                  weight: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Total force (N) and torque (N m) on the child, both in W.

    The force is ``thrust`` (N) along body z, the rotor drag
    ``-sqrt(thrust / weight) R diag(drag_force) R^T v_rel`` (rotor drag is linear in the rotor
    speed, and ``drag_force`` is its value at hover; design document, "The child") and the
    ``weight`` (N); the torque is the rotors' ``torque_b`` (N m, body) turned to W.
    ``r`` is R_WB row by row (9 floats), ``v_rel`` the velocity relative to the air (m/s, W),
    ``drag_force`` the rotor-drag coefficients times the mass (N s/m, body axes). The one
    force model: the simulation and :func:`state_derivative` both call it.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    vrx, vry, vrz = v_rel
    # rotor drag grows with the rotor speed (blade flapping and induced drag, linear in it);
    # drag_force is the hover value, and the mean rotor speed over hover's is the square
    # root of the thrust over the weight: a stopped rotor has none
    scale = math.sqrt(thrust / weight) if thrust > 0.0 else 0.0
    dx, dy, dz = drag_force[0] * scale, drag_force[1] * scale, drag_force[2] * scale
    tqx, tqy, tqz = torque_b
    # rotor drag -m D R^T v_rel in the body frame, then everything to W
    fbx = -dx * (r00 * vrx + r10 * vry + r20 * vrz)
    fby = -dy * (r01 * vrx + r11 * vry + r21 * vrz)
    fbz = thrust - dz * (r02 * vrx + r12 * vry + r22 * vrz)
    return ((r00 * fbx + r01 * fby + r02 * fbz,
             r10 * fbx + r11 * fby + r12 * fbz,
             r20 * fbx + r21 * fby + r22 * fbz - weight),
            (r00 * tqx + r01 * tqy + r02 * tqz,
             r10 * tqx + r11 * tqy + r12 * tqz,
             r20 * tqx + r21 * tqy + r22 * tqz))


def state_derivative(params: QuadrotorParams, p: ArrayLike, v: ArrayLike, r: ArrayLike,
                     omega_b: ArrayLike, thrust: float, torque_b: ArrayLike,
                     wind: ArrayLike = (0.0, 0.0, 0.0)) -> tuple[FloatArray, ...]:
    """The paper's equation 1 with air-relative rotor drag.

    Returns ``(p', v', R', omega')`` for position ``p`` (m, W), velocity ``v`` (m/s, W),
    attitude ``R`` (R_WB), body rates ``omega_b`` (rad/s), collective ``thrust`` (N) and body
    torque (N m). The force is :func:`body_wrench_w`'s, the one the simulator applies.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(omega_b, dtype=float)
    j = np.asarray(params.inertia, dtype=float)
    v_rel = (v - np.asarray(wind, dtype=float)).tolist()
    m = params.mass
    force, _ = body_wrench_w(tuple(r.reshape(-1).tolist()), float(thrust), (0.0, 0.0, 0.0),
                             tuple(v_rel), tuple(m * d for d in params.rotor_drag),
                             m * GRAVITY)
    v_dot = np.asarray(force) / m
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
