"""Rotation helpers. Plain NumPy, no PyBullet.

Conventions (``docs/design.md``, "Frames and units"): quaternions are scalar-last
``(x, y, z, w)`` as PyBullet and SciPy use; ``R_AB`` maps vectors in frame B to frame A,
so ``v_A = R_AB @ v_B``. Euler angles are the aerospace Z-Y-X sequence (yaw ``psi`` about
z, then pitch ``theta`` about the new y, then roll ``phi`` about the new x), in radians.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def hat(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix ``[v]x`` such that ``hat(a) @ b == cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(m: ArrayLike) -> FloatArray:
    """Inverse of :func:`hat` for a skew-symmetric 3x3 matrix."""
    m = np.asarray(m, dtype=float)
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def quat_to_rot(q: ArrayLike) -> FloatArray:
    """Rotation matrix of a unit quaternion ``(x, y, z, w)``; shape (3, 3)."""
    # Python floats in (the same IEEE arithmetic as NumPy scalars, several times faster)
    return np.array(quat_to_rot_rows(*np.asarray(q, dtype=float).tolist())).reshape(3, 3)


def quat_to_rot_rows(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """Row-major entries of the rotation matrix of ``(x, y, z, w)`` as 9 Python floats.

    The physics hot path uses this form: nine float products are far cheaper than building
    a NumPy array at 500 Hz per environment.
    """
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )


def rot_to_quat(r: ArrayLike) -> FloatArray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return qa if qa[3] >= 0.0 else -qa


def euler_to_rot(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``R_WB`` of Z-Y-X Euler angles (rad): ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of Z-Y-X Euler angles (rad), same rotation as
    :func:`euler_to_rot`."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def rot_to_euler(r: ArrayLike) -> FloatArray:
    """Z-Y-X Euler angles ``(roll, pitch, yaw)`` in rad of a rotation matrix."""
    m = np.asarray(r, dtype=float)
    pitch = -math.asin(max(-1.0, min(1.0, m[2, 0])))
    roll = math.atan2(m[2, 1], m[2, 2])
    yaw = math.atan2(m[1, 0], m[0, 0])
    return np.array([roll, pitch, yaw])


def axis_angle_to_rot(rotvec: ArrayLike) -> FloatArray:
    """Rodrigues' formula: rotation of ``|rotvec|`` rad about ``rotvec``."""
    v = np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3) + hat(v)
    k = hat(v / angle)
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def quat_turned(q: tuple[float, float, float, float], omega_w: ArrayLike,
                t: float) -> tuple[float, float, float, float]:
    """The quaternion ``(x, y, z, w)`` after turning at the constant angular velocity
    ``omega_w`` (rad/s, W) for ``t`` seconds: ``exp(omega t) q``."""
    wx, wy, wz = (float(c) for c in omega_w)
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    if rate * t < 1e-15:
        return tuple(float(c) for c in q)
    s = math.sin(0.5 * rate * t) / rate
    ux, uy, uz, uw = wx * s, wy * s, wz * s, math.cos(0.5 * rate * t)
    qx, qy, qz, qw = (float(c) for c in q)
    return (uw * qx + ux * qw + uy * qz - uz * qy, uw * qy - ux * qz + uy * qw + uz * qx,
            uw * qz + ux * qy - uy * qx + uz * qw, uw * qw - ux * qx - uy * qy - uz * qz)
