"""PPO from a cloned student (``train --algo ppo --init-from``): frozen statistics, the
critic warm-up, the starting action noise and the pull towards the student."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from conftest import tiny_student  # noqa: E402


def test_ppo_fine_tuning_starts_from_the_student(tmp_path):
    """--init-from: PPO starts from the student's weights and frozen input statistics;
    during the critic warm-up only the critic moves."""
    import pickle

    import torch

    from agents.factory import algo_class
    from agents.imitation import actor_parameters
    from train.training import TrainSettings, train

    student = tmp_path / "bc"
    tiny_student(student)
    src = algo_class("ppo").load(student / "final_model.zip", device="cpu")

    def fine_tune(name: str, warmup: int, timesteps: int = 128, **kw):
        out = tmp_path / name
        train(TrainSettings(algo="ppo", scenario="hover-terminal", timesteps=timesteps, envs=1,
                            out=str(out), eval_freq=128, eval_episodes=1, progress=False,
                            device="cpu", overrides={"camera": False, "time_limit": 1.0},
                            init_from=str(student / "final_model.zip"),
                            critic_warmup=warmup, **kw))
        return out, algo_class("ppo").load(out / "final_model.zip", device="cpu")

    def same(a, b) -> list[bool]:
        return [np.array_equal(p.detach().numpy(), q.detach().numpy()) for p, q in zip(a, b)]

    out, warm = fine_tune("warm", 10_000)
    assert all(same(actor_parameters(src.policy), actor_parameters(warm.policy)))
    assert not all(same(src.policy.value_net.parameters(), warm.policy.value_net.parameters()))
    with open(student / "final_model.vecnormalize.pkl", "rb") as f:
        before = pickle.load(f).obs_rms
    with open(out / "final_model.vecnormalize.pkl", "rb") as f:
        after = pickle.load(f).obs_rms
    np.testing.assert_array_equal(before.mean, after.mean)
    np.testing.assert_array_equal(before.var, after.var)
    _, cold = fine_tune("cold", 0)
    assert not all(same(actor_parameters(src.policy), actor_parameters(cold.policy)))
    with pytest.raises(ValueError, match="not with --resume"):
        TrainSettings(algo="sac", init_from=str(student / "final_model.zip")).check()

    # --init-std sets the actor's starting noise (frozen here by the warm-up)
    _, quiet = fine_tune("quiet", 10_000, init_std=0.05)
    np.testing.assert_allclose(quiet.policy.log_std.detach().numpy(), np.log(0.05), rtol=1e-6)
    # --student-coef pulls the actor back towards the student after each update: with the
    # same seed, the anchored actor's mean action stays nearer the student's (five updates,
    # the last four each followed by the pull)
    _, free = fine_tune("free", 0, timesteps=320)
    _, anchored = fine_tune("anchored", 0, timesteps=320, student_coef=100.0)
    obs = torch.as_tensor(np.random.default_rng(0).standard_normal(
        (256,) + src.observation_space.shape), dtype=torch.float32)

    def gap(model) -> float:
        with torch.no_grad():
            a = model.policy.get_distribution(obs).distribution.mean
            b = src.policy.get_distribution(obs).distribution.mean
        return float(((a - b) ** 2).mean())

    assert gap(anchored) < 0.5 * gap(free)
    for bad, match in (({"init_std": 0.0}, "--init-std must be in"),
                       ({"init_std": 1.5}, "--init-std must be in"),
                       ({"student_coef": -1.0}, "--student-coef must be in")):
        with pytest.raises(ValueError, match=match):
            TrainSettings(algo="ppo", init_from=str(student / "final_model.zip"), **bad).check()
    with pytest.raises(ValueError, match="need --init-from"):
        TrainSettings(algo="ppo", student_coef=1.0).check()
