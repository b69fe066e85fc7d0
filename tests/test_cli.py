"""The command line: outputs, parallel runs, bad input."""

from __future__ import annotations

import csv
import json

import pytest

from train.cli import main

TINY = ["--scenario", "hover-terminal", "--set", "time_limit=1.5", "--quiet"]


def test_evaluate_writes_summary_and_episodes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--policy", "reference", "--episodes", "2", "--seed", "5",
                 "--out", str(out), "--plot", *TINY]) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("policy", "scenario", "episodes", "seed", "success_rate",
                "first_attempt_success_rate", "outcomes", "landing_error_m",
                "touchdown_speed_mps", "time_to_land_s", "wall_time_s", "success_rate_ci95"):
        assert key in s
    assert s["episodes"] == 2 and s["seed"] == 5 and s["scenario"] == "hover-terminal"
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [int(r["seed"]) for r in rows] == [5, 6]
    for name in ("trajectory_3d.png", "position.png", "velocity.png", "rotors.png"):
        assert (out / name).stat().st_size > 10_000
    assert "success rate" in capsys.readouterr().out


def test_jobs_do_not_change_results(tmp_path):
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}"
        assert main(["evaluate", "--policy", "reference", "--episodes", "2", "--jobs",
                     str(jobs), "--out", str(out), *TINY]) == 0
        outs.append([{k: v for k, v in r.items()}
                     for r in csv.DictReader(open(out / "episodes.csv"))])
    assert outs[0] == outs[1]


@pytest.mark.parametrize("args,message", [
    (["--policy", "magic"], "unknown policy 'magic'"),
    (["--policy", "reference", "--scenario", "moon"], "unknown scenario 'moon'"),
    (["--policy", "reference", "--set", "warp=1"], "unknown scenario setting"),
    (["--policy", "reference", "--set", "mother_speed=99"], "mother_speed=99"),
    (["--policy", "reference", "--set", "oops"], "--set expects KEY=VALUE"),
    (["--policy", "missing.zip"], "does not exist"),
    (["--policy", "reference", "--episodes", "0"], "--episodes must be at least 1"),
    (["--policy", "reference", "--reference-set", "blind=1"], "unknown reference setting"),
    (["--policy", "reference", "--reference-set", "preset=stormy"], "unknown reference preset"),
    (["--policy", "hover", "--reference-set", "blind_height=1"], "--policy reference only"),
    (["--policy", "reference", "--reference-set", "mpc.solver=cvxgen"],
     "mpc.solver must be one of active-set, osqp"),
    (["--policy", "reference", "--reference-set", "mpc.horizn=3"], "unknown reference setting"),
    (["--policy", "reference", "--reference-set", "steady_patience=soon"],
     "steady_patience must be a number"),
    (["--policy", "reference", "--reference-set", "steady_patience=-1"],
     "steady_patience must be >= 0 s"),
    (["--policy", "reference", "--reference-set", "sink_hold_heave=1"],
     "sink_hold_heave must be True or False"),
    (["--policy", "reference", "--reference-set", "steady_speed_late=0"],
     "steady_speed_late > 0 m/s"),
    (["--policy", "reference", "--reference-set", "lost_std=near"],
     "lost_std must be a number or None"),
    (["--policy", "dager-hover"], "did you mean dagger-hover"),
    (["--policy", "reference", "--set", "mother_sped=3"], "did you mean mother_speed"),
    (["--policy", "reference", "--scenario", "circlng"], "did you mean circling"),
])
def test_bad_input_exits_with_one_clear_line(args, message, capsys, tmp_path):
    assert main(["evaluate", *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x").exists()  # nothing ran, nothing written


def test_malformed_checkpoint_is_rejected(tmp_path, capsys):
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip at all")
    assert main(["evaluate", "--policy", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "not a Stable-Baselines3 checkpoint" in capsys.readouterr().err


def test_video_is_written(tmp_path):
    out = tmp_path / "v"
    assert main(["evaluate", "--policy", "hover", "--episodes", "1", "--video", "--out",
                 str(out), "--scenario", "hover-terminal", "--set", "time_limit=1.0",
                 "--quiet"]) == 0
    videos = list(out.glob("episode.*"))
    assert videos and videos[0].stat().st_size > 1000


def test_reproduce_rejects_unknown_experiments(capsys, tmp_path):
    assert main(["reproduce", "--only", "table9", "--out", str(tmp_path / "r")]) == 2
    assert "table4" in capsys.readouterr().err


def test_ideal_and_reference_settings_reach_the_episodes(tmp_path):
    out = tmp_path / "ideal"
    assert main(["evaluate", "--policy", "reference", "--episodes", "1", "--ideal",
                 "--reference-set", "lead_circling=0.15", "--reference-set", "preset=gust",
                 "--out", str(out), *TINY]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["overrides"]["capture_rule"] == "lenient" and s["overrides"]["vision_latency"] == 0
    assert "lead_circling=0.15" in s["policy"] and "preset=gust" in s["policy"]


def test_nested_reference_settings_reach_the_generator_and_filter():
    """``--reference-set mpc.<field>`` / ``kalman.<field>`` set one field of the nested
    configuration the preset gives, leaving its other fields as they were."""
    from dataclasses import replace

    from baselines.settings import PolicyConfig
    from train.evaluate import make_env

    env = make_env("circling-gusty", "state", {})
    preset = PolicyConfig.from_env(env)
    cfg = PolicyConfig.from_env(env, **{"mpc.solver": "osqp", "kalman.bias_psd": 2e-3})
    env.close()
    assert cfg.mpc == replace(preset.mpc, solver="osqp")
    assert cfg.kalman == replace(preset.kalman, bias_psd=2e-3)
    assert preset.mpc.solver == "active-set"


def test_reproduce_flies_the_paper_preset_unless_told_otherwise(capsys, tmp_path):
    from baselines.settings import PolicyConfig
    from train.evaluate import make_env, make_policy
    from train.reproduce import _spec

    env = make_env("circling", "state", {})
    assert make_policy(_spec("paper"), env).config == PolicyConfig.from_env(env, "paper")
    default = PolicyConfig.from_env(env)
    assert default != PolicyConfig.from_env(env, "paper") and default.track_q is not None
    # the paper's pipeline and the previous release's presets solve the QP with OSQP
    assert [PolicyConfig.from_env(env, name).mpc.solver for name in
            ("paper", "real-loop", "gust", "tracking", "tracking-gust")] == \
        ["osqp"] * 3 + ["active-set"] * 2
    env.close()
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--only", "hover", "--preset", "fast", "--out", str(tmp_path / "r")])
    assert e.value.code == 2 and "invalid choice: 'fast'" in capsys.readouterr().err


def test_demo_lands_prints_its_score_and_writes_the_plots(tmp_path, capsys):
    """The README's first command (on a shorter mission)."""
    out = tmp_path / "demo"
    assert main(["demo", "--scenario", "hover-terminal", "--seed", "3", "--out", str(out)]) == 0
    assert "success rate" in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text())["success_rate"] == 1.0
    for name in ("trajectory_3d.png", "position.png", "velocity.png", "rotors.png"):
        assert (out / name).stat().st_size > 10_000


def test_the_cli_explains_itself(capsys):
    from aerial_recovery_env import SCENARIOS, __version__
    from agents.shipped import shipped

    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"aerial-recovery {__version__}"
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text.replace("- ", "-") for name in SCENARIOS)
    assert "(default: circling)" in text and "(default: None)" not in text
    assert main(["agents"]) == 0
    out = capsys.readouterr().out
    assert {line.split(" | ")[0].strip("| ") for line in out.splitlines()[2:]
            if line.startswith("| ")} == set(shipped())
    assert main(["scenarios", "--settings"]) == 0
    out = capsys.readouterr().out
    assert "| mother_speed | m/s | [0.0, 30.0] | 11.5 |" in out
    assert all(f"| {name} |" in out for name in SCENARIOS)


def test_compare_shows_outcomes_and_short_names(tmp_path, capsys):
    assert main(["compare", "--policy", "reference", "--policy", "ppo-hover-terminal",
                 "--episodes", "1", "--out", str(tmp_path), *TINY[:-1]]) == 0
    table = capsys.readouterr().out
    assert "| outcomes |" in table and "| ppo-hover-terminal | hover-terminal |" in table
    assert "timeout 1" in table or "captured 1" in table


def test_shipped_agents_load_by_name():
    import gymnasium as gym

    import agents

    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", camera=False)
    policy = agents.load("dagger-hover", env)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert env.action_space.contains(action.astype(env.action_space.dtype))
    with pytest.raises(ValueError, match="did you mean dagger-hover"):
        agents.load("daggerhover", env)
    env.close()
