"""Tracking controllers: zero-error behaviour, flatness feedforward, Table 4 ordering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_recovery_env.config import GRAVITY
from baselines.control import (
    Reference,
    SE3Controller,
    SE3Gains,
    flat_attitude,
    flat_body_rates,
    make_controller,
    tune_se3,
)
from baselines.pid import CascadedPID
from train.reproduce import table4, table5

DRAG = (0.45, 0.35, 0.0)


@pytest.mark.parametrize("name", ["se3_drag", "se3", "pid"])
def test_zero_error_at_hover_commands_hover_thrust_and_zero_rates(name):
    ctrl = make_controller(name, 1.0, DRAG)
    p = np.array([3.0, -2.0, 5.0])
    for yaw in (0.0, 1.2):
        r = flat_attitude(np.zeros(3), np.zeros(3), yaw, DRAG)[0]
        ref = Reference(p, np.zeros(3), np.zeros(3), np.zeros(3), yaw, 0.0)
        cmd = ctrl(p, np.zeros(3), r, ref)
        assert cmd.thrust == pytest.approx(GRAVITY, abs=1e-9)
        np.testing.assert_allclose(cmd.body_rate, 0.0, atol=1e-9)


def _circle(t, radius=10.0, w=1.0):
    s, c = math.sin(w * t), math.cos(w * t)
    return Reference(np.array([radius * s, radius * c, 5.0]),
                     np.array([radius * w * c, -radius * w * s, 0.0]),
                     np.array([-radius * w * w * s, -radius * w * w * c, 0.0]),
                     np.array([-radius * w**3 * c, radius * w**3 * s, 0.0]),
                     0.3 * t, 0.3)


@pytest.mark.parametrize("drag", [DRAG, (0.0, 0.0, 0.0)])
def test_feedforward_rates_match_finite_differences_of_the_flat_attitude(drag):
    h = 1e-5
    for t in (0.0, 0.7, 2.9):
        ref = _circle(t)
        r0 = flat_attitude(ref.acceleration, ref.velocity, ref.yaw, drag)[0]
        rp = flat_attitude(_circle(t + h).acceleration, _circle(t + h).velocity,
                           _circle(t + h).yaw, drag)[0]
        rm = flat_attitude(_circle(t - h).acceleration, _circle(t - h).velocity,
                           _circle(t - h).yaw, drag)[0]
        w = r0.T @ (rp - rm) / (2 * h)
        w_fd = np.array([w[2, 1], w[0, 2], w[1, 0]])
        np.testing.assert_allclose(flat_body_rates(ref, drag), w_fd, atol=1e-5)


def test_table4_ordering_and_drag_compensation():
    t4 = table4(seconds=25.0)
    xy = {k: float(np.mean(v["mae"][:2])) for k, v in t4.items()}
    assert not any(v["crashed"] for v in t4.values())
    assert xy["se3_drag"] < xy["se3"] < xy["pid"]
    assert xy["se3_drag"] <= 0.6 * xy["se3"]  # drag compensation cuts x-y MAE by >= 40%
    assert max(t4["se3_drag"]["mae"][:2]) <= 0.2
    assert isinstance(make_controller("pid", 1.0, DRAG), CascadedPID)


def test_table4_on_the_navigation_solution_keeps_the_ordering():
    """Fed by the navigation solution (GPS drift and noise), as the paper's controllers ran
    on PX4's estimator, under the realistic loop: the ordering holds and drag compensation
    still halves the x-y error."""
    t4 = table4(seconds=20.0, feedback="navigation", seeds=(0,))
    xy = {k: float(np.mean(v["mae"][:2])) for k, v in t4.items()}
    assert not any(v["crashed"] for v in t4.values())
    assert xy["se3_drag"] < xy["se3"] < xy["pid"]
    assert xy["se3_drag"] <= 0.5 * xy["se3"]
    truth = table4(seconds=20.0, seeds=(0,))["se3_drag"]
    # the estimator's error comes on top of the loop's own (lag and the drawn vehicle)
    assert xy["se3_drag"] > float(np.mean(truth["mae"][:2]))


def test_table5_mpc_generator_on_the_circle():
    t5 = table5(seconds=15.0)
    assert t5["mpc_failures"] == 0
    assert max(t5["mpc"]["mae"][:2]) < 0.2 and max(t5["tracking"]["mae"][:2]) < 0.25


def test_tables_attitude_gain_is_unstable_here():
    """Why K_R differs from Table 2 (see baselines/control.py): with K_R = 1 the child
    cannot follow the circle and crashes or ends far off. (A controller instance goes in
    where a registry name would.)"""
    from train.reproduce import track_circle

    slow = SE3Controller(1.0, DRAG, SE3Gains(k_r=(1.0, 1.0, 1.0)))
    r = track_circle(slow, seconds=20.0)
    assert r["crashed"] or np.mean(r["mae"][:2]) > 1.0


def test_horizontal_gains_retune_only_x_and_y_and_bad_ones_are_named():
    """PolicyConfig.horizontal_gains: the pipeline's SE(3) controller gets the new x/y
    position and velocity gains (its command to an x/y error scales with them; z and the
    attitude gain keep Table 2's and ours); a wrong setting says what it wants."""
    from baselines.reference import ReferencePipeline
    from baselines.settings import PolicyConfig

    base = ReferencePipeline(PolicyConfig()).controller
    tuned = ReferencePipeline(PolicyConfig(horizontal_gains=(4.5, 2.5))).controller
    assert tuned.gains == SE3Gains((4.5, 4.5, 13.5), (2.5, 2.5, 6.0), base.gains.k_r)
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    r = np.eye(3)
    # a small x offset: the commanded pitch rate is k_R times the tilt the gain asks for
    w_base = base(np.array([0.01, 0.0, 0.0]), np.zeros(3), r, ref).body_rate[1]
    w_tuned = tuned(np.array([0.01, 0.0, 0.0]), np.zeros(3), r, ref).body_rate[1]
    assert w_tuned / w_base == pytest.approx(4.5 / 6.78, rel=1e-3)
    # a z offset: unchanged
    assert (tuned(np.array([0.0, 0.0, 0.1]), np.zeros(3), r, ref).thrust
            == base(np.array([0.0, 0.0, 0.1]), np.zeros(3), r, ref).thrust)
    with pytest.raises(ValueError, match="horizontal_gains must be \\(k_pos, k_vel\\)"):
        ReferencePipeline(PolicyConfig(horizontal_gains=(4.5,)))
    with pytest.raises(ValueError, match="two positive gains"):
        ReferencePipeline(PolicyConfig(horizontal_gains=(4.5, -1.0)))
    with pytest.raises(ValueError, match="applies to the SE\\(3\\) controllers"):
        ReferencePipeline(PolicyConfig(horizontal_gains=(4.5, 2.5)), controller="pid")


def test_default_reference_softens_the_se3_gains_and_pid_keeps_its_own():
    """The default presets fly the SE(3) law at (4.5, 2.5) horizontally, the paper's at
    Table 2's; the windy default inverts the rotor drag at the commanded attitude, the calm
    one and the paper's at the reference's. The PID comparison law is built from the same
    presets without the SE(3) settings (on a windy mission too), but an explicit
    horizontal_gains with it is still refused."""
    import gymnasium as gym

    from baselines.presets import PRESETS
    from baselines.reference import ReferencePolicy
    from baselines.settings import PolicyConfig

    for preset, on in (("tracking", False), ("tracking-gust", True), ("paper", False)):
        assert PolicyConfig(**PRESETS[preset]).drag_at_command is on
    windy = gym.make("AerialRecovery-v0", scenario="circling-gusty")
    try:
        assert ReferencePolicy.from_env(windy).config.drag_at_command is True
        pid = ReferencePolicy.from_env(windy, controller="pid")
        assert pid.config.drag_at_command is False
        obs, _ = windy.reset(seed=0)
        pid.predict(obs)  # builds its pipeline: no error
        with pytest.raises(ValueError, match="drag_at_command applies to the SE\\(3\\)"):
            ReferencePolicy.from_env(windy, controller="pid", drag_at_command=True).predict(obs)
    finally:
        windy.close()
    env = gym.make("AerialRecovery-v0", scenario="circling")
    try:
        for preset, gains in (("tracking", (4.5, 2.5)), ("tracking-gust", (4.5, 2.5)),
                              ("paper", None)):
            assert ReferencePolicy.from_env(env, preset=preset).config.horizontal_gains \
                == gains
        assert ReferencePolicy.from_env(env).config.horizontal_gains == (4.5, 2.5)
        pid = ReferencePolicy.from_env(env, controller="pid")
        assert pid.config.horizontal_gains is None
        assert pid.config.track_q == ReferencePolicy.from_env(env).config.track_q
        obs, _ = env.reset(seed=0)
        pid.predict(obs)  # builds its pipeline: no error
        bad = ReferencePolicy.from_env(env, controller="pid", horizontal_gains=(4.5, 2.5))
        with pytest.raises(ValueError, match="applies to the SE\\(3\\) controllers"):
            bad.predict(obs)
    finally:
        env.close()


def test_min_lift_bounds_the_vertical_command_only_where_it_binds():
    """PolicyConfig.min_lift: where the reference asks for nearly free fall, the SE(3)
    law's thrust direction is set by the small horizontal part and tips far over; with the
    bound its vertical component is held (a level child's thrust is then mass x min_lift and
    the tilt asked is atan(a_x / min_lift)); where it does not bind, the command is the same
    bit for bit; a bound outside [0, g) or on another law is named."""
    from baselines.reference import ReferencePipeline
    from baselines.settings import PolicyConfig

    assert ReferencePipeline(PolicyConfig()).controller.min_lift == -math.inf
    assert ReferencePipeline(PolicyConfig(min_lift=2.0)).controller.min_lift == 2.0
    free, held = SE3Controller(1.0, (0.0, 0.0, 0.0)), SE3Controller(1.0, (0.0, 0.0, 0.0))
    tune_se3(held, min_lift=2.0)
    r, p = np.eye(3), np.zeros(3)
    fall = Reference(p, np.zeros(3), np.array([1.0, 0.0, -GRAVITY + 0.5]), np.zeros(3))
    c_free, c_held = free(p, np.zeros(3), r, fall), held(p, np.zeros(3), r, fall)
    assert c_free.thrust == pytest.approx(0.5, abs=1e-6)
    assert c_held.thrust == pytest.approx(2.0, abs=1e-6)
    # a level child: the pitch rate asked is k_R sin(tilt asked), atan(1 / 0.5) or atan(1 / 2)
    k_r = held.gains.k_r[1]
    assert c_free.body_rate[1] == pytest.approx(k_r * math.sin(math.atan(1.0 / 0.5)), rel=1e-6)
    assert c_held.body_rate[1] == pytest.approx(k_r * math.sin(math.atan(1.0 / 2.0)), rel=1e-6)
    calm = Reference(p, np.zeros(3), np.array([1.0, 0.0, -1.0]), np.zeros(3))
    a, b = free(p, np.zeros(3), r, calm), held(p, np.zeros(3), r, calm)
    assert a.thrust == b.thrust and np.array_equal(a.body_rate, b.body_rate)
    for bad in (-1.0, GRAVITY, math.nan):
        with pytest.raises(ValueError, match="min_lift must be in"):
            ReferencePipeline(PolicyConfig(min_lift=bad))
    with pytest.raises(ValueError, match="min_lift applies to the SE\\(3\\) controllers"):
        ReferencePipeline(PolicyConfig(min_lift=2.0), controller="pid")


def test_drag_at_command_inverts_the_drag_at_the_attitude_it_commands():
    """PolicyConfig.drag_at_command: on the reference the two laws command the same; off it,
    at 15 m/s with a position error, the drag-at-command law's attitude and thrust make the
    nominal model's acceleration (thrust, gravity, the rotor drag at that attitude) equal to
    the commanded one, a_ref - K_pos e_p - K_vel e_v, while Table 2's law, which adds the
    reference attitude's drag, misses it by the change of drag its own tilt makes."""
    from baselines.control import model_acceleration
    from baselines.reference import ReferencePipeline
    from baselines.settings import PolicyConfig

    table2, at_cmd = SE3Controller(1.0, DRAG), SE3Controller(1.0, DRAG)
    tune_se3(at_cmd, drag_at_command=True)
    v_ref, a_ref = np.array([15.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    ref = Reference(np.zeros(3), v_ref, a_ref, np.zeros(3))
    r_ref, _ = flat_attitude(a_ref, v_ref, 0.0, DRAG)
    a, b = table2(np.zeros(3), v_ref, r_ref, ref), at_cmd(np.zeros(3), v_ref, r_ref, ref)
    assert b.thrust == pytest.approx(a.thrust, rel=1e-9)
    np.testing.assert_allclose(b.body_rate, a.body_rate, atol=1e-9)
    # 1 m behind and 0.5 m to the right of the reference, flying the reference's velocity
    p = np.array([-1.0, -0.5, 0.0])
    gains = at_cmd.gains
    a_cmd = a_ref - np.asarray(gains.k_pos) * p
    r_cmd, lift = flat_attitude(a_cmd, v_ref, 0.0, DRAG)
    # at the commanded attitude the law's attitude error is nil: only the feed-forward rates
    c = at_cmd(p, v_ref, r_cmd, ref)
    np.testing.assert_allclose(c.body_rate, flat_body_rates(ref, DRAG), atol=1e-9)
    assert c.thrust == pytest.approx(lift, rel=1e-12)
    np.testing.assert_allclose(model_acceleration(r_cmd, v_ref, c.thrust, 1.0, DRAG), a_cmd,
                               atol=1e-9)
    # Table 2's law: z_des along a_cmd + g z_W + R_ref D R_ref^T v_ref (module docstring); at
    # that attitude its rates are the feed-forward alone, and the model misses a_cmd by the
    # drag its tilt changed
    drag_ref = -model_acceleration(r_ref, v_ref, 0.0, 1.0, DRAG) - GRAVITY * np.eye(3)[2]
    a_des = a_cmd + GRAVITY * np.eye(3)[2] + drag_ref
    z = a_des / np.linalg.norm(a_des)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    r_t2 = np.column_stack([x, np.cross(z, x), z])
    t2 = table2(p, v_ref, r_t2, ref)
    np.testing.assert_allclose(t2.body_rate, flat_body_rates(ref, DRAG), atol=1e-9)
    assert t2.thrust == pytest.approx(np.linalg.norm(a_des), rel=1e-12)
    miss = model_acceleration(r_t2, v_ref, t2.thrust, 1.0, DRAG) - a_cmd
    drag_t2 = -model_acceleration(r_t2, v_ref, 0.0, 1.0, DRAG) - GRAVITY * np.eye(3)[2]
    np.testing.assert_allclose(miss, drag_ref - drag_t2, atol=1e-9)
    assert np.linalg.norm(miss) > 2.0   # 2.6 m/s^2 here, of the 7.6 the feedback asks
    assert ReferencePipeline(PolicyConfig()).controller.drag_at_command is False
    assert ReferencePipeline(PolicyConfig(drag_at_command=True)).controller.drag_at_command
    with pytest.raises(ValueError, match="drag_at_command must be True or False"):
        ReferencePipeline(PolicyConfig(drag_at_command=1))
    with pytest.raises(ValueError, match="drag_at_command applies to the SE\\(3\\)"):
        ReferencePipeline(PolicyConfig(drag_at_command=True), controller="pid")


def test_reference_ahead_is_the_constant_jerk_extrapolation():
    p, v = np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 2.0])
    a, j = np.array([3.0, 1.0, -2.0]), np.array([10.0, -5.0, 4.0])
    t = 0.3
    r = Reference(p, v, a, j, 0.1, 2.0).ahead(t)
    np.testing.assert_allclose(r.position, p + v * t + a * t**2 / 2 + j * t**3 / 6, atol=1e-12)
    np.testing.assert_allclose(r.velocity, v + a * t + j * t**2 / 2, atol=1e-12)
    np.testing.assert_allclose(r.acceleration, a + j * t, atol=1e-12)
    assert np.array_equal(r.jerk, j) and r.yaw == pytest.approx(0.7) and r.yaw_rate == 2.0




def test_the_commands_in_flight_carry_the_state_over_the_latency():
    """CommandsInFlight flies the nominal model through the commands it holds: the oldest
    for what is left of the window, the rest for a control step each."""
    from baselines.lead import CommandsInFlight

    m, dt, tau = 1.5, 0.01, 0.025
    flight = CommandsInFlight(tau, dt, m, (0.0, 0.0, 0.0))
    p, v, r = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, -0.2]), np.eye(3)
    assert flight.ahead(p, v, r)[0] is p   # nothing sent: the state as it is
    w = np.array([0.0, 0.0, 0.4])
    for _ in range(5):   # the window holds the last three
        flight.record(m * (GRAVITY + 2.0), w)
    q, u, rr = flight.ahead(p, v, r)
    # level, yawing only: 2 m/s^2 up over the whole 25 ms, the yaw turned by 0.4 rad/s x 25 ms
    np.testing.assert_allclose(u, v + [0.0, 0.0, 2.0 * tau], atol=1e-12)
    np.testing.assert_allclose(q, p + v * tau + [0.0, 0.0, tau**2], atol=1e-12)
    assert math.atan2(rr[1, 0], rr[0, 0]) == pytest.approx(0.4 * tau, abs=1e-12)
    flight.reset()
    flight.record(m * (GRAVITY + 2.0), np.zeros(3))   # one command: one step of it
    np.testing.assert_allclose(flight.ahead(p, v, r)[1], v + [0.0, 0.0, 2.0 * dt], atol=1e-12)


class _Spy(SE3Controller):
    calls: list = []   # a class attribute: the pipeline's copy of the spy still writes here

    def __call__(self, p, v, r, ref, dt=0.01):
        cmd = super().__call__(p, v, r, ref, dt)
        type(self).calls.append((p.copy(), v.copy(), r.copy(), ref, cmd.thrust))
        return cmd


def _fly_spied(env, cfg, steps):
    """The pipeline flying ``env`` for ``steps`` with a spy controller: each step's decoded
    observation (with the phase it was flown in), the controller's calls, as (step, p, v, r,
    ref, thrust), and each step's truth."""
    from aerial_recovery_env.sensors import STATE_LAYOUT
    from baselines.reference import ReferencePipeline

    pipe = ReferencePipeline(cfg, _Spy(cfg.mass, cfg.drag))
    obs, _ = env.reset(seed=3)
    seen, calls, truth = [], [], []
    for k in range(steps):
        truth.append(env.unwrapped.truth())
        seen.append(STATE_LAYOUT.decode(np.asarray(obs, dtype=np.float64)))
        _Spy.calls = []
        obs, *_ = env.step(pipe.step(seen[-1]))
        seen[-1]["phase"] = pipe.phase
        calls += [(k, *c) for c in _Spy.calls]
    return seen, calls, truth


def test_the_latency_lead_hands_the_controller_the_state_when_its_command_acts():
    """PolicyConfig.lead_min_latency: on a 30 ms link (no jitter, three control steps), the
    position, velocity and attitude the controller is handed are the child's true ones three
    steps later, much nearer than the navigation state it was handed without the lead; the
    reference is taken that far along. from_env reads the link's nominal latency (its
    latency plus the jitter's mean); a latency out of range is named."""
    import dataclasses

    import gymnasium as gym

    from baselines.reference import ReferencePipeline
    from baselines.settings import PolicyConfig

    exact = dict(nav_position_noise=0.0, nav_position_bias=0.0, nav_velocity_noise=0.0,
                 nav_attitude_noise=0.0, nav_rate_noise=0.0)
    env = gym.make("AerialRecovery-v0", scenario="circling", camera=False,
                   command_latency=0.03, command_jitter=0.0, **exact)
    try:
        jittery = gym.make("AerialRecovery-v0", scenario="circling", camera=False,
                           command_latency=0.03, command_jitter=0.01)
        assert PolicyConfig.from_env(jittery).link_latency == pytest.approx(
            0.03 + 0.01 * math.sqrt(2.0 / math.pi))
        jittery.close()
        off = PolicyConfig.from_env(env, preset="paper")
        assert off.link_latency == pytest.approx(0.03) and off.lead_min_latency is None
        on = dataclasses.replace(off, lead_min_latency=0.03)
        seen_off, calls_off, truth_off = _fly_spied(env, off, 900)
        seen_on, calls_on, truth_on = _fly_spied(env, on, 900)
    finally:
        env.close()
    # no lead on the ground (the takeoff): both fly the same up to its end, and at the first
    # command after it the reference is taken 30 ms along
    first = next(i for i, c in enumerate(calls_off) if seen_off[c[0]]["phase"] != "takeoff")
    assert first > 0 and calls_on[first][0] == calls_off[first][0]
    for a, b in zip(calls_on[:first], calls_off[:first]):
        assert a[0] == b[0] and a[-1] == b[-1] and np.array_equal(a[1], b[1])
    for got, want in zip(calls_on[first][4].__dict__.values(),
                         calls_off[first][4].ahead(0.03).__dict__.values()):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)

    def errors(calls, truth, seen):
        out = []
        for k, p, v, r, _, _ in calls:
            if seen[k]["phase"] != "takeoff" and k + 3 < len(truth):
                t = truth[k + 3]
                out.append((np.linalg.norm(p - t.position), np.linalg.norm(v - t.velocity),
                            np.linalg.norm(r - t.rotation)))
        return np.median(np.array(out), axis=0)

    lead, plain = errors(calls_on, truth_on, seen_on), errors(calls_off, truth_off, seen_off)
    assert np.all(lead < plain / 3.0), (lead, plain)
    for bad in (-0.01, 2.0, math.nan):
        with pytest.raises(ValueError, match="link_latency must be in"):
            PolicyConfig(link_latency=bad)
        with pytest.raises(ValueError, match="lead_min_latency must be in"):
            PolicyConfig(lead_min_latency=bad)
    # the default presets lead from a 40 ms link on, not on the default 20 ms one
    for preset in ("tracking", "tracking-gust"):
        cfg = PolicyConfig.from_env(env, preset=preset)
        assert cfg.lead_min_latency == 0.04 and ReferencePipeline(cfg).flight is None
        assert ReferencePipeline(dataclasses.replace(cfg, link_latency=0.05)).flight is not None
    # under the threshold the pipeline flies without the lead
    assert ReferencePipeline(dataclasses.replace(on, lead_min_latency=0.031)).flight is None
    assert ReferencePipeline(on).flight is not None and ReferencePipeline(off).flight is None
