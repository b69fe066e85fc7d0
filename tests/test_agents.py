"""Learned agents: the adapter, the train/evaluate consistency, tiny training runs, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import aerial_recovery_env  # noqa: E402, F401  (registers the environment)
from agents.adapter import AdapterConfig, AgentEnv  # noqa: E402
from agents.checkpoint import load_policy  # noqa: E402
from agents.factory import check_config, default_config_path, load_config  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402
from train.cli import main  # noqa: E402
from train.evaluate import PolicySpec, evaluate, run_episode  # noqa: E402
from train.training import TrainSettings, curriculum_advance, train  # noqa: E402

FAST = {"camera": False, "time_limit": 2.0}


def _env(**kw) -> gym.Env:
    return gym.make("AerialRecovery-v0", scenario=kw.pop("scenario", "hover-terminal"), **kw)


def test_adapter_features_and_hover_base():
    env = AgentEnv(_env(**FAST), AdapterConfig())
    obs, _ = env.reset(seed=3)
    assert obs.shape == (AdapterConfig().feature_size,) == env.observation_space.shape
    ad = env.adapter
    a = ad.action(np.zeros(4))
    np.testing.assert_allclose(a, env.unwrapped.hover_action, atol=1e-6)
    a = ad.action(np.ones(4))
    np.testing.assert_allclose(a, np.clip(env.unwrapped.hover_action + ad.scale, -1, 1),
                               atol=1e-6)
    with pytest.raises(ValueError, match="finite"):
        ad.action(np.array([np.nan, 0, 0, 0]))
    # the platform estimate starts with the first radio message and is then flagged
    for _ in range(10):
        obs, *_ = env.step(np.zeros(4))
    assert obs[-1] == 1.0
    env.close()


@pytest.mark.parametrize("history", [0, 2])
def test_action_repeat_features_equal_those_built_every_step(history):
    """The training wrapper builds features only at the last step of each action repeat
    (the adapter still tracks every step); they equal an adapter's that built them at every
    step, with memoryless features and with a history of the estimate."""
    cfg = AdapterConfig(action_repeat=4, history=history, history_stride=3)
    fast = AgentEnv(_env(**FAST), cfg)
    raw = _env(**FAST)
    every = AgentEnv(raw, cfg).adapter
    np.testing.assert_array_equal(fast.reset(seed=5)[0], every.observe(raw.reset(seed=5)[0]))
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-0.3, 0.3, 4)
        feats, _, term, trunc, _ = fast.step(a)
        for k in range(4):
            obs, _, t2, tr2, _ = raw.step(every.action(a, decide=k == 0))
            want = every.observe(obs)
            if t2 or tr2:
                break
        np.testing.assert_array_equal(feats, want)
        if term or trunc:
            break
    fast.close()
    raw.close()


def test_residual_with_zero_correction_is_the_reference():
    """A residual agent whose correction is zero flies the reference's episode exactly."""
    raw = _env(scenario="hover-terminal", time_limit=4.0)
    ref = ReferencePolicy.from_env(raw)
    obs, _ = raw.reset(seed=11)
    ref_actions = []
    start = True
    while True:
        a, _ = ref.predict(obs, episode_start=[start])
        start = False
        ref_actions.append(a)
        obs, _, term, trunc, _ = raw.step(a)
        if term or trunc:
            break
    env = AgentEnv(_env(scenario="hover-terminal", time_limit=4.0),
                   AdapterConfig(residual=True, action_repeat=1))
    env.reset(seed=11)
    acts = []
    orig_step = env.env.step

    def spy(a):
        acts.append(np.asarray(a))
        return orig_step(a)

    env.env.step = spy
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(4))
        if term or trunc:
            break
    np.testing.assert_array_equal(np.array(acts), np.array(ref_actions))
    raw.close()
    env.close()


def test_config_files_are_valid_and_versioned(tmp_path):
    for algo in ("ppo", "sac"):
        for obs in ("state", "vision"):
            cfg = load_config(default_config_path(algo, obs))
            assert cfg["algo"] == algo and cfg["observation"] == obs and cfg["version"] == 1
    from agents.factory import CONFIG_DIR, imitation_settings

    for path in sorted(CONFIG_DIR.glob("*.json")):  # every shipped file, imitation ones too
        cfg = load_config(path)
        if path.name.startswith("imitation-"):
            assert imitation_settings(cfg, str(path))["demos"] >= 1
    bad = json.loads(default_config_path("ppo", "state").read_text())
    bad["version"] = 99
    with pytest.raises(ValueError, match="version 99"):
        check_config(bad)
    bad["version"] = 1
    bad["adapter"]["fields"] = ["warp"]
    with pytest.raises(ValueError, match="not state fields"):
        check_config(bad)
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_config(p)


def test_curriculum_rule():
    assert not curriculum_advance([True] * 99, 100, 0.8)
    assert curriculum_advance([True] * 80 + [False] * 20, 100, 0.8)
    assert not curriculum_advance([True] * 79 + [False] * 21, 100, 0.8)
    assert curriculum_advance([False] * 50 + [True] * 100, 100, 0.8)  # the last window counts


@pytest.mark.parametrize("algo,observation,vector", [
    ("ppo", "state", "subproc"), ("ppo", "state", "batched"), ("ppo", "state", "batched2"),
    ("sac", "state", "subproc"),
    ("ppo", "vision", "subproc"), ("sac", "vision", "subproc")])
def test_tiny_training_saves_loads_resumes_evaluates(tmp_path, algo, observation, vector):
    out = tmp_path / f"{algo}-{observation}"
    overrides = {"time_limit": 1.0}
    if observation == "state":
        overrides["camera"] = False
    if algo == "sac":
        overrides["time_limit"] = 0.6
    # the shipped configuration, with updates small enough to happen in a few hundred steps
    cfg = json.loads(default_config_path(algo, observation).read_text())
    cfg["hyperparameters"].update({"n_steps": 64, "batch_size": 32} if algo == "ppo" else
                                  {"learning_starts": 32, "batch_size": 32})
    cfg_path = tmp_path / "config.json"
    cfg_path.write_text(json.dumps(cfg))
    common = dict(algo=algo, scenario="hover-terminal", observation=observation,
                  envs=1 if vector == "subproc" else 2, vector=vector.rstrip("2"),
                  workers=2 if vector == "batched2" else 1, seed=0, out=str(out),
                  eval_freq=64, eval_episodes=1, checkpoint_freq=128, progress=False,
                  overrides=overrides, device="cpu", config=str(cfg_path))
    rec = train(TrainSettings(timesteps=128, **common))
    assert rec["timesteps"] >= 128
    for name in ("best_model.zip", "final_model.zip", "final_model.vecnormalize.pkl",
                 "agent.json", "evaluations.csv", "checkpoints/model_128.zip",
                 "learning_curve.png"):
        assert (out / name).is_file(), name
    assert list((out / "tb").rglob("events.out.tfevents*"))
    rows = (out / "evaluations.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,") and len(rows) >= 3
    # resume from the checkpoint to 256 steps in total
    rec2 = train(TrainSettings(timesteps=256, resume=str(out / "checkpoints/model_128.zip"),
                               **common))
    assert rec2["timesteps"] >= 256
    # the resumed run trained: its weights moved from the checkpoint's
    from agents.factory import algo_class

    before = algo_class(algo).load(out / "checkpoints/model_128.zip", device="cpu")
    after = algo_class(algo).load(out / "final_model.zip", device="cpu")
    moved = [not np.array_equal(a.detach().numpy(), b.detach().numpy())
             for a, b in zip(before.policy.parameters(), after.policy.parameters())]
    assert any(moved)
    # evaluate through the same harness as the reference, from the saved files
    spec = PolicySpec.parse(str(out / "final_model.zip"))
    res = evaluate(spec, "hover-terminal", observation, 1, 2000, overrides)
    assert len(res) == 1 and res[0].outcome in ("captured", "timeout", "crashed_platform",
                                                "hard_landing", "out_of_bounds",
                                                "crashed_ground", "crashed_mother")


def test_evaluation_replays_the_training_wrapper(tmp_path):
    """The policy loaded for evaluation acts exactly as the model did inside AgentEnv."""
    out = tmp_path / "ppo"
    train(TrainSettings(algo="ppo", timesteps=64, envs=1, out=str(out), eval_freq=64,
                        eval_episodes=1, progress=False, overrides=FAST, device="cpu"))
    path = out / "final_model.zip"
    raw = _env(**FAST)
    policy = load_policy(path, raw)
    wrapped = AgentEnv(_env(**FAST), AdapterConfig.from_dict(
        json.loads((out / "agent.json").read_text())["adapter"]))
    obs_w, _ = wrapped.reset(seed=5)
    got = run_episode(raw, policy, 5)
    total = 0.0
    while True:
        a, _ = policy.model.predict(policy.normalise(obs_w), deterministic=True)
        obs_w, r, term, trunc, info = wrapped.step(a)
        total += r
        if term or trunc:
            break
    assert got.outcome == info["outcome"]
    assert got.reward == pytest.approx(total, rel=1e-9, abs=1e-9)
    raw.close()
    wrapped.close()


def test_bad_checkpoints_and_flags(tmp_path, capsys):
    out = tmp_path / "ppo"
    train(TrainSettings(algo="ppo", timesteps=64, envs=1, out=str(out), eval_freq=64,
                        eval_episodes=1, progress=False, overrides=FAST, device="cpu"))
    raw = _env(**FAST)
    # a corrupt normalisation file
    (out / "final_model.vecnormalize.pkl").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="normalisation statistics"):
        load_policy(out / "final_model.zip", raw)
    # a malformed agent.json
    (out / "agent.json").write_text("{}")
    with pytest.raises(ValueError, match="adapter"):
        load_policy(out / "best_model.zip", raw)
    raw.close()
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"PK not really")
    assert main(["evaluate", "--policy", str(junk), "--scenario", "hover-terminal"]) == 2
    assert "not a Stable-Baselines3 checkpoint" in capsys.readouterr().err
    for args, message in [
        (["--envs", "0"], "--envs must be an integer >= 1"),
        (["--envs", "4", "--vector", "batched", "--workers", "5"],
         "--workers must be an integer in [1, --envs=4], got 5"),
        (["--envs", "4", "--workers", "2"], "--workers 2 needs --vector batched"),
        (["--scenario", "moon"], "unknown scenario 'moon'"),
        (["--timesteps", "-5"], "--timesteps must be an integer >= 1"),
        (["--resume", str(tmp_path / "none.zip")], "does not exist"),
        (["--set", "mother_speed=99"], "mother_speed=99"),
        (["--curriculum", "--scenario", "hover-terminal", "--curriculum-threshold", "2"],
         "--curriculum-threshold"),
    ]:
        assert main(["train", "--algo", "ppo", "--out", str(tmp_path / "x"), "--quiet",
                     *args]) == 2
        assert message in capsys.readouterr().err
    # resuming with another algorithm is refused
    Path(tmp_path / "ppo" / "agent.json").unlink()
    out2 = tmp_path / "ppo2"
    train(TrainSettings(algo="ppo", timesteps=64, envs=1, out=str(out2), eval_freq=64,
                        eval_episodes=1, progress=False, overrides=FAST, device="cpu"))
    assert main(["train", "--algo", "sac", "--resume", str(out2 / "final_model.zip"),
                 "--out", str(out2), "--quiet"]) == 2
    assert "trained with algo='ppo'" in capsys.readouterr().err


def test_compare_prints_one_table(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--policy", "reference", "--policy", "hover", "--scenario",
                 "hover-terminal", "--episodes", "2", "--set", "time_limit=1.0", "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "reference[se3_drag]" in text and "| hover |" in text
    data = json.loads((out / "comparison.json").read_text())
    assert [d["policy"] for d in data] == ["reference[se3_drag]", "hover"]
    # the second paired against the first, episode by episode
    assert "paired" not in data[0] and data[1]["paired"]["against"] == "reference[se3_drag]"
    pair = data[1]["paired"]
    assert pair["episodes"] == 2 and pair["successes"] == round(2 * data[1]["success_rate"])
    assert pair["successes_before"] == round(2 * data[0]["success_rate"])
    assert "McNemar exact p" in text


@pytest.mark.parametrize("name,scenario", [("ppo-hover-terminal", "hover-terminal"),
                                           ("ppo-hover-terminal-realistic", "hover-terminal"),
                                           ("ppo-residual-circling-terminal",
                                            "circling-terminal")])
def test_shipped_agents_load_and_fly(name, scenario):
    folder = Path(__file__).parent.parent / "agents" / "trained" / name
    meta = json.loads((folder / "agent.json").read_text())
    assert "train" in meta["command"] and meta["settings"]["seed"] == 1
    assert meta["record"]["best"]["timesteps"] > 0
    env = _env(scenario=scenario, time_limit=3.0)
    policy = load_policy(folder / "best_model.zip", env)
    res = run_episode(env, policy, 2000)
    assert res.outcome in ("captured", "timeout", "hard_landing", "crashed_platform")
    env.close()
