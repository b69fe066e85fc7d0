"""Wind, Dryden turbulence, the mother's airflow, radio and camera faults, the scenario suite."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from aerial_recovery_env import AerialRecoveryEnv, make_scenario
from aerial_recovery_env.config import GRAVITY
from aerial_recovery_env.randomization import randomize
from aerial_recovery_env.sensors import RadioLink
from aerial_recovery_env.wind import (
    DrydenTurbulence,
    downwash,
    dryden_parameters,
    dryden_psd,
    ground_effect_ratio,
)

DT = 0.01


def test_dryden_parameters_follow_mil_f_8785c():
    sigma, length = dryden_parameters("moderate", 8.0)
    h_ft = 8.0 / 0.3048
    k = 0.177 + 0.000823 * h_ft
    assert sigma[2] == pytest.approx(0.1 * 30 * 0.514444)          # sigma_w = 0.1 W20
    assert sigma[0] == sigma[1] == pytest.approx(sigma[2] / k**0.4)
    assert length[2] == pytest.approx(8.0)                          # L_w = h
    assert length[0] == pytest.approx(h_ft / k**1.2 * 0.3048)
    light, _ = dryden_parameters("light", 8.0)
    severe, _ = dryden_parameters("severe", 8.0)
    np.testing.assert_allclose(light * 2, sigma)
    np.testing.assert_allclose(severe, sigma * 1.5)
    assert np.all(dryden_parameters("none", 8.0)[0] == 0)
    with pytest.raises(ValueError, match="unknown turbulence level 'extreme'"):
        dryden_parameters("extreme", 8.0)


@pytest.fixture(scope="module")
def long_gust_sample():
    """4000 s of moderate turbulence at 8 m and 11.5 m/s, in the flow axes."""
    d = DrydenTurbulence("moderate", 8.0, 11.5, 0.7, DT, np.random.default_rng(7))
    n = 400_000
    g = np.empty((n, 3))
    for k in range(n):
        g[k] = d.step()
    return d, np.array([d.flow_axes(x) for x in g])


def test_dryden_variance(long_gust_sample):
    """Std within 10 % (u, v: correlation time 4.8 s) and 5 % (w: 0.7 s) over 4000 s; the
    estimate's own spread is about 2.5 % and 1 % (sqrt(tau / T))."""
    d, f = long_gust_sample
    std = f.std(axis=0)
    np.testing.assert_allclose(std[:2], d.sigma[:2], rtol=0.10)
    assert std[2] == pytest.approx(d.sigma[2], rel=0.05)
    # the axes are independent
    c = np.corrcoef(f.T)
    assert abs(c[0, 1]) < 0.05 and abs(c[0, 2]) < 0.05 and abs(c[1, 2]) < 0.05


def test_dryden_spectrum_matches_the_form(long_gust_sample):
    """Welch estimate vs the analytic one-sided spectrum, averaged over octave bands from
    0.1 to 6.4 Hz: each band within 20 %, the mean of the bands within 5 %."""
    d, f = long_gust_sample
    for i in range(3):
        fr, p = welch(f[:, i], fs=1.0 / DT, nperseg=2**13)
        theory = 2.0 * math.pi * dryden_psd(2.0 * math.pi * fr, d.sigma[i], d.length[i],
                                            d.airspeed, longitudinal=i == 0)
        ratios = []
        lo = 0.1
        while lo < 6.4:
            m = (fr >= lo) & (fr < 2 * lo)
            ratios.append(p[m].mean() / theory[m].mean())
            lo *= 2
        ratios = np.array(ratios)
        assert np.all(np.abs(ratios - 1.0) < 0.20), (i, ratios)
        assert abs(ratios.mean() - 1.0) < 0.05, (i, ratios)


def test_same_seed_same_gusts_and_none_is_calm():
    a = DrydenTurbulence("severe", 4.0, 5.0, 0.0, DT, np.random.default_rng(3))
    b = DrydenTurbulence("severe", 4.0, 5.0, 0.0, DT, np.random.default_rng(3))
    ga = [a.step().copy() for _ in range(500)]
    gb = [b.step().copy() for _ in range(500)]
    np.testing.assert_array_equal(ga, gb)
    calm = DrydenTurbulence("none", 4.0, 5.0, 0.0, DT, np.random.default_rng(3))
    assert all(np.all(calm.step() == 0.0) for _ in range(10))


def _drift(make_env, wind_dir: float, axis: int, drag: float) -> None:
    """An uncontrolled, level child (thrust = weight, zero body rates) in a steady wind
    accelerates as m D (w - v): v(t) = w (1 - exp(-D t)), x(t) = w (t - (1 - exp(-D t)) / D)."""
    w = 5.0
    env = make_env(scenario="hover", camera=False, wind_speed=w, wind_direction=wind_dir)
    env.reset(seed=0)
    p0 = np.array([-30.0, -30.0, 20.0])
    env.set_child_state(p0)
    a = env.hover_action.copy()
    a[0] = 2.0 * env.child_params.mass * GRAVITY / env.child_params.max_thrust - 1.0
    t_end = 3.0
    for _ in range(int(t_end * 100)):
        env.step(a)
    v_exp = w * (1.0 - math.exp(-drag * t_end))
    x_exp = w * (t_end - (1.0 - math.exp(-drag * t_end)) / drag)
    assert env.truth().velocity[axis] == pytest.approx(v_exp, rel=0.02)
    assert env.truth().position[axis] - p0[axis] == pytest.approx(x_exp, rel=0.02)
    assert abs(env.truth().position[2] - p0[2]) < 0.05
    other = 1 - axis
    assert abs(env.truth().position[other] - p0[other]) < 0.02


def test_steady_wind_drifts_an_uncontrolled_child_along_x(make_env):
    _drift(make_env, 0.0, 0, 0.45)


def test_steady_wind_drifts_an_uncontrolled_child_along_y(make_env):
    _drift(make_env, math.pi / 2, 1, 0.35)


def _radio(**kw) -> RadioLink:
    return RadioLink(make_scenario("hover", **kw), np.random.default_rng(1))


def _deliveries(link: RadioLink, seconds: float, dt: float = 0.001) -> list[tuple[float, float]]:
    """(arrival time, stamp) of every message that arrived, polled every ``dt``."""
    out = []
    last = None
    for k in range(int(seconds / dt)):
        t = k * dt
        link.update(t, np.zeros(3), np.zeros(3))
        if link.latest is not None and link.latest is not last:
            out.append((t, link.latest.stamp))
            last = link.latest
    return out


def test_latency_delays_messages_by_the_configured_time():
    for latency in (0.0, 0.05, 0.3):
        d = _deliveries(_radio(radio_latency=latency, radio_loss=0.0), 5.0)
        delays = np.array([a - s for a, s in d])
        assert len(d) >= (5.0 - latency) * 20 - 2
        np.testing.assert_allclose(delays, latency, atol=1.01e-3)


def test_jitter_adds_a_half_normal_delay_in_order():
    d = _deliveries(_radio(radio_latency=0.05, radio_loss=0.0, radio_jitter=0.02,
                           radio_rate_hz=5.0), 400.0)
    delays = np.array([a - s for a, s in d]) - 0.05
    assert delays.min() >= -1e-9
    assert delays.mean() == pytest.approx(0.02 * math.sqrt(2 / math.pi), rel=0.1)
    stamps = [s for _, s in d]
    assert stamps == sorted(stamps)


def test_loss_bursts_and_outage():
    link = _radio(radio_loss=0.0, radio_burst_rate=0.5, radio_burst_duration=1.0)
    _deliveries(link, 600.0, dt=0.01)
    # renewal process: bursts of mean 1 s start at 0.5/s while the link is up
    expected = 0.5 * 1.0 / (1.0 + 0.5 * 1.0)
    assert link.lost / link.sent == pytest.approx(expected, abs=0.06)
    link = _radio(radio_loss=0.0, radio_outage_start=2.0, radio_outage_duration=3.0)
    d = _deliveries(link, 8.0)
    stamps = np.array([s for _, s in d])
    assert not np.any((stamps >= 2.0) & (stamps < 5.0))
    assert np.any(stamps < 2.0) and np.any(stamps >= 5.0)


def test_radio_age_in_the_observation_reflects_latency(make_env):
    env = make_env(scenario="hover-terminal", camera=False, radio_latency=0.25, radio_loss=0.0)
    obs, _ = env.reset(seed=0)
    ages = []
    for _ in range(300):
        obs, *_ = env.step(env.hover_action)
        ages.append(env.layout.decode(obs)["radio_age"][0])
    ages = np.array(ages[50:])
    assert ages.min() == pytest.approx(0.25, abs=0.011)
    assert ages.max() <= 0.25 + 1.0 / 20.0 + 0.011


def test_downwash_and_ground_effect_forms():
    assert downwash(0.0, 0.0, 1.2, 1.0) == pytest.approx(1.2)
    assert downwash(1.0, 0.0, 1.2, 1.0) == pytest.approx(1.2 * (1 - 1 / math.sqrt(2)))
    assert downwash(0.0, 1.0, 1.2, 1.0) == pytest.approx(1.2 / math.e)
    assert downwash(50.0, 0.0, 1.2, 1.0) < 0.001
    assert downwash(1.0, 0.0, 0.0, 1.0) == 0.0
    r = 0.127
    assert ground_effect_ratio(r, r) == pytest.approx(1 / (1 - 1 / 16))
    assert ground_effect_ratio(0.0, r) == pytest.approx(4 / 3)
    assert ground_effect_ratio(5.0, r) == pytest.approx(1.0, abs=1e-3)


def _vertical_after(make_env, height: float, seconds: float, **kw) -> float:
    """Vertical velocity of a level child held at thrust = weight over the hover platform."""
    env = make_env(scenario="hover", camera=False, mother_wander_position=0.0,
                   mother_wander_attitude=0.0, **kw)
    env.reset(seed=0)
    ms = env.truth().mother
    env.set_child_state(ms.platform_position + np.array([0.0, 0.0, height]))
    for _ in range(int(seconds * 100)):
        env.step(env.hover_action)
    return float(env.truth().velocity[2])


def test_downwash_pushes_a_child_down_only_with_the_inflow_model(make_env):
    base = _vertical_after(make_env, 1.0, 0.3)
    assert abs(base) < 0.02
    # the paper's model (kappa = 0): no vertical aerodynamic force, the downwash does nothing
    assert _vertical_after(make_env, 1.0, 0.3, wake_speed=1.2) == pytest.approx(base, abs=1e-9)
    sink = _vertical_after(make_env, 1.0, 0.3, wake_speed=1.2, inflow_thrust_gain=0.4)
    # thrust loss kappa * w / v_h at 1 m: w = 1.2 (1 - 1/sqrt 2) = 0.35 m/s, v_h = 4.44 m/s
    # -> 3.2 % of g, -0.3 m/s^2; over 0.3 s a little less as the sink itself adds inflow
    assert -0.11 < sink < -0.06


def test_ground_effect_lifts_a_child_near_the_platform(make_env):
    off = _vertical_after(make_env, 0.15, 0.2)
    on = _vertical_after(make_env, 0.15, 0.2, ground_effect=True)
    assert on > off + 0.05


def test_gusts_move_the_mother_only_with_her_response(make_env):
    kw = dict(scenario="circling", camera=False, turbulence="moderate")
    still = make_env(**kw)
    moved = make_env(**kw, mother_gust_response=(0.3, 1.0))
    ref = make_env(scenario="circling", camera=False)
    dev = []
    for env in (still, moved, ref):
        env.reset(seed=4)
    for _ in range(2000):
        for env in (still, moved, ref):
            env.step(env.hover_action)
        dev.append(moved.truth().mother.position - still.truth().mother.position)
        np.testing.assert_array_equal(still.truth().mother.position, ref.truth().mother.position)
    dev = np.array(dev)
    assert 0.02 < np.abs(dev[:, 2]).max() < 2.0
    assert np.abs(dev).max() > 0.05


@pytest.mark.parametrize("scenario", ["hover-gusty", "circling-gusty", "circling-fast",
                                      "cruise", "randomized"])
def test_disturbed_episodes_replay_bit_for_bit(make_env, scenario):
    runs = []
    for seed in (5, 5, 6):
        env = make_env(scenario=scenario, camera=True, radio_jitter=0.01,
                       radio_burst_rate=0.2, camera_exposure_variation=0.3,
                       camera_dropout=0.1)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        traj = [obs]
        for _ in range(150):
            a = np.clip(env.hover_action + 0.05 * rng.standard_normal(4), -1, 1)
            obs, r, term, trunc, info = env.step(a)
            truth = env.truth()
            traj.append(np.append(obs, [r, truth.time, *truth.position,
                                        *truth.mother.position]))
            if term or trunc:
                break
        runs.append(np.concatenate([np.ravel(x) for x in traj]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].shape != runs[2].shape or not np.array_equal(runs[0], runs[2])


def test_randomized_draws_within_the_documented_ranges():
    base = make_scenario("randomized")
    env = AerialRecoveryEnv(scenario="randomized", camera=False)
    modes = set()
    for k in range(40):
        sc, child = randomize(base, env.child_params, np.random.default_rng(k))
        modes.add(sc.mother_mode)
        assert 8.0 <= sc.mother_speed <= 15.0 or sc.mother_mode == "hover"
        assert 0.0 <= sc.wind_speed <= 6.0
        assert 0.85 <= child.mass <= 1.15
        np.testing.assert_allclose(np.array(child.inertia) / child.mass,
                                   np.array(env.child_params.inertia), rtol=1e-12)
        assert 0.7 * 0.45 <= child.rotor_drag[0] <= 1.3 * 0.45
        assert not sc.randomize
    assert modes == {"hover", "circling", "cruise"}
    # episodes differ in mass, and the env flies it (a policy sees the nominal one)
    masses = set()
    for seed in range(3):
        env.reset(seed=seed)
        masses.add(round(env.truth().plant.params.mass, 6))
        assert env.child_params.mass == 1.0
    assert len(masses) == 3
    env.close()


@pytest.mark.parametrize("kwargs,match", [
    ({"turbulence": "extreme"}, "turbulence='extreme' is not allowed"),
    ({"wind_speed": -1.0}, r"wind_speed=-1.0 is outside the allowed range \[0.0, 30.0\]"),
    ({"radio_latency": 2.0}, "radio_latency=2.0 is outside"),
    ({"radio_loss": 1.0}, "radio_loss=1.0 is outside"),
    ({"wind_direction": 10.0}, "wind_direction=10.0 is outside"),
    ({"mother_mode": "loop"}, "mother_mode='loop' is not allowed"),
])
def test_disturbance_overrides_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_scenario("circling", **kwargs)


def test_keyword_overrides_reach_the_episode(make_env):
    env = make_env(scenario="circling", camera=False, wind_speed=6.0, wind_direction=math.pi,
                   turbulence="light", radio_latency=0.2, radio_loss=0.5)
    env.reset(seed=0)
    np.testing.assert_allclose(env.air.steady, [-6.0, 0.0, 0.0], atol=1e-9)
    assert env.air.turbulence.enabled and env.sensors["radio"].sc.radio_latency == 0.2
    for _ in range(1000):
        env.step(env.hover_action)
    assert env.sensors["radio"].lost / env.sensors["radio"].sent == pytest.approx(0.5, abs=0.12)
