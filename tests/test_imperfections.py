"""The loop's imperfections, each measured: command latency and jitter, ..."""

from __future__ import annotations

import math
from dataclasses import replace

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


SPREADS = dict(plant_mass_spread=0.05, plant_drag_spread=0.2, plant_motor_spread=0.1,
               plant_thrust_spread=0.03)


def test_the_flown_vehicle_is_drawn_with_the_documented_spreads(make_env):
    env = make_env(scenario="hover-terminal", camera=False, **SPREADS)
    nominal = env.child_params
    mass, drag, tau, gains = [], [], [], []
    for seed in range(300):
        env.reset(seed=seed)
        plant = env.truth().plant
        p = plant.params
        mass.append(p.mass / nominal.mass)
        np.testing.assert_allclose(np.array(p.inertia) / np.array(nominal.inertia),
                                   p.mass / nominal.mass, rtol=1e-12)  # scaled with the mass
        drag.append(np.array(p.rotor_drag[:2]) / np.array(nominal.rotor_drag[:2]))
        tau.append(p.motor_time_constant / nominal.motor_time_constant)
        gains.append(plant.rotor_gains)
    for x, spread in ((mass, 0.05), (drag, 0.2), (tau, 0.1), (gains, 0.03)):
        x = np.asarray(x)
        assert np.mean(x) == pytest.approx(1.0, abs=3 * spread / math.sqrt(300) + 1e-3)
        assert np.std(x) == pytest.approx(spread, rel=0.15)
        assert np.all(np.abs(x - 1.0) <= 3.0 * spread + 1e-12)   # bounded at 3 sigma
    # off: the nominal vehicle itself, and no draw from any stream
    env2 = make_env(scenario="hover-terminal", camera=False)
    env2.reset(seed=0)
    assert env2.truth().plant.params == env2.child_params and env2.truth().plant.exact


def test_policies_cannot_read_the_drawn_vehicle(make_env):
    from agents.adapter import Adapter, AdapterConfig
    from baselines.reference import ReferencePolicy

    for scenario, kw in (("hover-terminal", SPREADS), ("randomized", {})):
        env = make_env(scenario=scenario, camera=False, **kw)
        before = ReferencePolicy.from_env(env).config
        env.reset(seed=5)
        after = ReferencePolicy.from_env(env).config
        adapter = Adapter(AdapterConfig(residual=True), env)
        flown = env.truth().plant.params
        nominal = env.child_params
        for cfg in (before, after, adapter.tracker.cfg):
            assert cfg.mass == nominal.mass and cfg.drag == nominal.rotor_drag
        assert flown.mass != nominal.mass and flown.rotor_drag != nominal.rotor_drag


def test_the_simulator_flies_the_drawn_vehicle(make_env):
    """Four equal motor commands, level: the vertical acceleration is the drawn rotors'
    thrust over the drawn mass, not the nominal vehicle's."""
    env = make_env(scenario="hover-terminal", camera=False, action="motors", **SPREADS)
    env.reset(seed=7)
    plant = env.truth().plant
    env.set_child_state(env.truth().position, rotor_speed=600.0)
    cmd = np.full(4, 600.0 / env.child_params.max_rotor_speed * 2.0 - 1.0, np.float32)
    v0 = env.truth().velocity.copy()
    env.step(cmd)
    acc = (env.truth().velocity - v0) / env.control_dt
    kf = env.child_params.thrust_coefficient
    expected = kf * 600.0**2 * sum(plant.rotor_gains) / plant.params.mass - 9.81
    assert acc[2] == pytest.approx(expected, abs=0.02)
    nominal = 4 * kf * 600.0**2 / env.child_params.mass - 9.81
    assert abs(expected - nominal) > 0.1


def test_the_realistic_loop_is_the_default_and_ideal_loop_switches_each_effect_off(make_env):
    from aerial_recovery_env.config import IDEAL_LOOP, IMPERFECTIONS, make_scenario
    from baselines.settings import PolicyConfig

    real, ideal = make_scenario("circling"), make_scenario("circling", **IDEAL_LOOP)
    for effect, off in IMPERFECTIONS.items():
        assert all(getattr(real, k) != v for k, v in off.items()), effect
        assert all(getattr(ideal, k) == v for k, v in off.items()), effect
    assert real.capture_rule == "strict" and ideal.capture_rule == "lenient"
    # the default reference flies the same settings on either loop (it picks its preset by
    # the wind the scenario declares, not by the imperfections, which it cannot know), but
    # for the command link's nominal latency, a figure of the link it reads as it reads mass
    on = PolicyConfig.from_env(make_env(realistic=True, scenario="circling", camera=False))
    off = PolicyConfig.from_env(make_env(scenario="circling", camera=False, **IDEAL_LOOP))
    assert on.link_latency == pytest.approx(real.command_latency + real.command_jitter
                                            * math.sqrt(2.0 / math.pi)) and off.link_latency == 0.0
    assert replace(on, link_latency=0.0) == off
    assert on.disturbance_bandwidth > 0.0 and on.direct_touchdown


def test_a_delayed_fix_is_placed_from_where_the_child_was_at_its_exposure():
    """The child flies at 10 m/s over a still platform; a fix exposed 50 ms before it is
    delivered gives the platform where it is, not 0.5 m ahead."""
    from baselines.settings import PolicyConfig
    from baselines.tracker import PlatformTracker

    tracker = PlatformTracker(PolicyConfig())
    platform = np.array([5.0, 0.0, 0.0])
    dt, v = 0.01, np.array([10.0, 0.0, 0.0])

    def obs(k, fix_step=None):
        p = v * k * dt
        o = {"position": p, "rotation": np.eye(3).reshape(-1), "radio_age": np.array([10.0]),
             "mother_relative_position": np.zeros(3), "mother_velocity": np.zeros(3),
             "tag_age": np.array([10.0]), "tag_level": np.array([0.0]),
             "tag_position": np.zeros(3)}
        if fix_step is not None:
            o["tag_age"] = np.array([(k - fix_step) * dt])
            o["tag_level"] = np.array([1.0])
            o["tag_position"] = platform - v * fix_step * dt   # seen from where it was then
        return o

    for k in range(20):
        tracker.step(obs(k), k * dt)
    seen = []
    tracker.kf.update_vision = lambda z, age, dist: seen.append((z.copy(), age))
    assert tracker.step(obs(20, fix_step=15), 20 * dt)
    z, age = seen[0]
    assert age == pytest.approx(0.05)
    np.testing.assert_allclose(z, platform, atol=1e-12)


def test_rotor_drag_scales_with_the_rotor_speed():
    from aerial_recovery_env.quadrotor import body_wrench_w

    r = tuple(np.eye(3).reshape(-1).tolist())
    v = (10.0, 0.0, 0.0)
    drag = (0.45, 0.35, 0.0)
    hover, _ = body_wrench_w(r, 9.81, (0.0, 0.0, 0.0), v, drag, 9.81)
    assert hover[0] == pytest.approx(-4.5)                  # Table 2's D at hover
    fast, _ = body_wrench_w(r, 4 * 9.81, (0.0, 0.0, 0.0), v, drag, 9.81)
    assert fast[0] == pytest.approx(-9.0)                   # twice the rotor speed
    idle, _ = body_wrench_w(r, 0.0, (0.0, 0.0, 0.0), v, drag, 9.81)
    assert idle[0] == 0.0                                   # a stopped rotor has none
