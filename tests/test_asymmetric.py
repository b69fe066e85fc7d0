"""The asymmetric actor-critic (``train --algo ppo --privileged-critic``): the critic reads
the truth in training, the actor never does, a student's weights start it."""

from __future__ import annotations

import json
import pickle

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from conftest import tiny_student  # noqa: E402

from aerial_recovery_env.observation import PRIVILEGED_LAYOUT, privileged_values  # noqa: E402
from agents.adapter import Adapter, AdapterConfig, AgentEnv  # noqa: E402
from agents.asymmetric import AsymmetricActorCriticPolicy  # noqa: E402
from agents.checkpoint import load_policy  # noqa: E402
from agents.factory import algo_class  # noqa: E402
from agents.imitation import actor_parameters  # noqa: E402
from train.cli import main  # noqa: E402
from train.training import TrainSettings, train  # noqa: E402

FAST = {"camera": False}


def test_training_features_end_in_the_truth_evaluation_in_zeros():
    plain = AdapterConfig()
    priv = AdapterConfig(privileged_critic=True)
    assert priv.actor_size == plain.feature_size
    assert priv.feature_size == plain.feature_size + PRIVILEGED_LAYOUT.size
    env_a = AgentEnv(gym.make("AerialRecovery-v0", scenario="hover-terminal", **FAST), priv)
    env_b = AgentEnv(gym.make("AerialRecovery-v0", scenario="hover-terminal", **FAST), plain)
    fa, _ = env_a.reset(seed=3)
    fb, _ = env_b.reset(seed=3)
    for _ in range(5):
        np.testing.assert_array_equal(fa[:priv.actor_size], fb)
        truth = PRIVILEGED_LAYOUT.encode(privileged_values(env_a.env.unwrapped.truth()))
        np.testing.assert_array_equal(fa[priv.actor_size:], truth)
        assert np.any(fa[priv.actor_size:] != 0.0)
        fa, *_ = env_a.step(np.zeros(4))
        fb, *_ = env_b.step(np.zeros(4))
    # an adapter without the truth (evaluation) fills the critic's columns with zeros
    obs, _ = env_b.env.reset(seed=3)
    env_b.adapter.reset()
    feats = Adapter(priv, env_b.env).observe(obs)
    assert feats.shape == (priv.feature_size,)
    assert not np.any(feats[priv.actor_size:])
    with pytest.raises(ValueError, match="privileged_critic works with 'state'"):
        AgentEnv(gym.make("AerialRecovery-v0", scenario="hover-terminal",
                          observation="vision"), priv)
    for e in (env_a, env_b):
        e.close()


def test_actor_never_reads_the_privileged_columns():
    n_actor, n_all = 10, 16
    space = gym.spaces.Box(-np.inf, np.inf, (n_all,), np.float32)
    policy = AsymmetricActorCriticPolicy(space, gym.spaces.Box(-1, 1, (4,), np.float32),
                                         lambda _: 1e-3, actor_features=n_actor,
                                         net_arch=[32, 32])
    x = torch.randn(64, n_all)
    y = x.clone()
    y[:, n_actor:] = 100.0 * torch.randn(64, n_all - n_actor)
    with torch.no_grad():
        np.testing.assert_array_equal(policy.get_distribution(x).distribution.mean.numpy(),
                                      policy.get_distribution(y).distribution.mean.numpy())
        assert not torch.equal(policy.predict_values(x), policy.predict_values(y))
        vx, lx, _ = policy.evaluate_actions(x, torch.zeros(64, 4))
        vy, ly, _ = policy.evaluate_actions(y, torch.zeros(64, 4))
    torch.testing.assert_close(lx, ly, rtol=0, atol=0)
    assert not torch.equal(vx, vy)
    assert policy.mlp_extractor.policy_net[0].in_features == n_actor
    assert policy.mlp_extractor.value_net[0].in_features == n_all
    for bad in (0, n_all, 2.5):
        with pytest.raises(ValueError, match="actor_features must be an integer"):
            AsymmetricActorCriticPolicy(space, gym.spaces.Box(-1, 1, (4,), np.float32),
                                        lambda _: 1e-3, actor_features=bad)


def test_tiny_asymmetric_runs_train_load_and_start_from_a_student(tmp_path, capsys):
    # from scratch, through the command line
    out = tmp_path / "ppo"
    rc = main(["train", "--algo", "ppo", "--privileged-critic", "--scenario", "hover-terminal",
               "--timesteps", "64", "--envs", "1", "--eval-freq", "64", "--eval-episodes", "1",
               "--out", str(out), "--quiet", "--set", "camera=False", "--set", "time_limit=1.0"])
    assert rc == 0
    meta = json.loads((out / "agent.json").read_text())
    assert meta["adapter"]["privileged_critic"] is True
    model = algo_class("ppo").load(out / "final_model.zip", device="cpu")
    assert isinstance(model.policy, AsymmetricActorCriticPolicy)
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", **FAST)
    pol = load_policy(out / "final_model.zip", env)
    obs, _ = env.reset(seed=0)
    assert np.all(np.isfinite(pol.predict(obs, episode_start=[True])[0]))
    env.close()
    for argv, msg in ((["--algo", "sac"], "--privileged-critic is for a new ppo run"),
                      (["--algo", "ppo", "--observation", "vision"], "state observations")):
        assert main(["train", *argv, "--privileged-critic", "--out", str(tmp_path / "x")]) == 2
        assert msg in capsys.readouterr().err

    # from a cloned student: its actor and statistics carried over, only the critic warms up
    student = tmp_path / "bc"
    tiny_student(student)
    tuned = tmp_path / "asym"
    train(TrainSettings(algo="ppo", scenario="hover-terminal", timesteps=128, envs=1,
                        out=str(tuned), eval_freq=128, eval_episodes=1, progress=False,
                        device="cpu", overrides={"camera": False, "time_limit": 1.0},
                        init_from=str(student / "final_model.zip"), critic_warmup=10_000,
                        privileged_critic=True))
    src = algo_class("ppo").load(student / "final_model.zip", device="cpu")
    new = algo_class("ppo").load(tuned / "final_model.zip", device="cpu")
    for p, q in zip(actor_parameters(src.policy), actor_parameters(new.policy)):
        np.testing.assert_array_equal(p.detach().numpy(), q.detach().numpy())
    first = new.policy.mlp_extractor.value_net[0].weight
    n = src.policy.mlp_extractor.value_net[0].weight.shape[1]
    assert first.shape[1] == n + PRIVILEGED_LAYOUT.size
    assert torch.any(first[:, n:] != 0.0)  # the warm-up taught the critic the truth
    with open(student / "final_model.vecnormalize.pkl", "rb") as f:
        before = pickle.load(f).obs_rms
    with open(tuned / "final_model.vecnormalize.pkl", "rb") as f:
        after = pickle.load(f).obs_rms
    np.testing.assert_array_equal(after.mean[:n], before.mean)
    np.testing.assert_array_equal(after.var[:n], before.var)
    np.testing.assert_array_equal(after.mean[n:], 0.0)
