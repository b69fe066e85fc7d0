"""The reference policy end to end (the 50-episode acceptance runs are marked slow)."""

from __future__ import annotations

import numpy as np
import pytest

from aerial_recovery_env import AerialRecoveryEnv
from baselines.control import Reference
from baselines.gust import DirectTouchdown, DisturbanceObserver, StepContext
from baselines.reference import PolicyConfig, ReferencePolicy
from train.evaluate import PolicySpec, evaluate, summarise


def test_policy_reads_only_the_documented_configuration(make_env):
    env = make_env(scenario="circling", safe_height=3.0)
    pol = ReferencePolicy.from_env(env)
    assert pol.config.safe_height == 3.0
    assert pol.config.platform_height == env.scenario.platform_height
    with pytest.raises(ValueError, match="privileged"):
        ReferencePolicy.from_env(make_env(observation="privileged"))
    with pytest.raises(ValueError, match="ctbr"):
        ReferencePolicy.from_env(make_env(action="motors"))
    with pytest.raises(ValueError, match="unknown controller"):
        ReferencePolicy(PolicyConfig(), controller="lqr")


def test_batched_predict_matches_single(make_env):
    env = make_env(scenario="hover-terminal")
    obs, _ = env.reset(seed=0)
    single, batched = ReferencePolicy.from_env(env), ReferencePolicy.from_env(env)
    for _ in range(50):
        a1, _ = single.predict(obs)
        a2, _ = batched.predict(obs[None], episode_start=np.array([False]))
        np.testing.assert_array_equal(a1, a2[0])
        obs, *_ = env.step(a1)


def test_a_float32_observation_flies_as_its_float64_widening(make_env):
    """The environment's float32 observation goes to the compiled step as it is (each entry
    widened there); the actions are those of the same observation widened to float64 first,
    bit for bit, through a circling approach and the descent."""
    env = make_env(scenario="circling")
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float32
    as32, as64 = ReferencePolicy.from_env(env), ReferencePolicy.from_env(env)
    for _ in range(600):
        a32, _ = as32.predict(obs)
        a64, _ = as64.predict(obs.astype(np.float64))
        np.testing.assert_array_equal(a32, a64)
        obs, _, term, trunc, _ = env.step(a32)
        if term or trunc:
            break


@pytest.mark.parametrize("scenario", ["hover-terminal"])
def test_reference_lands_from_the_terminal_start(scenario):
    res = evaluate(PolicySpec("reference"), scenario, episodes=1, seed=7)[0]
    assert res.outcome == "captured", res
    assert res.landing_error_m < 0.5 and res.touchdown_speed_mps < 0.5
    assert res.mpc_failures == 0


def test_vision_observation_works_with_the_reference():
    env = AerialRecoveryEnv(scenario="hover-terminal", observation="vision")
    pol = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=3)
    a, _ = pol.predict(obs)
    assert a.shape == (4,) and env.action_space.contains(a)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("scenario,rate", [("hover", 0.95), ("circling", 0.90)])
def test_acceptance_50_episodes(scenario, rate):
    """Issue 4's closed-loop acceptance on seeds 2000-2049 (not used for tuning)."""
    spec = PolicySpec("reference")
    res = evaluate(spec, scenario, episodes=50, seed=2000, jobs=2)
    s = summarise(res, spec, scenario, "state", 2000, 0.0)
    assert s["success_rate"] >= rate
    assert s["landing_error_m"]["median"] <= 0.3
    assert s["touchdown_speed_mps"]["p95"] <= 0.5
    if scenario == "circling":
        assert s["episodes_with_saturation_after_grace"] == 0


def _observer(bandwidth):
    return DisturbanceObserver(PolicyConfig(disturbance_bandwidth=bandwidth,
                                            disturbance_limit=10.0))


def _observe(obs, v, height):
    """One step of the observer alone (the pipeline's gust feature, tracking phase)."""
    z = np.zeros(3)
    ctx = StepContext(z, v, np.eye(3), z, z, z, height, "track", False)
    obs.correct(ctx, Reference(z, z, z, z))
    return obs.d_hat


@pytest.mark.parametrize("bandwidth,noise_max", [(5.0, 0.04), (10.0, 0.1)])
def test_disturbance_observer_finds_a_push_and_rolls_off_the_velocity_noise(bandwidth,
                                                                            noise_max):
    """A constant push the model does not know is found within 10 % in 5/w seconds (a
    critically damped pair: (1 + w t) exp(-w t) = 4 % there, less one step of start); the
    navigation velocity's white noise (0.05 m/s a step) leaves under 0.1 m/s^2 in the
    estimate (measured 0.03 at 5 rad/s, 0.08 at 10), where a low-passed velocity difference
    of the same bandwidth leaves 0.25-0.51."""
    rng, dt = np.random.default_rng(0), 0.01
    push = np.array([1.0, -2.0, 0.5])
    obs, v = _observer(bandwidth), np.zeros(3)
    for _ in range(round(5.0 / bandwidth / dt)):
        v = v + push * dt
        d = _observe(obs, v.copy(), 1.0)
    np.testing.assert_allclose(d, push, rtol=0.1)
    obs, est = _observer(bandwidth), []
    for _ in range(5000):
        est.append(_observe(obs, 0.05 * rng.standard_normal(3), 1.0).copy())
    assert np.std(est[500:], axis=0).max() < noise_max
    # held (and the velocity estimate restarted) below the freeze height
    held = obs.d_hat.copy()
    _observe(obs, np.full(3, 5.0), obs.freeze_height - 0.1)
    np.testing.assert_array_equal(obs.d_hat, held)


@pytest.mark.parametrize("radio", [False, True])
def test_direct_touchdown_flies_the_estimate_below_the_blind_height(make_env, radio):
    """With ``direct_touchdown`` the last part of the descent tracks the platform estimate
    (horizontally, once blended in) and sinks at the final rate relative to it: the filter's
    velocity, or with ``blind_radio_velocity`` the newest radio message's."""
    env = make_env(scenario="circling-terminal", camera=False)
    pol = ReferencePolicy.from_env(env, direct_touchdown=True, direct_blend=0.3, flare_height=0.0,
                                   blind_radio_velocity=radio)
    obs, _ = env.reset(seed=4)
    cfg, checked, apart = pol.config, 0, 0.0
    for _ in range(3000):
        a, _ = pol.predict(obs)
        pipe = pol.pipeline(0)
        direct = next(f for f in pipe.features if isinstance(f, DirectTouchdown))
        if direct.time > cfg.direct_blend:
            ref, kf = pipe.log.reference, pipe.kf
            radio_v = pipe.tracker.radio_platform_velocity()
            matched = radio_v if radio else kf.velocity
            np.testing.assert_allclose(ref.position[:2], kf.position[:2])
            np.testing.assert_allclose(ref.velocity[:2], matched[:2])
            assert ref.velocity[2] == pytest.approx(matched[2] - cfg.final_descent_rate)
            apart = max(apart, float(np.abs(radio_v - kf.velocity).max()))
            checked += 1
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert info["outcome"] == "captured", info["outcome"]
    assert checked > 50
    assert apart > 0.01  # the two sources differ, so the test tells them apart


def test_radio_platform_velocity_carries_the_message_over_its_age():
    """The radio's platform velocity: the newest message's, horizontally carried over its
    age by the filter's acceleration, vertically as sent; None before any message and once
    the newest is too old."""
    from aerial_recovery_env.sensors import STATE_LAYOUT
    from baselines.tracker import PlatformTracker

    tracker = PlatformTracker(PolicyConfig())
    o = STATE_LAYOUT.decode(np.zeros(STATE_LAYOUT.size))
    o["rotation"] = np.eye(3).ravel()
    o["radio_age"] = np.array([10.0])  # no message yet
    tracker.step(o, 0.0)
    assert tracker.radio_platform_velocity() is None
    o["mother_velocity"] = np.array([11.0, 2.0, 0.3])
    o["radio_age"] = np.array([0.05])
    tracker.step(o, 0.01)
    o["radio_age"] = np.array([0.06])  # the same message, a step older
    tracker.step(o, 0.02)
    tracker.kf.x[2] = [1.0, -2.0, 5.0]  # the filter's acceleration estimate
    np.testing.assert_allclose(tracker.radio_platform_velocity(),
                               [11.0 + 0.06, 2.0 - 0.12, 0.3])
    o["radio_age"] = np.array([0.3])  # messages lost since: too old to stand alone
    tracker.step(o, 0.03)
    assert tracker.radio_platform_velocity() is None
    assert tracker.radio_platform_velocity(max_age=0.5) is not None


def test_the_take_off_climbs_over_the_ground_whatever_the_mother_heaves(make_env):
    """The heave feed-forward moves the reference with the platform's estimated height from
    the approach on, not in the take-off, whose climb is to a height over the ground: on
    ``circling-gusty`` seed 3048 (a tuning seed) a downdraft of 4-6 m/s pushes the mother
    and the child down together 0.5 m up, and with her sink fed forward the child was
    flown into the ground at 1.77 s."""
    env = make_env(realistic=True, scenario="circling-gusty", camera=False)
    pol = ReferencePolicy.from_env(env)
    assert pol.config.heave_feedforward
    obs, _ = env.reset(seed=3048)
    while env.truth().time < 4.0:
        a, _ = pol.predict(obs)
        obs, _, term, trunc, info = env.step(a)
        assert not (term or trunc), info["outcome"]
    assert env.truth().position[2] > 1.0


def test_the_land_detector_needs_support_beyond_the_models_free_flight_error():
    from baselines.mission import Mission

    cfg = PolicyConfig()
    m = Mission(cfg)
    m.phase = "land"
    steps = round(cfg.land_detect_time * cfg.control_hz)
    # 2 s of blind descent in free flight with a 0.8 m/s^2 model error: never landed
    for _ in range(200):
        assert not m.touchdown(0.5, cfg.final_descent_rate, 0.8)
    # the sink stalls in the air (the support at its base line): not landed either
    for _ in range(50):
        assert not m.touchdown(0.5, 0.0, 0.8)
    # above the blind height, contact-like support does not count
    for _ in range(50):
        assert not m.touchdown(cfg.blind_height + 0.1, 0.0, 0.8 + 2 * cfg.land_detect_accel)
    # stalled and supported beyond the base line: landed after land_detect_time, for good
    for k in range(1, steps + 1):
        landed = m.touchdown(0.1, 0.0, 0.8 + 2 * cfg.land_detect_accel)
        assert landed == (k >= steps)
    assert m.phase == "landed" and m.touchdown(0.1, 0.3, 0.0)
    off = Mission(PolicyConfig(land_detect=False))
    off.phase = "land"
    assert not any(off.touchdown(0.1, 0.0, 5.0) for _ in range(100))


@pytest.mark.slow
@pytest.mark.parametrize("scenario,rate", [("hover", 0.98), ("circling", 0.95)])
def test_acceptance_realistic_loop_vision(scenario, rate):
    """Issue 13's acceptance: the realistic defaults, vision observations, seeds 2000-2049."""
    spec = PolicySpec("reference")
    res = evaluate(spec, scenario, "vision", episodes=50, seed=2000, jobs=2)
    s = summarise(res, spec, scenario, "vision", 2000, 0.0)
    assert s["success_rate"] >= rate
    assert s["landing_error_m"]["median"] <= 0.25
    assert s["touchdown_speed_mps"]["p95"] <= 0.45


ISSUE15 = {
    # scenario: (success, first attempt, median landing error, p95 touchdown speed)
    "circling": (0.98, 0.95, 0.15, 0.35),
    "circling-fast": (0.90, None, None, None),
    "circling-terminal": (0.95, None, None, None),
    "randomized": (0.90, None, None, None),
    "circling-gusty": (0.95, None, None, None),
    "hover-gusty": (0.95, None, None, None),
    "cruise": (0.95, None, None, None),
    "hover": (0.99, None, None, None),
}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(ISSUE15))
def test_acceptance_scenario_suite(scenario):
    """Issue 15's targets for the default reference: vision, seeds 2000-2049 (tuned on
    3000-3011). Every scenario meets them since commit ada0bf3 (``circling-gusty`` and
    ``randomized`` had failed at 00a4336 and were marked to fail, strictly, until then)."""
    success, first, median_error, p95_touchdown = ISSUE15[scenario]
    spec = PolicySpec("reference")
    res = evaluate(spec, scenario, "vision", episodes=50, seed=2000, jobs=2)
    s = summarise(res, spec, scenario, "vision", 2000, 0.0)
    assert s["success_rate"] >= success, s["diagnosis"]
    if first is not None:
        assert s["first_attempt_success_rate"] >= first
    if median_error is not None:
        assert s["landing_error_m"]["median"] <= median_error
    if p95_touchdown is not None:
        assert s["touchdown_speed_mps"]["p95"] <= p95_touchdown


@pytest.mark.parametrize("follow", [True, False])
def test_landed_idle_commands_the_measured_rate(make_env, follow):
    """Once landed the collective is zero; with ``idle_follows_rate`` (the default presets)
    the rates commanded are the measured ones, so the autopilot's rate loop, whose mixer
    keeps roll and pitch torque first, has nothing to fight; without it they are zero."""
    env = make_env(realistic=True, scenario="hover-terminal", camera=False)
    pol = ReferencePolicy.from_env(env, idle_follows_rate=follow)
    assert ReferencePolicy.from_env(env).config.idle_follows_rate
    obs, _ = env.reset(seed=3)
    layout, landed = env.unwrapped.layout, 0
    for _ in range(3000):
        action, _ = pol.predict(obs)
        if pol.pipeline(0).phase == "landed":
            rate = layout.decode(obs)["body_rate"]
            want = pol.pipeline(0).scaling.encode(0.0, rate if follow else np.zeros(3))
            np.testing.assert_array_equal(action, want)
            assert action[0] == -1.0
            landed += 1
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    assert landed > 0


@pytest.mark.parametrize("scenario", ["circling", "circling-gusty"])
def test_the_default_reference_flies_the_turn_and_the_papers_does_not(make_env, scenario):
    """The default presets carry each radio message to the banked mother's platform and hand
    the generator the turn's jerk, ``-w^2 v`` (``baselines.tracker``); the paper's do
    neither. On the 11.5 m/s circle of 78 m that jerk is 0.25 m/s^3 against the velocity."""
    env = make_env(scenario=scenario)
    default = ReferencePolicy.from_env(env)
    paper = ReferencePolicy.from_env(env, preset="paper")
    assert default.config.banked_platform and default.config.mpc.jerk_reference
    assert not (paper.config.banked_platform or paper.config.mpc.jerk_reference)
    obs, _ = env.reset(seed=3)
    default.predict(obs)
    pipe = default.pipeline(0)
    handed = []
    for _ in range(600):
        obs, *_ = env.step(default.predict(obs)[0])
        # what the step handed the generator (the compiled step's copy: tests/test_command.py
        # checks it is the Python step's, the tracker's turn_jerk)
        handed.append(pipe.compiled.turn_j.copy())
    np.testing.assert_array_equal(handed[-1], pipe.tracker.turn_jerk())
    v = pipe.kf.velocity
    w = 11.5 / 78.0
    j = handed[-1]
    assert j[2] == 0.0
    np.testing.assert_allclose(np.hypot(j[0], j[1]), w * w * 11.5, rtol=0.3)
    assert j[:2] @ v[:2] < -0.9 * np.hypot(*j[:2]) * np.hypot(*v[:2])
