"""The child's actuation and inner loop, without the simulator."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_recovery_env.config import GRAVITY, QuadrotorParams
from aerial_recovery_env.quadrotor import (
    Quadrotor,
    allocation_matrix,
    drag_acceleration,
    mix,
    state_derivative,
)
from aerial_recovery_env.rotations import euler_to_rot

P = QuadrotorParams()


def test_mixer_inverts_allocation_when_unsaturated():
    m = allocation_matrix(P)
    rng = np.random.default_rng(0)
    for _ in range(100):
        thrust = rng.uniform(8.0, 30.0)
        torque = rng.uniform(-0.3, 0.3, size=3) * [1, 1, 0.3]
        f = mix(P, thrust, torque)
        np.testing.assert_allclose(m @ f, [thrust, *torque], atol=1e-9)
    np.testing.assert_allclose(m @ np.linalg.inv(m), np.eye(4), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 80.0), st.floats(-5, 5), st.floats(-5, 5), st.floats(-2, 2))
def test_mixer_respects_rotor_limits_and_keeps_roll_pitch_sign(thrust, tx, ty, tz):
    f = mix(P, thrust, [tx, ty, tz])
    assert np.all(f >= -1e-12) and np.all(f <= P.max_rotor_thrust + 1e-12)
    achieved = allocation_matrix(P) @ f
    # roll/pitch authority is kept first: the achieved torque points the commanded way
    if abs(tx) > 1e-6:
        assert achieved[1] * tx >= -1e-9
    if abs(ty) > 1e-6:
        assert achieved[2] * ty >= -1e-9


def test_saturated_mixer_prefers_attitude_over_collective():
    # full collective plus a roll torque: the collective gives way, the roll torque stays
    f = mix(P, P.max_thrust, [0.5, 0.0, 0.0])
    achieved = allocation_matrix(P) @ f
    assert achieved[1] == np.float64(achieved[1]) and abs(achieved[1] - 0.5) < 1e-9
    assert achieved[0] < P.max_thrust


def test_hover_thrust_gives_zero_acceleration():
    _, v_dot, _, w_dot = state_derivative(P, np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3),
                                          P.mass * GRAVITY, np.zeros(3))
    np.testing.assert_allclose(v_dot, 0.0, atol=1e-12)
    np.testing.assert_allclose(w_dot, 0.0, atol=1e-12)


def test_free_fall_is_g():
    _, v_dot, _, _ = state_derivative(P, np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3),
                                      0.0, np.zeros(3))
    np.testing.assert_allclose(v_dot, [0.0, 0.0, -GRAVITY])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-30, 30), min_size=3, max_size=3),
       st.lists(st.floats(-10, 10), min_size=3, max_size=3),
       st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-3.2, 3.2))
def test_drag_opposes_air_relative_velocity(v, wind, roll, pitch, yaw):
    r = euler_to_rot(roll, pitch, yaw)
    v_rel = np.asarray(v) - np.asarray(wind)
    a = drag_acceleration(r, v_rel, P.rotor_drag)
    assert a @ v_rel <= 1e-9  # never adds energy
    # the vertical body axis has no drag: a velocity along z_B meets none
    np.testing.assert_allclose(drag_acceleration(r, r[:, 2] * 5.0, P.rotor_drag), 0, atol=1e-9)


def test_motor_lag_is_first_order():
    q = Quadrotor(P)
    q.reset(0.0)
    q.command_rotor_speeds([1000.0] * 4)
    dt, tau = 0.002, P.motor_time_constant
    for _ in range(int(round(tau / dt))):
        q.actuate(0.0, None, (0.0, 0.0, 0.0), dt)
    # after one time constant a first-order lag reaches 1 - 1/e of the step
    assert abs(q.rotor_speeds[0] / 1000.0 - (1.0 - math.exp(-1.0))) < 1e-9
    q.command_rotor_speeds([5000.0] * 4)
    assert q.rotor_commands[0] == P.max_rotor_speed


def test_rate_loop_at_zero_error_holds_hover_thrust():
    q = Quadrotor(P)
    q.reset(P.hover_rotor_speed)
    thrust, tx, ty, tz = q.actuate(P.mass * GRAVITY, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.002)
    assert abs(thrust - P.mass * GRAVITY) < 1e-9
    assert max(abs(tx), abs(ty), abs(tz)) < 1e-12
