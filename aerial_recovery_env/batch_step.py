"""The vector entry point's compiled control step: N environments' free-flight steps in one
call (design document, "Speed", "The batched step").

:func:`step_many` runs, for each environment in turn, what
:meth:`~aerial_recovery_env.env.AerialRecoveryEnv.step` does, in the same operations in the
same order, on state held in arrays (one row per environment; :class:`.batch.BatchCore` fills
and drains them): the command link, the gyro's noise, the command table, the child's free
flight (:func:`.flight.fly`, the one implementation of it), the mother's state
(:func:`.mother._state_kernel`, :func:`.rotations.euler_frame_into`), the truth read back as
PyBullet would report it, the bounds, the reward's terms, the navigation sensor
(:func:`.sensors.navigation._measure_kernel`), the radio, the last action and the encoded
observation. Where contact becomes possible within the step, it stops after the free physics
steps and hands the environment back (``FINISH_IN_PYTHON``): PyBullet flies the rest and the
environment's own code ends the step.

Every random draw comes from the environment's own ``numpy.random.Generator`` streams, through
their bit generators (:func:`.numerics.bit_generator`), and ``math.hypot`` is CPython's
(:func:`.numerics.py_hypot`): see :mod:`.numerics`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.np.random.distributions import random_normal, random_standard_normal
from numba.np.random.generator_core import next_double

from . import flight, mother, numerics, rotations
from .flight import fly, quat_rows
from .kernel_cache import cache_with
from .mother import _state_kernel
from .numerics import _bitgen_of, py_hypot
from .rotations import bullet_quaternion, euler_frame_into
from .sensors import navigation
from .sensors.navigation import _measure_kernel

CACHE = cache_with(__file__, flight.__file__, mother.__file__, numerics.__file__,
                   rotations.__file__, navigation.__file__)
"""Whether this module's kernels are cached (:mod:`.kernel_cache`: the stamp covers the
files of the kernels they call)."""

# --- per-environment scalars (float64 columns of ``f``) ------------------------------------
(F_T, F_CDT, F_PDT, F_MAXT, F_BR0, F_BR1, F_BR2, F_RMAX, F_RLO, F_RHI, F_LAT, F_JIT, F_LLAST,
 F_AIR_THR, F_TOUCH, F_SETTLED, F_AIRBORNE, F_MAXSEP, F_CEIL, F_PLAT_H, F_PHI, F_REST_H,
 F_SAFE_H, F_NBPHI, F_NBQ, F_NFPHI, F_NFQ, F_VELN, F_HATT, F_RATEN, F_RNEXT, F_RPER,
 F_RLAST, F_RBPHI, F_RBQ, F_RFPHI, F_RFQ, F_RLOSS, F_RLAT, F_RJIT, F_RMVN, F_ROSTART, F_RODUR,
 F_RT, F_HAS_LINK, F_HAS_GYRO, F_CTBR, F_HAS_MSG, F_MOVES, F_TURB, F_OMEGA, F_ZETA, F_ADT
 ) = range(53)
F_SIZE = 53
# --- the air (``airs``): wind.DrydenTurbulence.packed, then the steady wind and the mother's
# gust response (3 each) ---------------------------------------------------------------------
A_PHI_U, A_Q_U, A_LANES, A_COS, A_SIN, A_U, A_X, A_GUST, A_STEADY, A_RESP = (
    0, 1, 2, 22, 23, 24, 25, 29, 32, 35)
AIR_SIZE = 38
# --- per-environment integers (int64 columns of ``iv``) -------------------------------------
(I_STEPS, I_MAXSTEPS, I_LHEAD, I_LCOUNT, I_RHEAD, I_RCOUNT, I_SENT, I_LOST, I_OUTCOME,
 I_DIRTY) = range(10)
I_SIZE = 10
OUTCOME_CODES = (None, "out_of_bounds", "crashed_ground")
"""``iv[:, I_OUTCOME]``: the outcomes a free-flight step can end in (the rest need contact)."""
# --- the random streams' slots in ``addr`` --------------------------------------------------
R_COMMAND, R_GYRO, R_NAV, R_RADIO, R_WIND = range(5)
STREAM_SLOTS = 5
# --- queue depth (link commands; radio messages) --------------------------------------------
QUEUE = 64
LINK_ROW = 5     # arrival, command (4)
RADIO_ROW = 8    # arrival, then the message: stamp, position (3), velocity (3)
MSG = 7          # a message: stamp, position (3), velocity (3)
# --- what :func:`step_many` says of each environment (``status``) ---------------------------
DONE, FINISH_IN_PYTHON, STEP_IN_PYTHON, SKIP = 0, 1, 2, 3
"""DONE: stepped here. FINISH_IN_PYTHON: contact possible from physics step ``first`` on; the
free part is flown, PyBullet must fly the rest. STEP_IN_PYTHON: nothing done (a queue would
overflow); Python steps it. SKIP: not stepped here (its row was not asked for)."""
OBS_RAW = 35
"""The ``state`` observation's length (the built-in sensors' fields)."""
NO_MESSAGE_AGE = 10.0


# --- the step -----------------------------------------------------------------------------
@njit(cache=CACHE)
def step_many(status: np.ndarray, actions: np.ndarray, f: np.ndarray, iv: np.ndarray,
              addr: np.ndarray, airs: np.ndarray, moff: np.ndarray, body: np.ndarray,
              body0: np.ndarray, qraw: np.ndarray,
              act: np.ndarray, veh: np.ndarray, gyro: np.ndarray, gc: np.ndarray,
              noise: np.ndarray, airc: np.ndarray, stepa: np.ndarray, cmds: np.ndarray,
              wout: np.ndarray, zone: np.ndarray, mk: np.ndarray, ms: np.ndarray,
              wind: np.ndarray, prev: np.ndarray, lq: np.ndarray, lactive: np.ndarray,
              nb: np.ndarray, nf: np.ndarray, nsol: np.ndarray, rb: np.ndarray,
              rf: np.ndarray, rq: np.ndarray, rmsg: np.ndarray, inv_scale: np.ndarray,
              low: np.ndarray, high: np.ndarray, obs: np.ndarray, rew: np.ndarray,
              terms: np.ndarray, first: np.ndarray, top: np.ndarray) -> None:
    """One control step of each environment whose ``status`` is DONE on entry (the others
    are left alone), written back into the same arrays; ``status`` on return says what
    became of each (module constants). ``actions`` (N, 4): float64, checked finite."""
    n = cmds.shape[1]
    raw = np.empty(OBS_RAW)
    for i in range(status.shape[0]):
        if status[i] != DONE:
            continue
        fi, ii = f[i], iv[i]
        if ii[I_LCOUNT] >= QUEUE - 1 or ii[I_RCOUNT] >= QUEUE - 4:
            status[i] = STEP_IN_PYTHON
            continue
        a = np.empty(4)
        for k in range(4):
            x = actions[i, k]
            a[k] = -1.0 if x < -1.0 else 1.0 if x > 1.0 else x
        t = fi[F_T]
        pdt = fi[F_PDT]
        if fi[F_TURB] != 0.0:
            _air(fi, airs[i], moff[i], wind[i], addr[i, R_WIND])
        # the command link: send, then the command held at each physics step
        cmd = np.empty(4)
        if fi[F_HAS_LINK] != 0.0:
            arrival = t + fi[F_LAT]
            if fi[F_JIT] > 0.0:
                arrival += abs(random_normal(_bitgen_of(addr[i, R_COMMAND]), 0.0, fi[F_JIT]))
            arrival = arrival if arrival >= fi[F_LLAST] else fi[F_LLAST]
            fi[F_LLAST] = arrival
            slot = (ii[I_LHEAD] + ii[I_LCOUNT]) % QUEUE
            lq[i, slot, 0] = arrival
            lq[i, slot, 1:5] = a
            ii[I_LCOUNT] += 1
        for k in range(n):
            if fi[F_HAS_LINK] != 0.0:
                tk = t + k * pdt
                while ii[I_LCOUNT] > 0 and lq[i, ii[I_LHEAD], 0] <= tk + 1e-9:
                    lactive[i, :] = lq[i, ii[I_LHEAD], 1:5]
                    ii[I_LHEAD] = (ii[I_LHEAD] + 1) % QUEUE
                    ii[I_LCOUNT] -= 1
                cmd[:] = lactive[i]
            else:
                cmd[:] = a
            if fi[F_CTBR] != 0.0:
                cmds[i, k, 0] = 0.5 * (cmd[0] + 1.0) * fi[F_MAXT]
                cmds[i, k, 1] = cmd[1] * fi[F_BR0]
                cmds[i, k, 2] = cmd[2] * fi[F_BR1]
                cmds[i, k, 3] = cmd[3] * fi[F_BR2]
            else:
                for j in range(4):
                    s = 0.5 * (cmd[j] + 1.0) * fi[F_RMAX]
                    cmds[i, k, j] = min(max(s, fi[F_RLO]), fi[F_RHI])
        if fi[F_HAS_GYRO] != 0.0:
            bg = _bitgen_of(addr[i, R_GYRO])
            for k in range(n):
                for j in range(6):
                    noise[i, k, j] = random_standard_normal(bg)
        # the control step's surroundings: the wind, the platform at the step's start
        st, m = stepa[i], ms[i]
        st[1], st[2], st[3] = wind[i, 0], wind[i, 1], wind[i, 2]
        st[4], st[5], st[6] = m[25], m[26], m[27]
        st[7], st[8], st[9] = m[28], m[29], m[30]
        for r in range(3):
            for c in range(3):
                st[10 + 3 * c + r] = m[9 + 3 * r + c]
        body0[i, :] = body[i]
        flown, hi = fly(n, body[i], act[i], veh[i], gyro[i], gc[i], noise[i], airc[i], st,
                        cmds[i], wout[i], zone[i])
        if flown < n:
            status[i] = FINISH_IN_PYTHON
            first[i], top[i] = flown, hi
            continue
        # the world holds the flown state; PyBullet would report its quaternion converted
        if fi[F_TOUCH] != 0.0:
            fi[F_TOUCH], fi[F_SETTLED] = 0.0, 0.0
        if fi[F_AIRBORNE] == 0.0 and hi > fi[F_AIR_THR]:
            fi[F_AIRBORNE] = 1.0
        b = body[i]
        qraw[i, :] = b[3:7]
        b[3], b[4], b[5], b[6] = bullet_quaternion(b[3], b[4], b[5], b[6])
        ii[I_DIRTY] = 1
        _conclude(i, a, fi, ii, addr, moff, b, mk, ms, prev, nb, nf, nsol, rb, rf, rq, rmsg,
                  inv_scale, low, high, obs, rew, terms, raw)


@njit(cache=CACHE)
def mother_at(t: float, packed: np.ndarray, height: float, out: np.ndarray) -> None:
    """The mother's state at ``t`` into ``out`` (31 floats, laid out as
    :meth:`.mother.MotherTrajectory.state` lays them out) for a built-in motion."""
    angles = _state_kernel(t, packed, out)
    euler_frame_into(angles[0], angles[1], angles[2], angles[3], angles[4], angles[5], height,
                     out[0:3], out[3:6], out[9:31])


@njit(cache=CACHE)
def _conclude(i, a, fi, ii, addr, moff, b, mk, ms, prev, nb, nf, nsol, rb, rf, rq, rmsg,
              inv_scale, low, high, obs, rew, terms, raw) -> None:
    """What the environment's step does after the physics (its ``conclude_step``)."""
    ii[I_STEPS] += 1
    t = ii[I_STEPS] * fi[F_CDT]
    fi[F_T] = t
    m = ms[i]
    mother_at(t, mk[i], fi[F_PLAT_H], m)
    if fi[F_MOVES] != 0.0:  # her gust response (MotherState.shifted)
        shift(m, moff[i])
    # the truth: as PyBullet reports the child (the converted quaternion)
    px, py, pz = b[0], b[1], b[2]
    r = quat_rows(b[3], b[4], b[5], b[6])
    vx, vy, vz = b[7], b[8], b[9]
    wx, wy, wz = b[10], b[11], b[12]
    ox = r[0] * wx + r[3] * wy + r[6] * wz
    oy = r[1] * wx + r[4] * wy + r[7] * wz
    oz = r[2] * wx + r[5] * wy + r[8] * wz
    # the bounds
    if py_hypot(px - m[25], py - m[26]) > fi[F_MAXSEP] or pz > fi[F_CEIL]:
        ii[I_OUTCOME] = 1
    elif pz < -1.0:
        ii[I_OUTCOME] = 2
    # the reward's terms (reward.Reward.terms)
    dx, dy, dz = px - m[25], py - m[26], pz - m[27]
    d_xy = py_hypot(m[9] * dx + m[12] * dy + m[15] * dz, m[10] * dx + m[13] * dy + m[16] * dz)
    goal_h = fi[F_REST_H] + (d_xy if d_xy <= fi[F_SAFE_H] else fi[F_SAFE_H])
    phi = -py_hypot(d_xy, m[11] * dx + m[14] * dy + m[17] * dz - goal_h)
    tm = terms[i]
    tm[0] = 2.0 * (phi - fi[F_PHI])
    fi[F_PHI] = phi
    closeness = math.exp(-py_hypot(px - m[25], py - m[26]) / 3.0)
    ux, uy, uz = vx - m[28], vy - m[29], vz - m[30]
    tm[1] = -0.005 * math.sqrt(ux * ux + uy * uy + uz * uz) * closeness
    r22 = r[8]
    tilt = math.acos(max(-1.0, min(1.0, r22)))
    tm[2] = -0.02 * tilt * tilt
    tm[3] = -0.002 * (ox * ox + oy * oy + oz * oz)
    d0, d1, d2, d3 = a[0] - prev[i, 0], a[1] - prev[i, 1], a[2] - prev[i, 2], a[3] - prev[i, 3]
    tm[4] = -0.01 * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3)
    tm[5] = 0.0
    tm[6] = -50.0 if ii[I_OUTCOME] != 0 else 0.0
    total = 0.0
    for k in range(7):
        total += tm[k]
    rew[i] = total
    for k in range(4):
        prev[i, k] = np.float32(a[k])
    # the navigation sensor
    bg = _bitgen_of(addr[i, R_NAV])
    z = np.empty(15)
    for k in range(15):
        z[k] = random_standard_normal(bg)
    rot = np.empty((3, 3))
    for k in range(9):
        rot[k // 3, k % 3] = r[k]
    p3 = np.array([px, py, pz])
    v3 = np.array([vx, vy, vz])
    w3 = np.array([ox, oy, oz])
    bias, fast, pos, vel, rr, rate = _measure_kernel(
        z, nb[i], fi[F_NBPHI], fi[F_NBQ], nf[i], fi[F_NFPHI], fi[F_NFQ], fi[F_VELN],
        fi[F_HATT], fi[F_RATEN], p3, v3, rot, w3)
    nb[i, :] = bias
    nf[i, :] = fast
    ns = nsol[i]
    ns[0:3] = pos
    ns[3:6] = vel
    for k in range(9):
        ns[6 + k] = rr[k // 3, k % 3]
    ns[15:18] = rate
    _radio(i, t, fi, ii, addr, m, rb, rf, rq, rmsg)
    # the observation (the built-in sensors' fields in registration order)
    raw[0:18] = ns
    if fi[F_HAS_MSG] != 0.0:
        g = rmsg[i]
        for k in range(3):
            raw[18 + k] = g[1 + k] - ns[k]
            raw[21 + k] = g[4 + k]
        raw[24] = fi[F_RT] - g[0]
    else:
        raw[18:24] = 0.0
        raw[24] = NO_MESSAGE_AGE
    for k in range(4):
        raw[25 + k] = prev[i, k]
    raw[29] = 0.0
    raw[30:33] = 0.0
    raw[33] = NO_MESSAGE_AGE
    raw[34] = 0.0
    for k in range(OBS_RAW):
        x = raw[k] * inv_scale[k]
        x = x if x >= low[k] else low[k]
        x = x if x <= high[k] else high[k]
        obs[i, k] = np.float32(x)


@njit(cache=CACHE)
def _air(fi, a, off, wind, addrs) -> None:
    """The air's control step (:meth:`.wind.AirModel.step`): the Dryden filter's step
    (:meth:`.wind.DrydenTurbulence.step`, its products written out as it writes them), the
    wind, and the mother's gust response into ``off`` (offset, its rate, its acceleration)."""
    bg = _bitgen_of(addrs)
    a[A_U] = a[A_PHI_U] * a[A_U] + a[A_Q_U] * random_standard_normal(bg)
    for lane in range(2):
        p, x = A_LANES + 10 * lane, A_X + 2 * lane
        x0, x1 = a[x], a[x + 1]
        z0 = random_standard_normal(bg)
        z1 = random_standard_normal(bg)
        a[x] = (a[p] * x0 + a[p + 1] * x1) + (a[p + 4] * z0 + a[p + 5] * z1)
        a[x + 1] = (a[p + 2] * x0 + a[p + 3] * x1) + (a[p + 6] * z0 + a[p + 7] * z1)
    u = a[A_U]
    v = a[A_LANES + 8] * a[A_X] + a[A_LANES + 9] * a[A_X + 1]
    w = a[A_LANES + 18] * a[A_X + 2] + a[A_LANES + 19] * a[A_X + 3]
    c, s = a[A_COS], a[A_SIN]
    a[A_GUST], a[A_GUST + 1], a[A_GUST + 2] = c * u - s * v, s * u + c * v, w
    for k in range(3):
        wind[k] = a[A_STEADY + k] + a[A_GUST + k]
    if fi[F_MOVES] != 0.0:
        om, ze, dt = fi[F_OMEGA], fi[F_ZETA], fi[F_ADT]
        for k in range(3):
            rate = off[3 + k]
            acc = (a[A_RESP + k] * (a[A_GUST + k] - rate) - om * om * off[k]
                   - 2.0 * ze * om * rate)
            off[3 + k] = rate + acc * dt
            off[k] = off[k] + off[3 + k] * dt
            off[6 + k] = acc


@njit(cache=CACHE)
def shift(m: np.ndarray, off: np.ndarray) -> None:
    """The mother's state ``m`` displaced by ``off`` (position, velocity and acceleration
    offsets), as :meth:`.mother.MotherState.shifted` displaces it."""
    for k in range(3):
        m[k] += off[k]
        m[3 + k] += off[3 + k]
        m[6 + k] += off[6 + k]
        m[25 + k] += off[k]
        m[28 + k] += off[3 + k]


@njit(cache=CACHE)
def _radio(i, t, fi, ii, addr, m, rb, rf, rq, rmsg) -> None:
    """:meth:`.sensors.radio.RadioLink.update` at ``t`` with the mother's true state ``m``
    (loss bursts excluded: :class:`.batch.BatchCore` steps those environments in Python)."""
    fi[F_RT] = t
    bg = _bitgen_of(addr[i, R_RADIO])
    per = fi[F_RPER]
    while fi[F_RNEXT] <= t + 1e-12:
        slot = (ii[I_RHEAD] + ii[I_RCOUNT]) % QUEUE
        row = rq[i, slot]
        z = np.empty(3)
        for k in range(3):
            z[k] = random_standard_normal(bg)
        for k in range(3):
            rb[i, k] = fi[F_RBPHI] * rb[i, k] + fi[F_RBQ] * z[k]
        for k in range(3):
            z[k] = random_standard_normal(bg)
        for k in range(3):
            rf[i, k] = fi[F_RFPHI] * rf[i, k] + fi[F_RFQ] * z[k]
        for k in range(3):
            z[k] = random_standard_normal(bg)
        row[1] = t
        for k in range(3):
            row[2 + k] = m[k] + (rb[i, k] + rf[i, k])
            row[5 + k] = m[3 + k] + fi[F_RMVN] * z[k]
        ii[I_SENT] += 1
        lost = next_double(bg) < fi[F_RLOSS]
        if fi[F_RODUR] > 0.0:
            start = fi[F_ROSTART]
            lost = lost or (start <= t and t < start + fi[F_RODUR])
        if lost:
            ii[I_LOST] += 1
        else:
            arrival = t + fi[F_RLAT]
            if fi[F_RJIT] > 0.0:
                arrival += abs(random_normal(bg, 0.0, fi[F_RJIT]))
            arrival = arrival if arrival >= fi[F_RLAST] else fi[F_RLAST]
            fi[F_RLAST] = arrival
            row[0] = arrival
            ii[I_RCOUNT] += 1
        fi[F_RNEXT] += per
    while ii[I_RCOUNT] > 0 and rq[i, ii[I_RHEAD], 0] <= t + 1e-12:
        rmsg[i, :] = rq[i, ii[I_RHEAD], 1:8]
        fi[F_HAS_MSG] = 1.0
        ii[I_RHEAD] = (ii[I_RHEAD] + 1) % QUEUE
        ii[I_RCOUNT] -= 1
