"""The comparison tracking law: a PX4-style cascaded PID (``controller="pid"``).

Position P with velocity feed-forward, a velocity PID, the thrust vector, an attitude P and
body rates, with PX4's multicopter default gains; no acceleration or drag feed-forward.
:mod:`.control` holds the SE(3) laws the reference flies and the controller registry.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aerial_recovery_env.config import GRAVITY

from .control import Z_W, Command, Reference

FloatArray = NDArray[np.float64]


def _unit(v: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


def _vee(m: FloatArray) -> FloatArray:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    # np.cross costs ~15 us on 3-vectors; the controller takes a dozen a step
    return np.array(_cross3(a, b))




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


def _cross3(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
