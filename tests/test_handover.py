"""The reference flying part of an episode before a learned policy takes over: training's
jump-start (from the reset or from a phase of its state machine) and evaluation's
handover."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import aerial_recovery_env  # noqa: E402, F401  (registers the environment)
from agents.adapter import AdapterConfig, AgentEnv  # noqa: E402
from agents.checkpoint import load_policy  # noqa: E402
from agents.factory import default_config_path  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402
from train.cli import main  # noqa: E402
from train.evaluate import PolicySpec  # noqa: E402
from train.training import TrainSettings, train  # noqa: E402


def _env(**kw) -> gym.Env:
    return gym.make("AerialRecovery-v0", scenario=kw.pop("scenario", "hover-terminal"), **kw)


def test_jump_start_hands_over_after_the_reference(tmp_path):
    """With a jump-start horizon the reference flies the episode's start and the agent takes
    over with the features of an adapter that watched the whole flight; the horizon falls
    linearly to zero; without it reset draws nothing more (episodes as before)."""
    from train.curriculum import CurriculumEnv
    from train.jumpstart import horizon_at

    assert horizon_at(10.0, 100, 0) == 10.0 and horizon_at(10.0, 100, 50) == 5.0
    assert horizon_at(10.0, 100, 150) == 0.0 and horizon_at(0.0, 100, 0) == 0.0
    cfg = AdapterConfig(fields=("position", "velocity"), history=2, history_stride=5)
    extra = {"camera": False}
    env = CurriculumEnv([("hover-terminal", {})], "state", extra, cfg)
    plain_obs, info = env.reset(seed=5)
    assert info["handover_s"] == 0.0
    env.set_jump_start(2.0)
    obs, info = env.reset(seed=5)
    h = info["handover_s"]
    raw = env.inner.env.unwrapped
    assert 0.0 < h <= 2.0 and h <= raw.t < h + raw.control_dt + 1e-12

    # the same flight by hand: the reference from the reset, the adapter watching every step
    twin = AgentEnv(_env(**extra), cfg)
    twin_obs, _ = twin.reset(seed=5)
    np.testing.assert_array_equal(twin_obs, plain_obs)
    ref, o, k = ReferencePolicy.from_env(twin.env), twin.raw_obs, 0
    while twin.env.unwrapped.t < h:
        o, *_ = twin.env.step(ref.predict(o, episode_start=[k == 0])[0])
        feats, k = twin.adapter.observe(o), k + 1
    np.testing.assert_array_equal(obs, feats)
    # the agent flies on from there
    obs2, *_ = env.step(np.zeros(4))
    assert raw.t > h
    env.close()
    twin.close()
    with pytest.raises(ValueError, match="--jump-start must be"):
        TrainSettings(jump_start=-1.0).check()
    # in training (two subprocess environments): the horizon reaches every environment and
    # falls to zero at jump_start_steps
    cfg_file = json.loads(default_config_path("ppo", "state").read_text())
    cfg_file["hyperparameters"].update({"n_steps": 64, "batch_size": 32})
    (tmp_path / "config.json").write_text(json.dumps(cfg_file))
    rec = train(TrainSettings(algo="ppo", timesteps=192, envs=2, out=str(tmp_path / "js"),
                              eval_freq=192, eval_episodes=1, progress=False, device="cpu",
                              config=str(tmp_path / "config.json"), jump_start=1.0,
                              jump_start_steps=200, overrides={"camera": False,
                                                                "time_limit": 2.0}))
    assert rec["jump_start_horizon_s"] == pytest.approx(1.0 * (1 - 128 / 200))
    with pytest.raises(ValueError, match="--jump-start-steps must be"):
        TrainSettings(jump_start=5.0, jump_start_steps=0).check()


def test_jump_start_from_a_phase_hands_over_after_the_landing_command(tmp_path):
    """With a phase the reference flies until it first enters it and then the drawn
    duration more, the adapter watching; the phase and horizon reach the environments of a
    batched vector in worker processes (through their Monitor wrappers)."""
    from train.curriculum import CurriculumEnv

    cfg = AdapterConfig(fields=("position", "velocity"), history=2, history_stride=5)
    extra = {"camera": False}
    env = CurriculumEnv([("hover-terminal", {})], "state", extra, cfg)
    env.set_jump_start(0.0, "land")  # at the phase itself
    obs, info = env.reset(seed=5)
    raw = env.inner.env.unwrapped
    assert info["handover_s"] == raw.t > 0.0
    # the same flight by hand: one step after the reference first commands the landing
    twin = AgentEnv(_env(**extra), cfg)
    twin.reset(seed=5)
    ref, o, phase = ReferencePolicy.from_env(twin.env), twin.raw_obs, None
    while phase != "land":
        o, *_ = twin.env.step(ref.predict(o, episode_start=[phase is None])[0])
        feats, phase = twin.adapter.observe(o), ref.pipeline(0).phase
    assert twin.env.unwrapped.t == raw.t
    np.testing.assert_array_equal(obs, feats)
    landing = raw.t
    env.set_jump_start(1.0, "land")  # up to a second into the landing
    obs, info = env.reset(seed=5)
    assert landing < info["handover_s"] == raw.t <= landing + 1.0 + 1e-9
    env.close()
    twin.close()
    with pytest.raises(ValueError, match="--jump-start-phase must be one of"):
        TrainSettings(jump_start_phase="hover").check()
    with pytest.raises(ValueError, match="--jump-start"):
        TrainSettings(jump_start_phase="land", residual=True).check()
    cfg_file = json.loads(default_config_path("ppo", "state").read_text())
    cfg_file["hyperparameters"].update({"n_steps": 64, "batch_size": 32})
    (tmp_path / "config.json").write_text(json.dumps(cfg_file))
    rec = train(TrainSettings(algo="ppo", timesteps=128, envs=2, vector="batched", workers=2,
                              out=str(tmp_path / "js"), eval_freq=128, eval_episodes=1,
                              progress=False, device="cpu", config=str(tmp_path / "config.json"),
                              jump_start=0.5, jump_start_phase="land",
                              jump_start_steps=10**6,
                              overrides={"camera": False, "time_limit": 8.0}))
    assert rec["jump_start_horizon_s"] == 0.5  # sent at the start, phase with it


def test_handover_scores_a_policy_from_the_reference_s_landing_command(tmp_path):
    """``--handover-phase land``: the reference flies until it commands the landing (its
    actions exactly), the learned policy watching every observation; from the next step the
    policy flies, deciding as one that watched the same flight does and not as a cold one."""
    from agents.shipped import checkpoint_of
    from train.evaluate import make_env, make_policy

    spec = PolicySpec.parse("dagger-hover", handover="land")
    assert spec.label == "dagger-hover from land"
    with pytest.raises(ValueError, match="--handover-phase must be one of approach, track"):
        PolicySpec.parse("dagger-hover", handover="hover")
    with pytest.raises(ValueError, match="flies the whole episode"):
        PolicySpec.parse("reference", handover="land")
    kw = {"camera": False}
    env, twin_env = make_env("hover-terminal", "state", kw), make_env("hover-terminal", "state", kw)
    pol = make_policy(spec, env)
    expert = ReferencePolicy.from_env(twin_env)
    twin = load_policy(checkpoint_of("dagger-hover"), twin_env)
    obs, tobs = env.reset(seed=5)[0], twin_env.reset(seed=5)[0]
    pol.reset()
    twin.reset()
    first = True
    while not pol.handed:
        a, _ = pol.predict(obs, episode_start=[first])
        ta, _ = expert.predict(tobs, episode_start=[first])
        twin.watch(tobs)
        first = False
        np.testing.assert_array_equal(a, ta)
        obs, tobs = env.step(a)[0], twin_env.step(ta)[0]
    assert pol.handover_time == env.unwrapped.t > 0.0
    assert expert.pipeline(0).phase == "land"
    a, _ = pol.predict(obs)
    np.testing.assert_array_equal(a, twin.predict(tobs)[0])
    cold = load_policy(checkpoint_of("dagger-hover"), twin_env)
    cold.reset()
    assert not np.array_equal(a, cold.predict(tobs)[0])
    env.close()
    twin_env.close()
    out = tmp_path / "ev"
    assert main(["evaluate", "--policy", "dagger-hover", "--scenario", "hover-terminal",
                 "--set", "camera=False", "--episodes", "1", "--seed", "5",
                 "--handover-phase", "land", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["policy"] == "dagger-hover from land"
