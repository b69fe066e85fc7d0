"""The child's physics step as compiled kernels: the one implementation of the onboard rate
loop, the mixer, the motors, the gyro, the air at the child and the force model, and the
rigid-body integrator of free flight.

Why compiled (Numba, ``docs/design.md``, "Speed"): at 500 Hz per environment these few
hundred floating-point operations cost ~20 us a physics step as Python bytecode, more than
PyBullet's whole ``stepSimulation`` (~5 us for this scene); compiled they cost well under a
microsecond. Plain ``@njit`` without ``fastmath``, so IEEE arithmetic in the written order:
the same inputs give the same bits on every run.

State lives in small float64 arrays the kernels update in place (layouts below); the Python
classes in :mod:`.quadrotor` own them. Two ways to use a physics step:

* :func:`wrench` computes one physics step's force and torque (W) for a child state read
  from PyBullet; the simulator applies it and steps (the path wherever contact is possible);
* :func:`fly` runs ``n`` physics steps of free flight entirely here, integrating the rigid
  body with semi-implicit Euler as Bullet does (velocity from the force at the step's start,
  then position from the new velocity, the attitude by the exact rotation of the new body
  rate over the step), and returns the state for PyBullet to hold.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- layouts -------------------------------------------------------------------------------
# body: position (3, W), quaternion (x, y, z, w), velocity (3, W), angular velocity (3, W)
B_POS, B_QUAT, B_VEL, B_ANG = 0, 3, 7, 10
BODY_SIZE = 13
# actuator: rotor speeds (4), rotor commands (4), rate-loop integrator (3)
A_SPEED, A_CMD, A_INT = 0, 4, 8
ACT_SIZE = 11
# gyro: bias (3), filtered reading (3), whether the filter has started (1)
G_BIAS, G_FILT, G_STARTED = 0, 3, 6
GYRO_SIZE = 7
# vehicle constants (nominal autopilot, flown plant)
(V_A, V_C, V_FMIN, V_FMAX, V_KF, V_JX, V_JY, V_JZ, V_KPX, V_KPY, V_KPZ, V_KIX, V_KIY, V_KIZ,
 V_ILIM, V_LAG, V_KF0, V_KF1, V_KF2, V_KF3, V_MASS, V_DRX, V_DRY, V_DRZ, V_WEIGHT,
 V_IX, V_IY, V_IZ, V_DT) = range(29)
VEH_SIZE = 29
# gyro constants: enabled, white-noise std per sample, bias step std, low-pass alpha
GC_ON, GC_SIGMA, GC_WALK, GC_ALPHA = range(4)
GYROC_SIZE = 4
# air constants: local effects on, wake speed, wake radius, ground effect on, rotor radius,
# inflow gain, hover induced velocity, half platform size
(AC_LOCAL, AC_WAKE, AC_WAKE_R, AC_GROUND, AC_ROTOR_R, AC_KAPPA, AC_VH, AC_HALF) = range(8)
AIRC_SIZE = 8
# one control step's surroundings: rate loop on (1: ctbr, 0: direct rotor commands), wind
# (3), platform position at the step's start (3), its velocity (3), and the platform's axes
# x, y, z in W (9). The commands are a table, one row per physics step: collective (N) and
# rate setpoint (3, rad/s) with the rate loop, else the four rotor-speed commands (rad/s).
(S_RATES_ON, S_WX, S_WY, S_WZ, S_PX, S_PY, S_PZ, S_VX, S_VY, S_VZ,
 S_XX, S_XY, S_XZ, S_YX, S_YY, S_YZ, S_ZX, S_ZY, S_ZZ) = range(19)
STEP_SIZE = 19
# wrench output: force (3, W), torque (3, W), rx, ry (W), height over the platform
OUT_SIZE = 9
# contact zone (:class:`.outcome.ContactZone`): the child's box half extents (3), its
# bounding radius, the rim height, the radius that holds the mother and the child, the
# largest acceleration, the clearance to keep, the constant slack
(Z_HX, Z_HY, Z_HZ, Z_R, Z_RIM, Z_FREE_R, Z_ACC, Z_CLEAR, Z_SLACK) = range(9)
ZONE_SIZE = 9


@njit(cache=True)
def mix(a: float, c: float, f_min: float, f_max: float, thrust: float, tx: float, ty: float,
        tz: float) -> tuple[float, float, float, float]:
    """Rotor thrusts (N) for a collective and body torque; see :func:`.quadrotor.mix`."""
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
            for i in range(4):
                f = f0 if i == 0 else f1 if i == 1 else f2 if i == 2 else f3
                s = y if i % 2 == 0 else -y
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


@njit(cache=True)
def actuate(act: np.ndarray, veh: np.ndarray, thrust: float, rates_on: bool, rdx: float,
            rdy: float, rdz: float, wx: float, wy: float,
            wz: float) -> tuple[float, float, float, float]:
    """One physics step of the onboard loop and the motors (see :meth:`.Quadrotor.actuate`);
    returns the collective thrust (N) and the body torque (N m) of the new rotor speeds."""
    if rates_on:
        ex, ey, ez = rdx - wx, rdy - wy, rdz - wz
        dt, lim = veh[V_DT], veh[V_ILIM]
        ix = act[A_INT] + ex * dt
        iy = act[A_INT + 1] + ey * dt
        iz = act[A_INT + 2] + ez * dt
        ix = -lim if ix < -lim else lim if ix > lim else ix
        iy = -lim if iy < -lim else lim if iy > lim else iy
        iz = -lim if iz < -lim else lim if iz > lim else iz
        act[A_INT], act[A_INT + 1], act[A_INT + 2] = ix, iy, iz
        jx, jy, jz = veh[V_JX], veh[V_JY], veh[V_JZ]
        # gyroscopic term omega x (J omega)
        tx = jx * (veh[V_KPX] * ex + veh[V_KIX] * ix) + (jz - jy) * wy * wz
        ty = jy * (veh[V_KPY] * ey + veh[V_KIY] * iy) + (jx - jz) * wz * wx
        tz = jz * (veh[V_KPZ] * ez + veh[V_KIZ] * iz) + (jy - jx) * wx * wy
        f0, f1, f2, f3 = mix(veh[V_A], veh[V_C], veh[V_FMIN], veh[V_FMAX], thrust, tx, ty, tz)
        kf = veh[V_KF]
        act[A_CMD] = math.sqrt(f0 / kf)
        act[A_CMD + 1] = math.sqrt(f1 / kf)
        act[A_CMD + 2] = math.sqrt(f2 / kf)
        act[A_CMD + 3] = math.sqrt(f3 / kf)
    al = veh[V_LAG]
    for i in range(4):
        act[A_SPEED + i] += al * (act[A_CMD + i] - act[A_SPEED + i])
    w0, w1, w2, w3 = act[A_SPEED], act[A_SPEED + 1], act[A_SPEED + 2], act[A_SPEED + 3]
    f0 = veh[V_KF0] * w0 * w0
    f1 = veh[V_KF1] * w1 * w1
    f2 = veh[V_KF2] * w2 * w2
    f3 = veh[V_KF3] * w3 * w3
    a, c = veh[V_A], veh[V_C]
    return (f0 + f1 + f2 + f3, a * (f0 - f1 - f2 + f3), a * (-f0 - f1 + f2 + f3),
            c * (f0 - f1 + f2 - f3))


@njit(cache=True)
def gyro_measure(gyro: np.ndarray, gc: np.ndarray, n: np.ndarray, wx: float, wy: float,
                 wz: float) -> tuple[float, float, float]:
    """The rate loop's gyro reading for the true body rate (see :class:`.RateGyro`); ``n``
    is the physics step's six standard normals (noise, bias steps)."""
    s, w = gc[GC_SIGMA], gc[GC_WALK]
    gyro[G_BIAS] += w * n[3]
    gyro[G_BIAS + 1] += w * n[4]
    gyro[G_BIAS + 2] += w * n[5]
    r0 = wx + gyro[G_BIAS] + s * n[0]
    r1 = wy + gyro[G_BIAS + 1] + s * n[1]
    r2 = wz + gyro[G_BIAS + 2] + s * n[2]
    if gyro[G_STARTED] == 0.0:
        gyro[G_FILT], gyro[G_FILT + 1], gyro[G_FILT + 2] = r0, r1, r2
        gyro[G_STARTED] = 1.0
    else:
        a = gc[GC_ALPHA]
        gyro[G_FILT] += a * (r0 - gyro[G_FILT])
        gyro[G_FILT + 1] += a * (r1 - gyro[G_FILT + 1])
        gyro[G_FILT + 2] += a * (r2 - gyro[G_FILT + 2])
    return gyro[G_FILT], gyro[G_FILT + 1], gyro[G_FILT + 2]


@njit(cache=True)
def downwash(height: float, radial: float, speed: float, radius: float) -> float:
    """Downward air speed (m/s) at ``height`` over the platform surface and ``radial`` from
    its centre: actuator-disc upstream inflow times a Gaussian footprint."""
    if speed <= 0.0 or height < 0.0:
        return 0.0
    return speed * (1.0 - height / math.sqrt(height * height + radius * radius)) * math.exp(
        -(radial / radius) ** 2)


@njit(cache=True)
def ground_effect_ratio(rotor_height: float, rotor_radius: float) -> float:
    """Cheeseman-Bennett thrust ratio in ground effect (>= 1, at most 4/3)."""
    z = max(rotor_height, 0.5 * rotor_radius)
    x = rotor_radius / (4.0 * z)
    return 1.0 / (1.0 - x * x)


@njit(cache=True)
def thrust_factor(airc: np.ndarray, rotor_height: float, axial_air_speed: float) -> float:
    """Ground-effect and inflow factor on the collective thrust."""
    f = 1.0
    if airc[AC_GROUND] != 0.0:
        f = ground_effect_ratio(rotor_height, airc[AC_ROTOR_R])
    kappa = airc[AC_KAPPA]
    if kappa > 0.0:
        f *= min(1.5, max(0.5, 1.0 - kappa * axial_air_speed / airc[AC_VH]))
    return f


@njit(cache=True)
def quat_rows(x: float, y: float, z: float, w: float) -> tuple[float, float, float, float,
                                                                float, float, float, float,
                                                                float]:
    """Row-major rotation matrix of the unit quaternion ``(x, y, z, w)``."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))


@njit(cache=True)
def body_wrench(r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
                r20: float, r21: float, r22: float, thrust: float, tqx: float, tqy: float,
                tqz: float, vrx: float, vry: float, vrz: float, dfx: float, dfy: float,
                dfz: float, weight: float) -> tuple[float, float, float, float, float, float]:
    """Total force (N) and torque (N m) on the child, both in W; see
    :func:`.quadrotor.body_wrench_w` (the one force model)."""
    # rotor drag grows with the rotor speed (blade flapping and induced drag, linear in it);
    # the coefficients are the hover values, and the mean rotor speed over hover's is the
    # square root of the thrust over the weight: a stopped rotor has none
    scale = math.sqrt(thrust / weight) if thrust > 0.0 else 0.0
    dx, dy, dz = dfx * scale, dfy * scale, dfz * scale
    # rotor drag -m D R^T v_rel in the body frame, then everything to W
    fbx = -dx * (r00 * vrx + r10 * vry + r20 * vrz)
    fby = -dy * (r01 * vrx + r11 * vry + r21 * vrz)
    fbz = thrust - dz * (r02 * vrx + r12 * vry + r22 * vrz)
    return (r00 * fbx + r01 * fby + r02 * fbz,
            r10 * fbx + r11 * fby + r12 * fbz,
            r20 * fbx + r21 * fby + r22 * fbz - weight,
            r00 * tqx + r01 * tqy + r02 * tqz,
            r10 * tqx + r11 * tqy + r12 * tqz,
            r20 * tqx + r21 * tqy + r22 * tqz)


@njit(cache=True)
def wrench(k: int, body: np.ndarray, act: np.ndarray, veh: np.ndarray, gyro: np.ndarray,
           gc: np.ndarray, noise: np.ndarray, airc: np.ndarray, step: np.ndarray,
           cmds: np.ndarray, out: np.ndarray) -> None:
    """Physics step ``k`` of the control step for the child state ``body``: runs the rate
    loop and motors for one physics step under command row ``cmds[k]`` and writes the
    wrench and the child's place relative to the platform (coasting over the control step)
    to ``out``."""
    px, py, pz = body[B_POS], body[B_POS + 1], body[B_POS + 2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_rows(
        body[B_QUAT], body[B_QUAT + 1], body[B_QUAT + 2], body[B_QUAT + 3])
    ax, ay, az = body[B_ANG], body[B_ANG + 1], body[B_ANG + 2]
    rates_on = step[S_RATES_ON] != 0.0
    if rates_on:
        wx = r00 * ax + r10 * ay + r20 * az
        wy = r01 * ax + r11 * ay + r21 * az
        wz = r02 * ax + r12 * ay + r22 * az
        if gc[GC_ON] != 0.0:
            wx, wy, wz = gyro_measure(gyro, gc, noise[k], wx, wy, wz)
        tz_b, tqx, tqy, tqz = actuate(act, veh, cmds[k, 0], True, cmds[k, 1], cmds[k, 2],
                                      cmds[k, 3], wx, wy, wz)
    else:
        for i in range(4):
            act[A_CMD + i] = cmds[k, i]
        tz_b, tqx, tqy, tqz = actuate(act, veh, 0.0, False, 0.0, 0.0, 0.0, ax, ay, az)
    tk = k * veh[V_DT]
    rx = px - step[S_PX] - step[S_VX] * tk
    ry = py - step[S_PY] - step[S_VY] * tk
    rz = pz - step[S_PZ] - step[S_VZ] * tk
    h_over = rx * step[S_ZX] + ry * step[S_ZY] + rz * step[S_ZZ]
    vrx = body[B_VEL] - step[S_WX]
    vry = body[B_VEL + 1] - step[S_WY]
    vrz = body[B_VEL + 2] - step[S_WZ]
    if airc[AC_LOCAL] != 0.0:
        qx = rx * step[S_XX] + ry * step[S_XY] + rz * step[S_XZ]
        qy = rx * step[S_YX] + ry * step[S_YY] + rz * step[S_YZ]
        # downwash: the air moves down, so the child's air-relative velocity rises
        vrz += downwash(h_over, math.hypot(qx, qy), airc[AC_WAKE], airc[AC_WAKE_R])
        half = airc[AC_HALF]
        over = abs(qx) <= half and abs(qy) <= half and h_over > -0.2
        # axial inflow from vertical air motion only: the edgewise flow of forward flight is
        # in the paper's thrust and rotor-drag model already
        tz_b *= thrust_factor(airc, h_over if over else pz, r22 * vrz)
    fx, fy, fz, tx, ty, tz = body_wrench(r00, r01, r02, r10, r11, r12, r20, r21, r22, tz_b,
                                         tqx, tqy, tqz, vrx, vry, vrz, veh[V_DRX],
                                         veh[V_DRY], veh[V_DRZ], veh[V_WEIGHT])
    out[0], out[1], out[2], out[3], out[4], out[5] = fx, fy, fz, tx, ty, tz
    out[6], out[7], out[8] = rx, ry, h_over


@njit(cache=True)
def contact_possible(body: np.ndarray, zone: np.ndarray, step: np.ndarray, tk: float,
                     span: float) -> bool:
    """Whether the child in state ``body`` could touch anything within ``span`` seconds,
    ``tk`` into the control step (the platform coasting from the step's start): a bound on
    the distance its box can close, its speed relative to the surface times the span plus
    what the largest acceleration adds plus what its turn can lower a corner plus the
    constant slack, against the clearance to keep from the ground, from the rim height over
    the platform plane, and from the sphere that holds the mother."""
    ax, ay, az = body[B_ANG], body[B_ANG + 1], body[B_ANG + 2]
    turn = math.sqrt(ax * ax + ay * ay + az * az) * span
    slack = (0.5 * zone[Z_ACC] * span * span + zone[Z_SLACK]
             + min(turn, 2.0) * zone[Z_R])
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_rows(
        body[B_QUAT], body[B_QUAT + 1], body[B_QUAT + 2], body[B_QUAT + 3])
    hx, hy, hz = zone[Z_HX], zone[Z_HY], zone[Z_HZ]
    vx, vy, vz = body[B_VEL], body[B_VEL + 1], body[B_VEL + 2]
    # the ground: the box's lowest corner
    low = abs(r20) * hx + abs(r21) * hy + abs(r22) * hz
    if body[B_POS + 2] - low - abs(vz) * span - slack <= zone[Z_CLEAR]:
        return True
    zx, zy, zz = step[S_ZX], step[S_ZY], step[S_ZZ]
    rx = body[B_POS] - step[S_PX] - step[S_VX] * tk
    ry = body[B_POS + 1] - step[S_PY] - step[S_VY] * tk
    rz = body[B_POS + 2] - step[S_PZ] - step[S_VZ] * tk
    ux, uy, uz = vx - step[S_VX], vy - step[S_VY], vz - step[S_VZ]
    margin = math.sqrt(ux * ux + uy * uy + uz * uz) * span + slack
    # over the platform plane: the box's lowest corner along the platform normal (every
    # part of the mother lies below the rim's top)
    low = (abs(r00 * zx + r10 * zy + r20 * zz) * hx + abs(r01 * zx + r11 * zy + r21 * zz) * hy
           + abs(r02 * zx + r12 * zy + r22 * zz) * hz)
    if rx * zx + ry * zy + rz * zz - low - margin > zone[Z_RIM] + zone[Z_CLEAR]:
        return False
    return math.sqrt(rx * rx + ry * ry + rz * rz) <= zone[Z_FREE_R] + margin


@njit(cache=True)
def fly(n: int, body: np.ndarray, act: np.ndarray, veh: np.ndarray, gyro: np.ndarray,
        gc: np.ndarray, noise: np.ndarray, airc: np.ndarray, step: np.ndarray,
        cmds: np.ndarray, out: np.ndarray, zone: np.ndarray) -> tuple[int, float]:
    """Physics steps of free flight from ``body``, integrated here (``body`` updated in
    place), for as many of the ``n`` as no contact is possible in (``zone``, checked before
    each). Returns how many it flew and the highest height (m, W z) one started at."""
    dt = veh[V_DT]
    m = veh[V_MASS]
    jx, jy, jz = veh[V_IX], veh[V_IY], veh[V_IZ]
    top = -1e300
    for k in range(n):
        if contact_possible(body, zone, step, k * dt, dt):
            return k, top
        if body[B_POS + 2] > top:
            top = body[B_POS + 2]
        wrench(k, body, act, veh, gyro, gc, noise, airc, step, cmds, out)
        qx, qy, qz, qw = body[B_QUAT], body[B_QUAT + 1], body[B_QUAT + 2], body[B_QUAT + 3]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_rows(qx, qy, qz, qw)
        # linear: semi-implicit Euler
        for i in range(3):
            body[B_VEL + i] += out[i] / m * dt
            body[B_POS + i] += body[B_VEL + i] * dt
        # angular, in the body frame: J w' = tau - w x J w
        ax, ay, az = body[B_ANG], body[B_ANG + 1], body[B_ANG + 2]
        wx = r00 * ax + r10 * ay + r20 * az
        wy = r01 * ax + r11 * ay + r21 * az
        wz = r02 * ax + r12 * ay + r22 * az
        tx = r00 * out[3] + r10 * out[4] + r20 * out[5]
        ty = r01 * out[3] + r11 * out[4] + r21 * out[5]
        tz = r02 * out[3] + r12 * out[4] + r22 * out[5]
        wx, wy, wz = (wx + (tx - (jz - jy) * wy * wz) / jx * dt,
                      wy + (ty - (jx - jz) * wz * wx) / jy * dt,
                      wz + (tz - (jy - jx) * wx * wy) / jz * dt)
        # back to W with the attitude at the step's start
        ax = r00 * wx + r01 * wy + r02 * wz
        ay = r10 * wx + r11 * wy + r12 * wz
        az = r20 * wx + r21 * wy + r22 * wz
        body[B_ANG], body[B_ANG + 1], body[B_ANG + 2] = ax, ay, az
        # the attitude turns by the exact rotation of the new rate over dt: q <- dq q
        rate = math.sqrt(ax * ax + ay * ay + az * az)
        half = 0.5 * rate * dt
        if rate > 1e-12:
            s = math.sin(half) / rate
            ux, uy, uz, uw = ax * s, ay * s, az * s, math.cos(half)
        else:
            ux, uy, uz, uw = 0.5 * ax * dt, 0.5 * ay * dt, 0.5 * az * dt, 1.0
        nx = uw * qx + ux * qw + uy * qz - uz * qy
        ny = uw * qy - ux * qz + uy * qw + uz * qx
        nz = uw * qz + ux * qy - uy * qx + uz * qw
        nw = uw * qw - ux * qx - uy * qy - uz * qz
        norm = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
        body[B_QUAT], body[B_QUAT + 1] = nx / norm, ny / norm
        body[B_QUAT + 2], body[B_QUAT + 3] = nz / norm, nw / norm
    return n, top
