"""Physics of the simulated child and mother, measured in the PyBullet world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import hover_thrust_action

from aerial_recovery_env.config import GRAVITY, make_scenario
from aerial_recovery_env.mother import MotherTrajectory

QUIET = dict(nav_position_noise=0.0, nav_position_bias=0.0, nav_velocity_noise=0.0,
             nav_attitude_noise=0.0, nav_rate_noise=0.0)


def test_hover_thrust_holds_height_within_1cm_for_5s(make_env):
    env = make_env(scenario="hover", child_start=(0.0, 0.0, 5.0))
    env.reset(seed=0)
    env.set_child_state([0.0, 0.0, 5.0])
    a = hover_thrust_action(env)
    z = []
    for _ in range(500):
        env.step(a)
        z.append(env.truth().position[2])
    assert np.max(np.abs(np.asarray(z) - 5.0)) < 0.01
    assert np.max(np.abs(env.truth().position[:2])) < 0.01


def test_free_fall_matches_g(make_env):
    env = make_env(scenario="hover", action="motors", child_start=(0.0, 0.0, 40.0))
    env.reset(seed=0)
    env.set_child_state([0.0, 0.0, 40.0], rotor_speed=0.0)
    off = -np.ones(4, dtype=np.float32)
    for _ in range(100):
        env.step(off)
    t = env.t
    assert abs(t - 1.0) < 1e-9
    assert env.truth().velocity[2] == pytest.approx(-GRAVITY * t, rel=1e-6)
    # PyBullet integrates semi-implicitly (velocity first), so after n steps of dt the drop
    # is g dt^2 n (n + 1) / 2: the continuous g t^2 / 2 plus g t dt / 2 (1 cm here)
    n, dt = 500, env.physics_dt
    z_expected = 40.0 - GRAVITY * dt * dt * n * (n + 1) / 2
    assert env.truth().position[2] == pytest.approx(z_expected, abs=1e-6)


@pytest.mark.parametrize("axis", [0, 1])
def test_level_flight_drag_matches_Dv(make_env, axis):
    env = make_env(scenario="hover", child_start=(0.0, 0.0, 20.0))
    env.reset(seed=0)
    v0 = np.zeros(3)
    v0[axis] = 10.0
    env.set_child_state([0.0, 0.0, 20.0], v0)
    a = hover_thrust_action(env)
    env.step(a)
    v1 = env.truth().velocity.copy()
    env.step(a)
    decel = -(env.truth().velocity[axis] - v1[axis]) / env.control_dt
    d = env.child_params.rotor_drag[axis]
    expected = d * 0.5 * (v1[axis] + env.truth().velocity[axis])
    assert decel == pytest.approx(expected, rel=0.02)
    assert expected == pytest.approx(d * 10.0, rel=0.02)


def test_body_rate_step_settles_within_0_15_s(make_env):
    """A 1 rad/s roll-rate step at hover settles to 5% within 0.15 s (measured: 0.13 s)."""
    env = make_env(scenario="hover", child_start=(0.0, 0.0, 10.0))
    env.reset(seed=0)
    env.set_child_state([0.0, 0.0, 10.0])
    a = hover_thrust_action(env)
    a[1] = 1.0 / env.child_params.max_body_rate[0]
    rates = []
    for _ in range(40):
        env.step(a)
        rates.append(env.truth().body_rate[0])
    rates = np.asarray(rates)
    settled = np.abs(rates - 1.0) <= 0.05
    first = int(np.argmax(settled))
    assert settled[first:].all()
    assert (first + 1) * env.control_dt <= 0.15
    assert np.max(rates) < 1.1  # overshoot under 10%


def test_circling_mother_speed_radius_and_bank():
    sc = make_scenario("circling", mother_wander_position=0.0, mother_wander_attitude=0.0)
    traj = MotherTrajectory(sc, np.random.default_rng(3))
    bank_expected = math.atan(11.5**2 / (GRAVITY * 78.0))
    assert math.degrees(bank_expected) == pytest.approx(9.8, abs=0.1)
    for t in np.linspace(0.0, 60.0, 13):
        ms = traj.state(float(t))
        assert np.linalg.norm(ms.velocity) == pytest.approx(11.5, rel=1e-9)
        assert np.linalg.norm(ms.position[:2]) == pytest.approx(78.0, rel=1e-9)
        assert ms.position[2] == pytest.approx(8.0)
        # bank: angle between the mother's z axis and the vertical, tilted into the turn
        z_m = ms.rotation[:, 2]
        assert math.acos(z_m[2]) == pytest.approx(bank_expected, abs=1e-9)
        assert z_m[:2] @ (-ms.position[:2]) > 0.0
        # nose along the velocity; the centripetal acceleration v^2/r points to the centre
        assert ms.rotation[:, 0] @ ms.velocity == pytest.approx(11.5, rel=1e-9)
        assert np.linalg.norm(ms.acceleration) == pytest.approx(11.5**2 / 78.0, rel=1e-9)


def test_mother_angular_velocity_matches_attitude_rate():
    for mode in ("hover", "circling"):
        sc = make_scenario(mode, mother_wander_attitude=0.1)
        traj = MotherTrajectory(sc, np.random.default_rng(5))
        for t in (0.3, 7.0, 21.5):
            h = 1e-5
            r0, r1 = traj.state(t - h).rotation, traj.state(t + h).rotation
            w_skew = (r1 - r0) / (2 * h) @ traj.state(t).rotation.T
            w_fd = np.array([w_skew[2, 1], w_skew[0, 2], w_skew[1, 0]])
            np.testing.assert_allclose(traj.state(t).angular_velocity, w_fd, atol=1e-6)


def test_hover_mother_wanders_slowly_near_its_point():
    sc = make_scenario("hover")
    traj = MotherTrajectory(sc, np.random.default_rng(0))
    ps = np.array([traj.state(t).position for t in np.linspace(0, 60, 601)])
    dev = np.abs(ps - np.array(sc.mother_position))
    assert dev.max() < 2 * sc.mother_wander_position and dev.max() > 0.02
    speeds = [np.linalg.norm(traj.state(t).velocity) for t in np.linspace(0, 60, 61)]
    assert max(speeds) < 0.5


def test_mother_motion_in_simulator_follows_trajectory(make_env):
    env = make_env(scenario="circling", **QUIET)
    env.reset(seed=2)
    import pybullet as pb

    for _ in range(50):
        env.step(env.hover_action)
    env.world.sync()  # the world hands PyBullet its resets lazily
    pos, _ = pb.getBasePositionAndOrientation(env.world.mother, physicsClientId=env.world.cid)
    np.testing.assert_allclose(pos, env.truth().mother.position, atol=1e-9)


def _random_state(rng, platform):
    p = platform + np.array([*rng.uniform(-1.5, 1.5, 2), rng.uniform(0.3, 3.0)])
    v = rng.normal(0.0, 3.0, 3)
    angles = rng.uniform(-0.5, 0.5, 3)
    c, s = np.cos(angles), np.sin(angles)
    rx = np.array([[1, 0, 0], [0, c[0], -s[0]], [0, s[0], c[0]]])
    ry = np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]])
    rz = np.array([[c[2], -s[2], 0], [s[2], c[2], 0], [0, 0, 1]])
    return p, v, rz @ ry @ rx, rng.normal(0.0, 1.0, 3)


@pytest.mark.parametrize("air", ["paper", "extended"])
def test_simulated_acceleration_is_the_models_at_random_states(make_env, air):
    """One physics step from random states (position near the platform, velocity, attitude,
    body rates, rotor speeds, command): the simulator's change of velocity over the step is
    the force model's acceleration. ``paper``: the documented rigid-body model
    (``state_derivative``, with the thrust and torque the rate loop and motors give).
    ``extended``: wind, downwash, ground effect and inflow on, against the dynamics
    module's own wrench (the one function the simulation applies)."""
    import copy

    from aerial_recovery_env.quadrotor import state_derivative

    kw = {} if air == "paper" else dict(wind_speed=4.0, wake_speed=1.2, ground_effect=True,
                                        inflow_thrust_gain=0.4)
    env = make_env(scenario="circling-terminal", camera=False, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(42)
    dt, cp = env.physics_dt, env.child_params
    for _ in range(25):
        mother = env.truth().mother
        p, v, r, w = _random_state(rng, mother.platform_position)
        env.set_child_state(p, v, r, w)
        env.dynamics.actuator.rotor_speeds = list(rng.uniform(300.0, 900.0, 4))
        thrust = float(rng.uniform(5.0, 30.0))
        rates = tuple(rng.uniform(-2.0, 2.0, 3))
        wind = env.truth().wind
        model = copy.deepcopy(env.dynamics)
        pos, quat, vel, angw = env.world.child_state()
        cmds = np.array([[thrust, *rates]])
        args = (cmds, True, wind, mother, env.air, env.scenario.platform_size, dt, False)
        force, torque, *_ = model.control_step(*args)(0, pos, quat, vel, angw)
        env.world.advance_child(1, env.dynamics.control_step(*args), lambda *a: True)
        _, _, vel1, angw1 = env.world.child_state()
        acc_sim = (np.asarray(vel1) - np.asarray(vel)) / dt
        np.testing.assert_allclose(acc_sim, np.asarray(force) / cp.mass, rtol=1e-9, atol=1e-9)
        if air == "paper":
            # the same from the documented equations, with the rate loop's thrust and torque
            t_b, *tau_b = _wrench(cp, model.actuator.rotor_speeds)
            _, v_dot, _, w_dot = state_derivative(cp, p, v, r, r.T @ w, t_b, tau_b, wind)
            np.testing.assert_allclose(acc_sim, v_dot, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(r.T @ np.asarray(torque), tau_b, rtol=1e-9, atol=1e-12)
            # angular: Euler's equation, integrated by Bullet (with its own gyroscopic
            # treatment, hence the looser match)
            alpha_sim = r.T @ (np.asarray(angw1) - np.asarray(angw)) / dt
            np.testing.assert_allclose(alpha_sim, w_dot, rtol=0.02, atol=0.05)


def _wrench(cp, speeds):
    """Collective thrust and body torque of rotor speeds, from the allocation matrix."""
    from aerial_recovery_env.quadrotor import allocation_matrix

    f = cp.thrust_coefficient * np.asarray(speeds) ** 2
    return allocation_matrix(cp) @ f


# --- the compiled free-flight integrator against PyBullet's -------------------------------
def test_free_flight_step_is_bullets_step_to_rounding(make_env):
    """One physics step of the compiled integrator from a tumbling state under a wrench
    equals PyBullet's step of the same body to rounding (same scheme: semi-implicit Euler
    with the gyroscopic term, the attitude by the exact rotation of the new rate)."""
    import pybullet as pb

    from aerial_recovery_env import flight
    from aerial_recovery_env.rotations import euler_to_rot, rot_to_quat

    env = make_env(scenario="hover", child_start=(0.0, 0.0, 30.0))
    env.reset(seed=0)
    world, dyn = env.world, env.dynamics
    rng = np.random.default_rng(5)
    for _ in range(20):
        p0 = rng.uniform(-5, 5, 3) + [0, 0, 30]
        q0 = rot_to_quat(euler_to_rot(*rng.uniform(-1, 1, 3)))
        v0, w0 = rng.uniform(-3, 3, 3), rng.uniform(-6, 6, 3)
        # what the compiled step applies for this state, from a fresh rate loop
        world.set_child_state(p0, q0, v0, w0)
        dyn.actuator.reset(900.0)
        cmds = np.array([[15.0, *rng.uniform(-3, 3, 3)]])
        substep = dyn.control_step(cmds, True, (1.0, 0.0, 0.0), env.ms, env.air,
                                   env.scenario.platform_size, env.physics_dt, False)
        force, torque, *_ = substep(0, tuple(p0), tuple(q0), tuple(v0), tuple(w0))
        cid = world.cid
        world.sync()  # the reset, handed to PyBullet before it is used directly
        pb.applyExternalForce(world.child, -1, force, list(p0), pb.WORLD_FRAME,
                              physicsClientId=cid)
        pb.applyExternalTorque(world.child, -1, torque, pb.WORLD_FRAME, physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)
        bullet = np.concatenate(world.child_state())
        dyn.actuator.reset(900.0)
        dyn.control_step(cmds, True, (1.0, 0.0, 0.0), env.ms, env.air,
                         env.scenario.platform_size, env.physics_dt, False)
        mine, _, flown = dyn.fly(1, tuple(p0), tuple(q0), tuple(v0), tuple(w0),
                                 env.contact_zone.array)
        assert flown == 1 and mine.shape == (flight.BODY_SIZE,)
        np.testing.assert_allclose(mine, bullet, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scenario", ["hover-terminal", "circling-terminal"])
def test_free_flight_trajectory_matches_pybullet_path(make_env, scenario):
    """Two seconds of hard manoeuvring (realistic loop: gyro noise, command latency) with
    the compiled integrator and with PyBullet every physics step: the paths part only by
    rounding (about 1e-11 m after 2 s; the bound is 1e-8)."""
    paths = []
    for free in (True, False):
        env = make_env(scenario=scenario, realistic=True, camera=False, free_flight=free)
        env.reset(seed=3)
        out = []
        for k in range(200):
            a = env.hover_action.copy()
            a[1:] += 0.3 * np.sin(0.05 * k * np.arange(1, 4))
            a[0] += 0.05 * np.sin(0.03 * k)
            _, _, term, trunc, _ = env.step(a)
            assert not (term or trunc)
            t = env.truth()
            out.append(np.concatenate([t.position, t.rotation.ravel(), t.velocity]))
        paths.append(np.array(out))
    d = np.abs(paths[0] - paths[1])
    assert d[:, 0:3].max() < 1e-8
    assert d[:, 3:12].max() < 1e-8
    assert d[:, 12:15].max() < 1e-8
    assert d[:, 0:3].max() > 0.0  # the two paths really are different integrators


@pytest.mark.parametrize("scenario", ["hover", "circling"])
def test_free_flight_test_never_skips_a_possible_contact(make_env, scenario):
    """From random states (attitude, rates) near the platform, the mother and the ground,
    wherever the environment would integrate a control step itself, PyBullet's own step of
    it under full thrust touches nothing: no contact point, so the judge's rules would have
    nothing to judge."""
    import pybullet as pb

    from aerial_recovery_env.rotations import euler_to_rot, rot_to_quat

    env = make_env(scenario=scenario)
    env.reset(seed=1)
    world, sc = env.world, env.scenario
    rng = np.random.default_rng(11)
    n = sc.substeps
    free_count = near_ground = 0
    for _ in range(600):
        ms = env.ms
        p = ms.platform_position + rng.uniform([-4, -4, -1.0], [4, 4, 1.0])
        if rng.random() < 0.3:
            p[2] = rng.uniform(0.0, 0.8)  # near the ground
        v = ms.platform_velocity + rng.uniform(-5, 5, 3)
        q = rot_to_quat(euler_to_rot(*rng.uniform(-0.8, 0.8, 3)))
        w = rng.uniform(-4, 4, 3)
        world.set_child_state(p, q, v, w)
        if env.contact_zone.possible(n, tuple(p), tuple(q), tuple(v), tuple(w), ms):
            continue
        free_count += 1
        near_ground += p[2] < env.contact_zone.near_h
        cmds = np.tile([env.child_params.max_thrust, 0.0, 0.0, 0.0], (n, 1))
        substep = env.dynamics.control_step(cmds, True, (0.0, 0.0, 0.0), ms, env.air,
                                            sc.platform_size, env.physics_dt, False)

        def after(out, pos, vel):
            assert not pb.getContactPoints(world.child, physicsClientId=world.cid)
            return False

        world.set_mother_state(ms.position, ms.quaternion, ms.velocity, ms.angular_velocity)
        world.advance_child(n, substep, after)
    assert 100 < free_count < 600 and near_ground > 10  # both answers were exercised


def test_the_world_answers_for_a_reset_child_as_pybullet_would(make_env):
    """The world holds resets back from PyBullet until it is used (``sim.py``); meanwhile
    ``child_state`` must report what PyBullet would, bit for bit, including the quaternion's
    round trip through Bullet's matrix (``rotations.bullet_quaternion``)."""
    import pybullet as pb

    from aerial_recovery_env.rotations import bullet_quaternion

    env = make_env(scenario="hover", child_start=(0.0, 0.0, 30.0))
    env.reset(seed=0)
    world = env.world
    rng = np.random.default_rng(3)
    for k in range(3000):
        q = rng.standard_normal(4)
        if k % 3 == 0:
            q[k % 4] = 0.0  # every branch of Bullet's matrix-to-quaternion conversion
        if k % 5 == 0:
            q = np.array([0.0, 0.0, 0.0, 1.0]) + 1e-9 * q
        q = q / np.linalg.norm(q) * (1.0 + 1e-12 * rng.standard_normal())
        p, v, w = rng.uniform(-50, 50, 3), rng.standard_normal(3), rng.standard_normal(3)
        world.set_child_state(p, q, v, w)
        held = world.child_state()
        assert pb.getBasePositionAndOrientation(world.child, physicsClientId=world.cid)[0] \
            != tuple(p)  # not handed over yet
        world.sync()
        assert world.child_state() == held
        assert bullet_quaternion(*q.tolist()) == held[1]


@pytest.mark.parametrize("scenario", ["hover", "circling", "cruise", "circling-fast"])
def test_mother_state_kernel_equals_the_python_path(scenario):
    """The built-in motions' state comes from one compiled call; it must give the Python
    path's numbers bit for bit (every field, at random and at control-step times)."""
    import dataclasses

    for seed in range(5):
        m = MotherTrajectory(make_scenario(scenario), np.random.default_rng(seed))
        times = np.random.default_rng(seed).uniform(0.0, 200.0, 50).tolist()
        for t in times + [k * 0.01 for k in range(50)]:
            fast, slow = m.state(t), m.path_state(t)
            for f in dataclasses.fields(fast):
                assert (np.asarray(getattr(fast, f.name), dtype=float).tobytes()
                        == np.asarray(getattr(slow, f.name), dtype=float).tobytes()), f.name
