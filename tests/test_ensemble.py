"""Ensembles of students (``agents.ensemble``, ``train --algo bc --ensemble K``): one policy
whose action mean is the mean of its students', saved and loaded as an ordinary checkpoint."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.policies import ActorCriticPolicy  # noqa: E402

from agents.ensemble import EnsemblePolicy, merge_weights  # noqa: E402
from agents.factory import CONFIG_DIR, load_config, make_model  # noqa: E402
from train.cli import main  # noqa: E402
from train.evaluate import PolicySpec, evaluate  # noqa: E402
from train.imitate import ImitationSettings, imitate  # noqa: E402

OBS = gym.spaces.Box(-1.0, 1.0, (7,))
ACT = gym.spaces.Box(-1.0, 1.0, (4,))


def _mean(policy, x):
    with torch.no_grad():
        return policy.get_distribution(x).distribution.mean.numpy()


def test_merged_policy_flies_the_students_mean():
    torch.manual_seed(3)
    students = []
    for _ in range(3):
        p = ActorCriticPolicy(OBS, ACT, lambda _: 1e-3, net_arch=[16, 16])
        for t in p.parameters():  # away from the small initial head: a mean worth checking
            t.data.normal_(0.0, 0.5)
        students.append(p)
    ens = EnsemblePolicy(OBS, ACT, lambda _: 1e-3, members=3, net_arch=[16, 16])
    ens.load_state_dict(merge_weights([s.state_dict() for s in students], ens.state_dict()))
    x = torch.randn(64, 7)
    means = np.stack([_mean(s, x) for s in students])
    assert np.std(means, axis=0).mean() > 0.1  # the students disagree
    np.testing.assert_allclose(_mean(ens, x), means.mean(axis=0), rtol=0, atol=1e-5)
    with torch.no_grad():  # the critic and the action noise are the first student's
        np.testing.assert_array_equal(ens.predict_values(x).numpy(),
                                      students[0].predict_values(x).numpy())
        np.testing.assert_array_equal(ens.log_std.numpy(), students[0].log_std.numpy())
    other = ActorCriticPolicy(OBS, ACT, lambda _: 1e-3, net_arch=[8, 8])
    with pytest.raises(ValueError, match="another network shape"):
        merge_weights([other.state_dict()] * 3, ens.state_dict())
    for bad in (1, 17, 2.5, True):
        with pytest.raises(ValueError, match=r"members must be an integer in \[2, 16\]"):
            EnsemblePolicy(OBS, ACT, lambda _: 1e-3, members=bad)


def test_ensemble_config_is_checked(tmp_path):
    cfg = load_config(CONFIG_DIR / "imitation-state.json")
    for policy, algo, msg in (({"ensemble": 1}, "ppo", "members must be"),
                              ({"ensemble": 3}, "sac", "for ppo on state")):
        bad = {**cfg, "algo": algo, "policy": {**cfg["policy"], **policy}}
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=msg):
            load_config(path)


def test_tiny_bc_ensemble_trains_saves_loads_and_evaluates(tmp_path, capsys):
    out = tmp_path / "ens"
    imitate(ImitationSettings(algo="bc", scenario="hover-terminal", demos=1, ensemble=2,
                              eval_episodes=1, out=str(out), progress=False,
                              overrides={"time_limit": 4.0}))
    model = PPO.load(str(out / "final_model.zip"), device="cpu")
    assert isinstance(model.policy, EnsemblePolicy) and model.policy.members == 2
    members = [PPO.load(str(out / "checkpoints" / f"member_{k}.zip"), device="cpu")
               for k in range(2)]
    x = torch.randn(32, model.observation_space.shape[0])
    means = np.stack([_mean(m.policy, x) for m in members])
    assert np.abs(means[0] - means[1]).max() > 1e-3  # two seeds, two students
    np.testing.assert_allclose(_mean(model.policy, x), means.mean(axis=0), rtol=0, atol=1e-5)
    meta = json.loads((out / "agent.json").read_text())
    assert meta["config"]["policy"]["ensemble"] == 2
    # the merged configuration rebuilds the same policy class (what --init-from uses)
    rebuilt = make_model(meta["config"], _venv(model), 0, "cpu")
    assert isinstance(rebuilt.policy, EnsemblePolicy) and rebuilt.policy.members == 2
    rebuilt.policy.load_state_dict(model.policy.state_dict())  # the same shapes
    res = evaluate(PolicySpec.parse(str(out / "best_model.zip")), "hover-terminal", "state",
                   1, 2000, {"camera": False, "time_limit": 2.0})
    assert len(res) == 1 and res[0].outcome
    # PPO starts from it; through the critic's warm-up the actor is the ensemble's, bit for bit
    ft = tmp_path / "ft"
    assert main(["train", "--algo", "ppo", "--scenario", "hover-terminal", "--init-from",
                 str(out / "final_model.zip"), "--critic-warmup", "100000", "--timesteps", "64",
                 "--envs", "1", "--eval-freq", "100000", "--eval-episodes", "1", "--out",
                 str(ft), "--quiet", "--set", "time_limit=2.0"]) == 0
    tuned = PPO.load(str(ft / "final_model.zip"), device="cpu").policy
    assert isinstance(tuned, EnsemblePolicy) and tuned.members == 2
    before = model.policy.state_dict()
    for key, value in tuned.state_dict().items():
        if key.startswith(("mlp_extractor.members.", "action_net.")):
            np.testing.assert_array_equal(value.numpy(), before[key].numpy(), err_msg=key)
    for argv, msg in ((["--algo", "dagger", "--ensemble", "2"], "--ensemble applies to"),
                      (["--algo", "bc", "--ensemble", "0"], "--ensemble must be"),
                      (["--algo", "ppo", "--ensemble", "2"], "--ensemble and --rounds")):
        assert main(["train", *argv, "--scenario", "hover-terminal", "--out",
                     str(tmp_path / "x")]) == 2
        assert msg in capsys.readouterr().err


def _venv(model):
    from stable_baselines3.common.vec_env import DummyVecEnv

    space = model.observation_space

    class _Env(gym.Env):
        observation_space, action_space = space, model.action_space

        def reset(self, *, seed=None, options=None):
            return space.sample(), {}

        def step(self, action):
            return space.sample(), 0.0, True, False, {}

    return DummyVecEnv([_Env])
