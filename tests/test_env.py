"""The Gymnasium contract of AerialRecovery-v0."""

from __future__ import annotations

import gc
import math
import warnings

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from conftest import hover_thrust_action
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import aerial_recovery_env  # noqa: F401
from aerial_recovery_env import SCENARIOS, AerialRecoveryEnv

MODES = [(s, o, a) for s in SCENARIOS for o in ("state", "privileged") for a in ("ctbr", "motors")]


@pytest.mark.parametrize("scenario,observation,action", MODES)
def test_gymnasium_check_env_passes_without_warnings(scenario, observation, action):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("AerialRecovery-v0", scenario=scenario, observation=observation,
                   action=action)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("scenario,observation,action", MODES)
def test_sb3_check_env_passes_without_warnings(scenario, observation, action):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = AerialRecoveryEnv(scenario=scenario, observation=observation, action=action)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_env_checker.check_env(env, warn=True)
    env.close()


def test_make_registers_and_applies_time_limit():
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", time_limit=0.5)
    env.reset(seed=0)
    steps, trunc, info = 0, False, {}
    while not trunc:
        _, _, term, trunc, info = env.step(env.unwrapped.hover_action)
        steps += 1
        assert not term
    assert steps == 50
    assert info["outcome"] == "timeout" and info["is_success"] is False
    assert info["time_s"] == pytest.approx(0.5)
    env.close()


def _rollout(env, seed, steps=150):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [obs]
    rewards, infos = [], [info]
    for _ in range(steps):
        a = env.unwrapped.hover_action + 0.1 * rng.standard_normal(4).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), infos


def _same_infos(i1, i2):
    assert len(i1) == len(i2)
    for a, b in zip(i1, i2):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], float) and math.isnan(a[k]):
                assert math.isnan(b[k])
            else:
                assert a[k] == b[k]


@pytest.mark.parametrize("scenario", ["circling-terminal", "hover"])
def test_same_seed_same_episode_bit_for_bit(scenario):
    e1 = gym.make("AerialRecovery-v0", scenario=scenario)
    e2 = gym.make("AerialRecovery-v0", scenario=scenario)
    o1, r1, i1 = _rollout(e1, 7)
    _rollout(e1, 99)  # a different episode in between must not leak into the next
    o1b, r1b, i1b = _rollout(e1, 7)
    o2, r2, i2 = _rollout(e2, 7)
    for o, r, i in ((o1b, r1b, i1b), (o2, r2, i2)):
        assert np.array_equal(o1, o) and np.array_equal(r1, r)
        _same_infos(i1, i)
    o3, _, _ = _rollout(e2, 8)
    assert not np.array_equal(o1[: len(o3)], o3[: len(o1)])
    e1.close()
    e2.close()


def test_reward_is_the_sum_of_its_terms(make_env):
    env = make_env(scenario="circling-terminal")
    env.reset(seed=0)
    for _ in range(100):
        _, r, term, trunc, info = env.step(env.hover_action)
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        assert set(info["reward_terms"]) == {"progress", "velocity", "tilt", "spin",
                                             "action_rate", "capture", "failure"}
        if term or trunc:
            break


def test_bad_actions_raise(make_env):
    env = make_env(scenario="hover-terminal")
    env.reset(seed=0)
    for bad in ([np.nan, 0, 0, 0], [0, np.inf, 0, 0]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad, dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(4,\), got \(3,\)"):
        env.step(np.zeros(3))
    # finite values outside the box are clipped, not rejected
    env.step(np.array([5.0, -5.0, 0.0, 0.0]))
    np.testing.assert_array_equal(env.truth().action, [1.0, -1.0, 0.0, 0.0])


@pytest.mark.parametrize("kwargs,match", [
    (dict(scenario="moon"), "unknown scenario 'moon'.*hover"),
    (dict(observation="lidar"), "unknown observation mode"),
    (dict(action="wheels"), "unknown action mode"),
    (dict(mother_speed=-1.0), r"mother_speed=-1.0 is outside the allowed range \[0.0, 30.0\]"),
    (dict(physics_hz=550), "physics_hz=550 must be a multiple of control_hz=100"),
    (dict(time_limit=float("nan")), "time_limit must be a finite number"),
    (dict(mother_position=(1.0, 2.0)), "mother_position must be 3 numbers"),
    (dict(warp_drive=1), "unknown scenario setting.*warp_drive"),
    (dict(mother_mode="orbit"), "mother_mode='orbit' is not allowed"),
])
def test_bad_settings_raise_naming_the_setting(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AerialRecoveryEnv(**kwargs)


def test_overrides_reach_the_scenario(make_env):
    env = make_env(scenario="circling", mother_speed=15.0, mother_radius=100.0,
                   mother_altitude=12.0, time_limit=30.0, physics_hz=1000, control_hz=50,
                   child_start=(1.0, 2.0, 0.0))
    sc = env.scenario
    assert (sc.mother_speed, sc.mother_radius, sc.mother_altitude) == (15.0, 100.0, 12.0)
    assert sc.substeps == 20 and env.max_episode_steps == 1500
    env.reset(seed=0)
    assert env.truth().position[:2] == pytest.approx([1.0, 2.0])
    assert np.linalg.norm(env.truth().mother.velocity) == pytest.approx(15.0)


def test_crash_into_ground_is_terminated(make_env):
    env = make_env(scenario="hover", action="motors", child_start=(0.0, 0.0, 3.0))
    env.reset(seed=0)
    env.set_child_state([0.0, 0.0, 3.0], rotor_speed=0.0)
    for _ in range(300):
        _, r, term, trunc, info = env.step(-np.ones(4, dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc
    assert info["outcome"] == "crashed_ground" and info["is_success"] is False
    assert info["reward_terms"]["failure"] < 0


def test_leaving_the_arena_is_terminated(make_env):
    env = make_env(scenario="hover-terminal")
    env.reset(seed=0)
    env.set_child_state(env.truth().mother.platform_position + [19.9, 0, 3], [20.0, 0, 0])
    _, _, term, trunc, info = env.step(env.hover_action)
    assert term and info["outcome"] == "out_of_bounds"


def test_take_off_from_ground_is_not_a_crash(make_env):
    env = make_env(scenario="hover")
    env.reset(seed=0)
    assert env.truth().position[2] == pytest.approx(env.child_params.half_extents[2], abs=1e-6)
    a = hover_thrust_action(env, 1.3)
    for _ in range(200):
        _, _, term, _, _ = env.step(a)
        assert not term
    assert env.truth().position[2] > 2.0


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1),
       actions=arrays(np.float32, (60, 4), elements=st.floats(-1.5, 1.5, width=32)),
       scenario=st.sampled_from(sorted(SCENARIOS)),
       mode=st.sampled_from(["ctbr", "motors"]))
def test_random_actions_never_give_nan_or_leave_the_space(seed, actions, scenario, mode):
    env = AerialRecoveryEnv(scenario=scenario, action=mode)
    try:
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for a in actions:
            obs, r, term, trunc, _ = env.step(a)
            assert np.all(np.isfinite(obs)) and math.isfinite(r)
            assert env.observation_space.contains(obs)
            if term or trunc:
                obs, _ = env.reset()
    finally:
        env.close()


def _rss_kib() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def test_resets_do_not_grow_memory_or_bodies(make_env):
    env = make_env(scenario="circling-terminal")
    env.reset(seed=0)
    bodies = env.world.num_bodies()
    for i in range(20):
        env.reset(seed=i)
        env.step(env.hover_action)
    gc.collect()
    before = _rss_kib()
    for i in range(200):
        env.reset(seed=i)
        env.step(env.hover_action)
    gc.collect()
    assert env.world.num_bodies() == bodies
    assert _rss_kib() - before < 2048  # KiB


def test_close_releases_the_pybullet_client():
    cids = []
    for _ in range(20):
        env = AerialRecoveryEnv(scenario="hover")
        env.reset(seed=0)
        cids.append(env.world.cid)
        env.close()
        env.close()  # twice is harmless
    for cid in cids:
        assert pb.getConnectionInfo(physicsClientId=cid)["isConnected"] == 0


def test_environments_side_by_side_do_not_interfere():
    solo = AerialRecoveryEnv(scenario="circling-terminal")
    o_solo, _, _ = _rollout(solo, 3, steps=80)
    solo.close()
    a = AerialRecoveryEnv(scenario="circling-terminal")
    b = AerialRecoveryEnv(scenario="hover-terminal")
    o_a, _ = a.reset(seed=3)
    b.reset(seed=4)
    rng = np.random.default_rng(123)
    out = [o_a]
    for _ in range(80):
        act = a.hover_action + 0.1 * rng.standard_normal(4).astype(np.float32)
        out.append(a.step(act)[0])
        b.step(-b.hover_action)
    assert np.array_equal(np.array(out), o_solo)
    a.close()
    b.close()


def test_rgb_array_render(make_env):
    env = make_env(scenario="circling-terminal", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (360, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # a scene, not a blank image


# --- the vector entry point ---------------------------------------------------------------
def test_make_vec_gives_the_episodes_of_single_environments_with_autoreset():
    """``make_vec(..., vectorization_mode="vector_entry_point")`` with ``reset(seed=s)``
    flies, environment by environment, exactly the episodes of single environments seeded
    ``s + i`` (reset without a seed when one ends), and autoresets as Gymnasium's next-step
    mode specifies: the step after an episode ends returns the new episode's first
    observation with reward 0 and both flags false."""
    kw = dict(scenario="hover-terminal", camera=False, time_limit=0.3)
    n, steps = 3, 70
    venv = gym.make_vec("AerialRecovery-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        **kw)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)
    obs, _ = venv.reset(seed=40)
    singles = [gym.make("AerialRecovery-v0", **kw) for _ in range(n)]
    try:
        s_obs = [e.reset(seed=40 + i)[0] for i, e in enumerate(singles)]
        np.testing.assert_array_equal(obs, np.stack(s_obs))
        ended = [False] * n
        resets = 0
        for k in range(steps):
            obs, rew, term, trunc, _ = venv.step(actions[k])
            for i, e in enumerate(singles):
                if ended[i]:
                    o, r, t, u = e.reset()[0], 0.0, False, False
                    resets += 1
                else:
                    o, r, t, u, _ = e.step(actions[k, i])
                ended[i] = t or u
                np.testing.assert_array_equal(obs[i], o)
                assert rew[i] == r and term[i] == t and trunc[i] == u
        assert resets >= n  # every environment went through an autoreset
    finally:
        venv.close()
        for e in singles:
            e.close()


def test_make_vec_rejects_a_bad_num_envs():
    for bad in (0, -2, 2.5, True):
        with pytest.raises(ValueError, match="num_envs"):
            gym.make_vec("AerialRecovery-v0", num_envs=bad,
                         vectorization_mode="vector_entry_point")


def test_pickled_environment_gives_the_same_episode():
    """The environment pickles as its constructor arguments (spawn-based vector envs, Ray):
    the copy, reset with the same seed, flies the same episode bit for bit."""
    import pickle

    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", camera=False,
                   mother_speed=3.0)
    env.reset(seed=5)
    env.step(np.zeros(4))  # an episode under way is not carried: the copy must be reset
    copy = pickle.loads(pickle.dumps(env))
    assert copy.unwrapped.scenario == env.unwrapped.scenario
    a, _, _ = _rollout(env, 5, steps=60)
    b, _, _ = _rollout(copy, 5, steps=60)
    np.testing.assert_array_equal(a, b)
    env.close()
    copy.close()


def test_batched_action_and_step_after_close_are_clear_errors():
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", camera=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4,\), got \(1, 4\).*action\[0\]"):
        env.step(np.zeros((1, 4)))
    with pytest.raises(ValueError, match=r"shape \(4,\), got \(5,\)"):
        env.step(np.zeros(5))
    env.close()
    with pytest.raises(RuntimeError, match="closed; make a new one"):
        env.step(np.zeros(4))
    with pytest.raises(RuntimeError, match="closed; make a new one"):
        env.reset(seed=0)


def test_spawn_based_async_vector_env():
    """An AsyncVectorEnv with the spawn context whose functions hand over environments
    already built (so each is pickled to its worker): environment i, reset on seed + i,
    flies the single environment's episode."""
    from gymnasium.vector import AsyncVectorEnv

    built = [gym.make("AerialRecovery-v0", scenario="hover-terminal", camera=False)
             for _ in range(2)]
    vec = AsyncVectorEnv([lambda e=e: e for e in built], context="spawn")
    obs, _ = vec.reset(seed=3)
    for _ in range(5):
        obs, *_ = vec.step(np.zeros((2, 4), np.float32))
    vec.close()
    single = built[1]
    o, _ = single.reset(seed=4)
    for _ in range(5):
        o, *_ = single.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(o, obs[1])
    for e in built:
        e.close()
