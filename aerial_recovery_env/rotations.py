"""Rotation helpers. NumPy, and one compiled kernel (:func:`euler_frame`); no PyBullet.

Conventions (``docs/design.md``, "Frames and units"): quaternions are scalar-last
``(x, y, z, w)`` as PyBullet and SciPy use; ``R_AB`` maps vectors in frame B to frame A,
so ``v_A = R_AB @ v_B``. Euler angles are the aerospace Z-Y-X sequence (yaw ``psi`` about
z, then pitch ``theta`` about the new y, then roll ``phi`` about the new x), in radians.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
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
    out = np.empty(FRAME_SIZE)
    euler_frame_into(float(roll), float(pitch), float(yaw), 0.0, 0.0, 0.0, 0.0, _ZERO3,
                     _ZERO3, out)
    return out[:9].reshape(3, 3)


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of Z-Y-X Euler angles (rad), same rotation as
    :func:`euler_to_rot`."""
    out = np.empty(FRAME_SIZE)
    euler_frame_into(float(roll), float(pitch), float(yaw), 0.0, 0.0, 0.0, 0.0, _ZERO3,
                     _ZERO3, out)
    return frame_quaternion(out)


def frame_quaternion(frame: FloatArray) -> tuple[float, float, float, float]:
    """The quaternion ``(x, y, z, w)`` of an :func:`euler_frame` output, as floats."""
    x, y, z, w = frame[9:13].tolist()
    return x, y, z, w


FRAME_SIZE = 22
"""Length of :func:`euler_frame`'s output: R (9, row-major), quaternion (4), angular
velocity (3), the point's position (3) and velocity (3)."""
_ZERO3 = np.zeros(3)


def euler_frame(roll: float, pitch: float, yaw: float, roll_rate: float, pitch_rate: float,
                yaw_rate: float, offset: float, position: FloatArray, velocity: FloatArray
                ) -> FloatArray:
    """A body's frame from Z-Y-X Euler angles (rad) and their rates (rad/s) in one compiled
    call (the mother's, every control step): ``R_WB``, its quaternion, the angular velocity
    in W (``yaw' z_W + pitch' (Rz y_W) + roll' x_B``) and, for the body's origin at
    ``position`` moving at ``velocity`` (W), the point ``offset`` (m) along its z axis and
    that point's velocity; laid out as :data:`FRAME_SIZE` says."""
    out = np.empty(FRAME_SIZE)
    euler_frame_into(float(roll), float(pitch), float(yaw), float(roll_rate),
                     float(pitch_rate), float(yaw_rate), float(offset),
                     np.asarray(position, dtype=float), np.asarray(velocity, dtype=float), out)
    return out


@njit(cache=True)
def euler_frame_into(roll: float, pitch: float, yaw: float, roll_rate: float,
                     pitch_rate: float, yaw_rate: float, offset: float,
                     position: FloatArray, velocity: FloatArray, out: FloatArray) -> None:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[0], out[1], out[2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    out[3], out[4], out[5] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    out[6], out[7], out[8] = -sp, cp * sr, cp * cr
    hcr, hsr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    hcp, hsp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    hcy, hsy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    out[9] = hsr * hcp * hcy - hcr * hsp * hsy
    out[10] = hcr * hsp * hcy + hsr * hcp * hsy
    out[11] = hcr * hcp * hsy - hsr * hsp * hcy
    out[12] = hcr * hcp * hcy + hsr * hsp * hsy
    wx = -pitch_rate * sy + roll_rate * cy * cp
    wy = pitch_rate * cy + roll_rate * sy * cp
    wz = yaw_rate - roll_rate * sp
    out[13], out[14], out[15] = wx, wy, wz
    ax, ay, az = offset * out[2], offset * out[5], offset * out[8]
    out[16], out[17], out[18] = position[0] + ax, position[1] + ay, position[2] + az
    out[19] = velocity[0] + (wy * az - wz * ay)
    out[20] = velocity[1] + (wz * ax - wx * az)
    out[21] = velocity[2] + (wx * ay - wy * ax)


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


@njit(cache=True)
def bullet_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float,
                                                                       float]:
    """The quaternion PyBullet reports for a body reset to ``(x, y, z, w)``: Bullet keeps a
    body's attitude as a 3 x 3 matrix (``btMatrix3x3::setRotation``) and reads it back with
    ``getRotation``, which changes the last bits of most quaternions. The same arithmetic in
    the same order, so equal bit for bit (``tests/test_physics.py``); lets the world answer
    for a reset body without asking PyBullet."""
    s = 2.0 / (x * x + y * y + z * z + w * w)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    m = ((1.0 - (yy + zz), xy - wz, xz + wy),
         (xy + wz, 1.0 - (xx + zz), yz - wx),
         (xz - wy, yz + wx, 1.0 - (xx + yy)))
    t = [0.0, 0.0, 0.0, 0.0]
    trace = m[0][0] + m[1][1] + m[2][2]
    if trace > 0.0:
        r = math.sqrt(trace + 1.0)
        t[3] = r * 0.5
        r = 0.5 / r
        t[0] = (m[2][1] - m[1][2]) * r
        t[1] = (m[0][2] - m[2][0]) * r
        t[2] = (m[1][0] - m[0][1]) * r
    else:
        if m[0][0] < m[1][1]:
            i = 2 if m[1][1] < m[2][2] else 1
        else:
            i = 2 if m[0][0] < m[2][2] else 0
        j, k = (i + 1) % 3, (i + 2) % 3
        r = math.sqrt(m[i][i] - m[j][j] - m[k][k] + 1.0)
        t[i] = r * 0.5
        r = 0.5 / r
        t[3] = (m[k][j] - m[j][k]) * r
        t[j] = (m[j][i] + m[i][j]) * r
        t[k] = (m[k][i] + m[i][k]) * r
    return t[0], t[1], t[2], t[3]
