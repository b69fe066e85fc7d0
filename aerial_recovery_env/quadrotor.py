"""The child quadrotor's dynamics: actuation, onboard inner loop and force model, in one place.

No PyBullet: the simulator module integrates what this module computes, or, in free
flight, the compiled step of :mod:`aerial_recovery_env.flight` integrates it itself.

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

The physics hot path is compiled (:mod:`aerial_recovery_env.flight`, the one implementation
of every formula above that runs per physics step); the classes here own its state arrays
and give the Python-level API.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import flight
from .actions import clip_rotor_speeds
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
    return np.array(flight.mix(params.arm_length / math.sqrt(2.0), params.moment_ratio,
                               params.thrust_coefficient * params.min_rotor_speed**2,
                               params.max_rotor_thrust, float(thrust), tx, ty, tz))


class Quadrotor:
    """Motor states and the onboard rate loop of one child quadrotor.

    Holds the rotor speeds (rad/s) and the rate integrator (in :attr:`act`, the array the
    compiled physics step updates); everything else is passed in. The rate loop and the
    mixer use ``params`` (the nominal vehicle, as the autopilot knows it); the motors respond
    with ``motor_time_constant`` and make thrust with ``rotor_gains`` times the nominal
    thrust coefficient (the vehicle flown, default the nominal one). :attr:`veh` holds the
    constants; ``flown`` (default ``params``) gives the mass, inertia and drag of the body.
    """

    def __init__(self, params: QuadrotorParams, motor_time_constant: float | None = None,
                 rotor_gains: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
                 flown: QuadrotorParams | None = None) -> None:
        self.params = params
        self._tau = (params.motor_time_constant if motor_time_constant is None
                     else motor_time_constant)
        body = params if flown is None else flown
        kf, m = params.thrust_coefficient, body.mass
        veh = np.zeros(flight.VEH_SIZE)
        veh[flight.V_A] = params.arm_length / math.sqrt(2.0)
        veh[flight.V_C] = params.moment_ratio
        veh[flight.V_FMIN] = kf * params.min_rotor_speed**2
        veh[flight.V_FMAX] = params.max_rotor_thrust
        veh[flight.V_KF] = kf
        veh[flight.V_JX:flight.V_JZ + 1] = params.inertia
        veh[flight.V_KPX:flight.V_KPZ + 1] = params.rate_kp
        veh[flight.V_KIX:flight.V_KIZ + 1] = params.rate_ki
        veh[flight.V_ILIM] = params.rate_integral_limit
        veh[flight.V_KF0:flight.V_KF3 + 1] = [kf * g for g in rotor_gains]
        veh[flight.V_MASS] = m
        veh[flight.V_DRX:flight.V_DRZ + 1] = [m * d for d in body.rotor_drag]
        veh[flight.V_WEIGHT] = m * GRAVITY
        veh[flight.V_IX:flight.V_IZ + 1] = body.inertia
        veh[flight.V_DT] = -1.0
        self.veh = veh
        self.act = np.zeros(flight.ACT_SIZE)

    @property
    def rotor_speeds(self) -> list[float]:
        """The four rotor speeds (rad/s): FL, FR, RR, RL."""
        return self.act[flight.A_SPEED:flight.A_SPEED + 4].tolist()

    @rotor_speeds.setter
    def rotor_speeds(self, speeds: ArrayLike) -> None:
        self.act[flight.A_SPEED:flight.A_SPEED + 4] = speeds

    @property
    def rotor_commands(self) -> list[float]:
        """The rotor-speed commands the motors follow (rad/s)."""
        return self.act[flight.A_CMD:flight.A_CMD + 4].tolist()

    def reset(self, rotor_speed: float = 0.0) -> None:
        """All rotors at ``rotor_speed`` (rad/s), integrator cleared."""
        self.act[:] = 0.0
        self.act[flight.A_SPEED:flight.A_CMD + 4] = rotor_speed

    def set_dt(self, dt: float) -> None:
        """The physics step (s) the motor lag and the integrator are discretised for."""
        if dt != self.veh[flight.V_DT]:
            self.veh[flight.V_LAG] = 1.0 - math.exp(-dt / self._tau)
            self.veh[flight.V_DT] = dt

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
        new rotor speeds are returned. (The physics loop runs the same compiled step,
        :func:`aerial_recovery_env.flight.actuate`.)
        """
        self.set_dt(dt)
        on = rate_des is not None
        rx, ry, rz = rate_des if on else (0.0, 0.0, 0.0)
        return flight.actuate(self.act, self.veh, float(thrust), on, rx, ry, rz,
                              *map(float, omega_b))

    def command_rotor_speeds(self, speeds: tuple[float, ...]) -> None:
        """Direct rotor-speed commands (rad/s), clipped to the rotor's range."""
        self.act[flight.A_CMD:flight.A_CMD + 4] = clip_rotor_speeds(speeds, self.params)


class RateGyro:
    """What the autopilot's rate loop reads instead of the true body rate: the true rate plus
    a bias (a random walk from a random start) plus white noise, through a first-order
    low-pass at ``cutoff`` Hz (exact discretisation), once per physics step of ``dt``.

    White noise of density ``noise_density`` sampled at 1/dt has the per-sample std
    ``noise_density / sqrt(dt)``; the bias walks by ``bias_walk sqrt(dt)`` per step. The
    noise for a control step is drawn in one block (:meth:`draw`). State and constants are
    arrays the compiled physics step updates (:func:`aerial_recovery_env.flight.gyro_measure`).
    """

    def __init__(self, noise_density: float, bias: float, bias_walk: float, cutoff: float,
                 dt: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.const = np.array([1.0, noise_density / math.sqrt(dt), bias_walk * math.sqrt(dt),
                               1.0 - math.exp(-2.0 * math.pi * cutoff * dt) if cutoff > 0.0
                               else 1.0])
        self.state = np.zeros(flight.GYRO_SIZE)
        self.state[flight.G_BIAS:flight.G_BIAS + 3] = bias * rng.standard_normal(3)
        self.block = np.zeros((1, 6))

    @property
    def bias(self) -> list[float]:
        return self.state[flight.G_BIAS:flight.G_BIAS + 3].tolist()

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
        self.block = self.rng.standard_normal((substeps, 6))

    def measure(self, k: int, omega_b: tuple[float, float, float]) -> tuple[float, float, float]:
        """The reading at physics step ``k`` of the block, true body rate ``omega_b``."""
        return flight.gyro_measure(self.state, self.const, self.block[k], *map(float, omega_b))


_NO_GYRO = (np.zeros(flight.GYRO_SIZE), np.zeros(flight.GYROC_SIZE), np.zeros((1, 6)))


class ChildDynamics:
    """The child's force and torque model for the physics loop.

    Composes the onboard rate loop and motors (:attr:`actuator`, a :class:`Quadrotor`), the
    gyro (:attr:`gyro`), the air's effects at the child (wind, the mother's downwash, ground
    effect and axial inflow, from :class:`~aerial_recovery_env.wind.AirModel`) and the force
    model, all run by the compiled physics step of :mod:`aerial_recovery_env.flight`. Per
    control step, :meth:`control_step` sets it up; then either the simulator calls the
    function it returns once per physics step and applies the force and torque it gives, or
    :meth:`fly` integrates free flight itself.
    """

    def __init__(self, nominal: QuadrotorParams, plant: Any = None) -> None:
        self.gyro: RateGyro | None = None
        """The rate loop's gyro model (None: it reads the true body rate)."""
        self._step = np.zeros(flight.STEP_SIZE)
        self._out = np.zeros(flight.OUT_SIZE)
        self._body = np.zeros(flight.BODY_SIZE)
        self._airc = np.zeros(flight.AIRC_SIZE)
        self._captured = False
        self._cmds = np.zeros((1, 4))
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
                                      plant.rotor_gains, flown=plant.params)

    @property
    def rotor_speeds(self) -> list[float]:
        return self.actuator.rotor_speeds

    def control_step(self, cmds: np.ndarray, rates_on: bool, wind: tuple[float, float, float],
                     mother: Any, air: Any, platform_size: float, dt: float,
                     captured: bool) -> Callable[..., tuple | None]:
        """Set up one control step and return its physics-step function.

        ``cmds`` has one row per physics step: with ``rates_on`` (the ``ctbr`` interface)
        the collective thrust (N) and the body-rate setpoint (rad/s) for the rate loop, else
        the four rotor-speed commands (rad/s, within the rotor's range); ``wind`` (m/s, W)
        for this control step; ``mother`` the :class:`~aerial_recovery_env.mother.MotherState`
        at its start (her platform coasts at its velocity over the step). The returned
        ``substep(k, pos, quat, vel, angw)`` takes physics step ``k``'s child state
        (PyBullet's tuples: position, quaternion, velocity and angular velocity in W), runs
        the rate loop and motors for ``dt`` and returns ``(force_w, torque_w, rx, ry,
        h_over)``: the wrench to apply and the CoG relative to the platform centre (W x, y;
        height along her normal). While ``captured`` the motors still run but it returns
        None: nothing is applied.
        """
        quad = self.actuator
        quad.set_dt(dt)
        st = self._step
        st[flight.S_RATES_ON] = 1.0 if rates_on else 0.0
        st[flight.S_WX:flight.S_WZ + 1] = wind
        st[flight.S_PX:flight.S_PZ + 1] = mother.platform_position
        st[flight.S_VX:flight.S_VZ + 1] = mother.platform_velocity
        st[flight.S_XX:flight.S_ZZ + 1] = mother.rotation.T.reshape(-1)
        air.constants(self._airc, platform_size)
        self._captured = captured
        self._cmds = cmds
        gstate, gconst, noise = self._gyro_arrays()
        body, out, act, veh, airc = self._body, self._out, quad.act, quad.veh, self._airc
        step_wrench = flight.wrench

        def substep(k: int, pos: tuple, quat: tuple, vel: tuple, angw: tuple) -> tuple | None:
            body[0:3], body[3:7], body[7:10], body[10:13] = pos, quat, vel, angw
            step_wrench(k, body, act, veh, gstate, gconst, noise, airc, st, cmds, out)
            if captured:
                return None
            o = out.tolist()
            return (o[0], o[1], o[2]), (o[3], o[4], o[5]), o[6], o[7], o[8]

        return substep

    def _gyro_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gyro's state, constants and noise block for the compiled step (zeros, and
        switched off, without a gyro)."""
        g = self.gyro
        return (g.state, g.const, g.block) if g is not None else _NO_GYRO

    def fly(self, count: int, pos: tuple, quat: tuple, vel: tuple, angw: tuple,
            zone: np.ndarray) -> tuple[np.ndarray, float, int]:
        """Free flight of the control step set up by :meth:`control_step`: up to ``count``
        physics steps from the given state (PyBullet's tuples), integrated by
        :func:`aerial_recovery_env.flight.fly`, stopping before the first in which contact
        is possible (``zone``, :class:`~aerial_recovery_env.outcome.ContactZone`'s array).
        Returns the state then (13 floats: position, quaternion, velocity, angular velocity
        in W), the highest height a physics step started at, and how many it flew."""
        if self._captured:
            raise RuntimeError("a captured child rides on the constraint; it does not fly")
        body, quad = self._body, self.actuator
        body[0:3], body[3:7], body[7:10], body[10:13] = pos, quat, vel, angw
        gstate, gconst, noise = self._gyro_arrays()
        flown, top = flight.fly(count, body, quad.act, quad.veh, gstate, gconst, noise,
                                self._airc, self._step, self._cmds, self._out, zone)
        return body, top, flown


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
    fx, fy, fz, tx, ty, tz = flight.body_wrench(*map(float, r), float(thrust),
                                                *map(float, torque_b), *map(float, v_rel),
                                                *map(float, drag_force), float(weight))
    return (fx, fy, fz), (tx, ty, tz)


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
