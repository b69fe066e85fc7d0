"""The loop's imperfections, each measured: command latency and jitter, ..."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_recovery_env.actions import CommandLink


def _rotor_response(make_env, **kw) -> float:
    """Seconds from sending a motor command to the motors acting on it, recovered from the
    first-order lag: after n physics steps under the new command c from speed w0 the speed
    is c + (w0 - c)(1 - alpha)^n."""
    env = make_env(scenario="hover-terminal", camera=False, action="motors",
                   mother_wander_position=0.0, **kw)
    env.reset(seed=0)
    low = np.full(4, 0.0, dtype=np.float32)      # 550 rad/s
    high = np.full(4, 0.2, dtype=np.float32)     # 660 rad/s
    for _ in range(100):  # 50 motor time constants: settled to the last bit
        env.step(low)
    cp = env.child_params
    c = 0.5 * (0.2 + 1.0) * cp.max_rotor_speed
    w0 = env.truth().rotor_speeds[0]
    alpha = 1.0 - math.exp(-env.physics_dt / cp.motor_time_constant)
    for k in range(1, 40):
        env.step(high)
        w = env.truth().rotor_speeds[0]
        if abs(w - w0) > 1e-6:
            n = math.log((w - c) / (w0 - c)) / math.log(1.0 - alpha)
            steps_before = k * env.scenario.substeps - round(n)
            return steps_before * env.physics_dt
    raise AssertionError("the motors never responded")


@pytest.mark.parametrize("latency", [0.0, 0.01, 0.026, 0.05])
def test_command_latency_is_exact_to_the_physics_step(make_env, latency):
    delay = _rotor_response(make_env, command_latency=latency)
    # the command acts from the first physics step at or after its arrival
    expected = math.ceil(round(latency / 0.002, 9)) * 0.002
    assert delay == pytest.approx(expected, abs=1e-9)


def test_command_jitter_is_half_normal_and_in_order():
    rng = np.random.default_rng(0)
    link = CommandLink(0.02, 0.01, rng, [0.0] * 4)
    arrivals = [link.send(0.01 * k, [float(k)] * 4) for k in range(20000)]
    delays = np.array(arrivals) - 0.01 * np.arange(20000)
    assert np.all(np.diff(arrivals) >= 0.0)                  # in order
    assert delays.min() >= 0.02
    # mostly the half-normal's mean, 0.01 sqrt(2/pi), plus what waiting in line adds
    assert np.median(delays) - 0.02 == pytest.approx(0.01 * 0.6745, abs=0.002)
    # the autopilot acts on the newest arrived command and holds it
    link = CommandLink(0.03, 0.0, None, [-1.0] * 4)
    link.send(0.0, [0.5] * 4)
    assert link.at(0.029) == [-1.0] * 4 and link.at(0.03) == [0.5] * 4
    assert link.at(1.0) == [0.5] * 4


def test_gyro_noise_bias_walk_and_low_pass_statistics():
    from aerial_recovery_env.quadrotor import RateGyro

    dt = 0.002
    g = RateGyro(0.003, 0.0, 0.0, 0.0, dt, np.random.default_rng(1))
    g.draw(20000)
    x = np.array([g.measure(k, (0.5, 0.0, -0.2)) for k in range(20000)])
    np.testing.assert_allclose(x.mean(axis=0), [0.5, 0.0, -0.2], atol=0.003)
    np.testing.assert_allclose(x.std(axis=0), 0.003 / math.sqrt(dt), rtol=0.03)
    # the bias walks: its spread after T seconds is walk sqrt(T)
    ends = []
    for seed in range(400):
        g = RateGyro(0.0, 0.0, 0.01, 0.0, dt, np.random.default_rng(seed))
        g.draw(500)
        for k in range(500):
            g.measure(k, (0.0, 0.0, 0.0))
        ends.append(g.bias[0])
    assert np.std(ends) == pytest.approx(0.01 * math.sqrt(1.0), rel=0.1)
    # the low-pass: a rate step reaches 1 - 1/e after 1 / (2 pi fc)
    g = RateGyro(0.0, 0.0, 0.0, 30.0, dt, np.random.default_rng(0))
    g.draw(200)
    g.measure(0, (0.0, 0.0, 0.0))
    y = [g.measure(k, (1.0, 0.0, 0.0))[0] for k in range(1, 200)]
    t63 = (np.argmax(np.array(y) >= 1.0 - math.exp(-1.0)) + 1) * dt
    assert t63 == pytest.approx(1.0 / (2.0 * math.pi * 30.0), abs=dt)


def test_the_rate_loop_flies_its_gyro_bias(make_env):
    """With a biased gyro and zero rate commands the loop holds the measured rate at zero, so
    the child turns at minus the bias."""
    env = make_env(scenario="hover-terminal", camera=False, gyro_bias=0.05)
    env.reset(seed=2)
    bias = np.array(env.dynamics.gyro.bias)
    assert np.all(np.abs(bias) > 0.0)
    for _ in range(800):  # the yaw loop's slow pole (Kp 8, Ki 4) takes seconds
        env.step(env.hover_action)
    np.testing.assert_allclose(env.truth().body_rate, -bias, atol=5e-4)
