"""The air: steady wind, Dryden turbulence, the mother's airflow over the platform and
ground effect. Plain NumPy, no PyBullet (the formulas the physics step evaluates are
compiled, in :mod:`.flight`).

**Dryden turbulence** (MIL-F-8785C, section 3.7; the same forms are in MIL-HDBK-1797): three
independent gust components in the mean-wind-aligned axes (u along the mean relative flow,
v across it, w vertical), with the one-sided spectra (rad/s, unit-variance white noise in)

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2
    Phi_w likewise with sigma_w, L_w,

each of which integrates to sigma^2 over 0 < w < inf. Low-altitude model (h < 1000 ft):
``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` (h and L in ft, h at least 10 ft),
``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``, with the
wind speed at 20 ft ``W20`` = 15 / 30 / 45 knots for light / moderate / severe turbulence.
``V`` is the airspeed of the formation through the frozen field (Taylor's hypothesis): the
mother's nominal ground speed minus the steady wind, at least ``MIN_AIRSPEED``. The shaping
filters are discretised exactly (the sampled process has exactly the continuous process's
variance and autocorrelation) and driven by the episode's generator. One gust time series is
sampled along the formation's path: the child, within a few metres of the mother while it
lands, meets the same gust (``L_u``, ``L_v`` are about 55 m at 8 m altitude; ``L_w = h`` is
comparable to the separation, so this overstates the vertical correlation between the two).

**The mother's airflow** (our model; enabled by ``wake_speed > 0``): a downward flow over
the platform, the inflow that the mother's lift rotors (hover) or the circulation of her wing
(circling) draw from the air above her. Its form is the axial induced velocity upstream of an
actuator disc, ``v(h) = v0 (1 - h / sqrt(h^2 + R^2))`` (momentum / vortex-cylinder theory,
e.g. Leishman, *Principles of Helicopter Aerodynamics*, 2nd ed., ch. 2-3), times a Gaussian
footprint ``exp(-(r / R)^2)`` in the horizontal distance r from the platform centre, with
``R = platform_size / 2`` and ``v0 = wake_speed`` at the surface. Magnitudes are assumptions
(hover 1.2 m/s, circling 0.3 m/s, documented in the scenario table), not measurements.

**Ground effect** (enabled by ``ground_effect``): Cheeseman and Bennett (1955), thrust ratio
``1 / (1 - (R_rotor / (4 z))^2)`` at rotor height z over the surface below (the platform
when over it, else the ground), z held above ``R_rotor / 2`` where the formula leaves its
range (ratio at most 4/3).

**Axial inflow** (``inflow_thrust_gain`` kappa): thrust falls with the air's velocity down
through the rotor discs relative to the vehicle: ``T = T0 (1 - kappa V_c / v_h)``, where V_c
is the vertical air-relative velocity (climb rate through the air) projected on the body z
axis and v_h the hover induced velocity. Only the vertical part counts: the edgewise flow of
forward flight (and its translational lift) is what the paper's thrust and rotor-drag model
already stands for, and the hover linearisation does not hold for it (projecting the 11.5 m/s
airspeed on a disc tilted 30 deg would halve the thrust, which no real rotor does). A
blade-element-momentum linearisation about hover gives kappa of about 0.4 for a small rotor
(solidity 0.1, lift slope 5.7/rad). The paper's model has no such term (its rotor drag has
D_z = 0), so the paper's scenarios keep kappa = 0; without it a vertical gust or the
downwash would not act on the child at all.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm, solve_discrete_lyapunov

from .config import TURBULENCE_LEVELS
from .flight import downwash, ground_effect_ratio  # noqa: F401  (part of this module's API)

FloatArray = NDArray[np.float64]

W20_KNOTS = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
"""Wind speed at 20 ft (knots) for each intensity, MIL-F-8785C low-altitude model."""
KNOT = 0.514444
FOOT = 0.3048
MIN_AIRSPEED = 1.0
"""Floor (m/s) on the airspeed through the frozen field (hover in calm air)."""
AIR_DENSITY = 1.225


def dryden_parameters(level: str, altitude: float) -> tuple[FloatArray, FloatArray]:
    """(sigma_u, sigma_v, sigma_w) in m/s and (L_u, L_v, L_w) in m at ``altitude`` (m)."""
    if level not in W20_KNOTS:
        raise ValueError(f"unknown turbulence level {level!r}; choose one of "
                         f"{', '.join(TURBULENCE_LEVELS)}")
    h = max(altitude / FOOT, 10.0)
    k = 0.177 + 0.000823 * h
    l_w = h
    l_uv = h / k**1.2
    sigma_w = 0.1 * W20_KNOTS[level] * KNOT
    sigma_uv = sigma_w / k**0.4
    return (np.array([sigma_uv, sigma_uv, sigma_w]),
            np.array([l_uv, l_uv, l_w]) * FOOT)


def dryden_psd(omega: FloatArray, sigma: float, length: float, airspeed: float,
               longitudinal: bool) -> FloatArray:
    """One-sided Dryden spectrum (m^2/s^2 per rad/s) of one component."""
    x = length * np.asarray(omega) / airspeed
    if longitudinal:
        return sigma**2 * 2.0 * length / (math.pi * airspeed) / (1.0 + x**2)
    return sigma**2 * length / (math.pi * airspeed) * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2


def _discretise(a: FloatArray, b: FloatArray, q: float, dt: float) -> tuple[FloatArray,
                                                                          FloatArray]:
    """Exact discretisation of dx = A x dt + B dW (white noise of intensity ``q``):
    transition and the Cholesky factor of the per-step noise covariance (Van Loan)."""
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = q * b @ b.T
    m[n:, n:] = a.T
    e = expm(m * dt)
    phi = e[n:, n:].T
    cov = phi @ e[:n, n:]
    cov = 0.5 * (cov + cov.T)
    return phi, np.linalg.cholesky(cov + 1e-15 * np.eye(n))


class DrydenTurbulence:
    """Three-component Dryden gusts (m/s) in W, one sample per ``dt``.

    ``heading`` (rad) orients the u axis (the mean relative flow) in the horizontal plane.
    """

    def __init__(self, level: str, altitude: float, airspeed: float, heading: float,
                 dt: float, rng: np.random.Generator) -> None:
        self.level = level
        self.sigma, self.length = dryden_parameters(level, altitude)
        self.airspeed = max(float(airspeed), MIN_AIRSPEED)
        self.dt = dt
        self.rng = rng
        self.c, self.s = math.cos(heading), math.sin(heading)
        self.enabled = level != "none"
        v = self.airspeed
        # u: first order, x' = -x/T + sqrt(2 sigma^2 / T) xi, T = L/V (variance sigma^2)
        t_u = self.length[0] / v
        self._phi_u = math.exp(-dt / t_u)
        self._q_u = self.sigma[0] * math.sqrt(1.0 - self._phi_u**2)
        # v, w: H(s) = K (1 + sqrt3 T s) / (1 + T s)^2, T = L/V, K = sigma sqrt(L/(pi V)),
        # for one-sided unit white noise; as a two-sided process of intensity pi
        self._lat = []
        for i in (1, 2):
            t = self.length[i] / v
            k = self.sigma[i] * math.sqrt(self.length[i] / (math.pi * v))
            # controllable canonical form of (K/T^2)(1 + sqrt3 T s) / (s^2 + 2 s/T + 1/T^2)
            a = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
            b = np.array([[0.0], [1.0]])
            c = np.array([k / t**2, k * math.sqrt(3.0) / t])
            phi, chol = _discretise(a, b, math.pi, dt)
            self._lat.append((phi, chol, c))
        self.reset_state()

    def reset_state(self) -> None:
        """Draw the initial state from the stationary distribution."""
        rng = self.rng
        self._u = self.sigma[0] * float(rng.standard_normal()) if self.enabled else 0.0
        self._x = [self._stationary_draw(phi, chol) for phi, chol, _ in self._lat]
        self.gust = self._output()

    def _stationary_draw(self, phi: FloatArray, chol: FloatArray) -> FloatArray:
        """A state drawn from the stationary covariance P = phi P phi^T + Q."""
        if not self.enabled:
            return np.zeros(2)
        p = solve_discrete_lyapunov(phi, chol @ chol.T)
        return np.linalg.cholesky(p + 1e-15 * np.eye(2)) @ self.rng.standard_normal(2)

    def _output(self) -> FloatArray:
        u = self._u
        (c0, c1), (d0, d1) = self._lat[0][2].tolist(), self._lat[1][2].tolist()
        (x0, x1), (y0, y1) = self._x[0].tolist(), self._x[1].tolist()
        # the products written out (as BLAS sums them without fused multiply-adds): the
        # same numbers on every machine, and in the batched step (:mod:`.batch_step`)
        v = c0 * x0 + c1 * x1
        w = d0 * y0 + d1 * y1
        # (u, v) in the flow axes -> W
        return np.array([self.c * u - self.s * v, self.s * u + self.c * v, w])

    def step(self) -> FloatArray:
        """Advance one ``dt``; the gust (m/s, W) now."""
        if not self.enabled:
            return self.gust
        rng = self.rng
        self._u = self._phi_u * self._u + self._q_u * float(rng.standard_normal())
        for i, (phi, chol, _) in enumerate(self._lat):
            (p00, p01), (p10, p11) = phi.tolist()
            (l00, l01), (l10, l11) = chol.tolist()
            x0, x1 = self._x[i].tolist()
            z0, z1 = rng.standard_normal(2).tolist()
            self._x[i] = np.array([(p00 * x0 + p01 * x1) + (l00 * z0 + l01 * z1),
                                   (p10 * x0 + p11 * x1) + (l10 * z0 + l11 * z1)])
        self.gust = self._output()
        return self.gust

    def packed(self) -> list[float]:
        """The filter's constants and state as :mod:`.batch_step` steps them: phi_u, q_u,
        then for v and w phi (2 x 2, row-major), the noise factor (2 x 2) and the output
        row (2), the flow axes' cos and sin, then u, x_v (2), x_w (2) and the gust (3)."""
        out = [self._phi_u, self._q_u]
        for phi, chol, c in self._lat:
            out += phi.ravel().tolist() + chol.ravel().tolist() + c.tolist()
        return out + [self.c, self.s, self._u, *self._x[0].tolist(), *self._x[1].tolist(),
                      *self.gust.tolist()]

    def unpack_state(self, u: float, x_v: list[float], x_w: list[float],
                     gust: list[float]) -> None:
        """The state :meth:`packed` ends with, taken back (after :mod:`.batch` stepped it)."""
        self._u = u
        self._x = [np.array(x_v), np.array(x_w)]
        self.gust = np.array(gust)

    def flow_axes(self, gust_w: FloatArray) -> FloatArray:
        """(u, v, w) of a W-frame gust, for tests."""
        g = np.asarray(gust_w)
        return np.array([self.c * g[0] + self.s * g[1], -self.s * g[0] + self.c * g[1], g[2]])


def hover_induced_velocity(mass: float, rotor_radius: float, rotors: int = 4,
                           gravity: float = 9.81) -> float:
    """Momentum-theory induced velocity (m/s) of the rotors in hover."""
    area = rotors * math.pi * rotor_radius**2
    return math.sqrt(mass * gravity / (2.0 * AIR_DENSITY * area))


class AirModel:
    """Everything the air does in one episode: steady wind, gusts, the mother's gust response,
    and the constants the physics loop needs for downwash, ground effect and inflow.

    ``step()`` once per control step advances the gusts and the mother's displacement and
    returns the wind (m/s, W) for that step.
    """

    def __init__(self, scenario: Any, child: Any, rng: np.random.Generator,
                 nominal_velocity: FloatArray, altitude: float, dt: float) -> None:
        sc = scenario
        self.dt = dt
        self.steady = (np.asarray(sc.wind_velocity, dtype=float)
                       + sc.wind_speed * np.array([math.cos(sc.wind_direction),
                                                   math.sin(sc.wind_direction), 0.0]))
        rel = np.asarray(nominal_velocity, dtype=float)[:2] - self.steady[:2]
        airspeed = float(np.hypot(*rel))
        heading = math.atan2(-rel[1], -rel[0]) if airspeed > 1e-6 else 0.0
        self.turbulence = DrydenTurbulence(sc.turbulence, altitude, airspeed, heading, dt, rng)
        self.wake_speed = float(sc.wake_speed)
        self.wake_radius = 0.5 * sc.platform_size
        self.ground_effect = bool(sc.ground_effect)
        self.rotor_radius = float(child.rotor_radius)
        self.kappa = float(sc.inflow_thrust_gain)
        self.v_h = hover_induced_velocity(child.mass, child.rotor_radius)
        self.local = self.wake_speed > 0.0 or self.ground_effect or self.kappa > 0.0
        """Whether the physics loop must evaluate position-dependent air effects."""
        c_h, c_v = sc.mother_gust_response
        self.response = np.array([c_h, c_h, c_v])
        self.mother_moves = bool(np.any(self.response > 0.0)) and self.turbulence.enabled
        self.omega = float(sc.mother_autopilot_bandwidth)
        self.zeta = 0.8
        self.offset = np.zeros(3)
        self.offset_rate = np.zeros(3)
        self.offset_acc = np.zeros(3)
        self.wind = self.steady + self.turbulence.gust

    def step(self) -> FloatArray:
        gust = self.turbulence.step()
        self.wind = self.steady + gust
        if self.mother_moves:
            # her airframe is pushed by the gust relative to her own motion; her autopilot
            # pulls her back to the path (semi-implicit Euler, stable at these rates)
            w, z, c = self.omega, self.zeta, self.response
            acc = c * (gust - self.offset_rate) - w * w * self.offset \
                - 2.0 * z * w * self.offset_rate
            self.offset_rate = self.offset_rate + acc * self.dt
            self.offset = self.offset + self.offset_rate * self.dt
            self.offset_acc = acc
        return self.wind

    def constants(self, out: FloatArray, platform_size: float) -> None:
        """Write the physics step's air constants to ``out`` (layout
        :data:`aerial_recovery_env.flight.AIRC_SIZE`)."""
        out[:] = (1.0 if self.local else 0.0, self.wake_speed, self.wake_radius,
                  1.0 if self.ground_effect else 0.0, self.rotor_radius, self.kappa, self.v_h,
                  0.5 * platform_size)

