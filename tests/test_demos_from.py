"""``train --algo bc|dagger --demos-from``: a student learnt from a saved run's
demonstrations, the same one the recording run learnt, and sets that do not fit refused."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402

from agents.imitation import Demonstrations  # noqa: E402
from train.cli import main  # noqa: E402
from train.imitate import ImitationSettings, imitate  # noqa: E402

TINY = {"time_limit": 4.0}


def _weights(path):
    return {k: v.numpy() for k, v in PPO.load(str(path), device="cpu").policy.state_dict().items()}


def test_bc_from_saved_demonstrations_is_the_recording_runs_student(tmp_path, capsys):
    rec = imitate(ImitationSettings(algo="dagger", scenario="hover-terminal", demos=1,
                                    rounds=1, eval_episodes=1, out=str(tmp_path / "dagger"),
                                    progress=False, overrides=TINY))
    saved = tmp_path / "dagger" / "demonstrations.npz"
    demos = Demonstrations.load(saved)
    first = demos.demonstrations_only()
    assert len(demos.episodes) > 1 and len(first.episodes) == 1  # the round's rows are left
    assert 0 < len(first) < len(demos) == rec["rows"]
    again = imitate(ImitationSettings(algo="bc", scenario="hover-terminal", demos_from=str(saved),
                                      eval_episodes=1, out=str(tmp_path / "bc"),
                                      progress=False, overrides=TINY))
    assert again["rows"] == len(first)
    mine, theirs = (_weights(tmp_path / "bc" / "final_model.zip"),
                    _weights(tmp_path / "dagger" / "checkpoints" / "round_0.zip"))
    assert mine.keys() == theirs.keys()
    # the same rows: the same normalisation, bit for bit
    norms = [pickle.loads(p.read_bytes()).obs_rms for p in (
        tmp_path / "bc" / "final_model.vecnormalize.pkl",
        tmp_path / "dagger" / "checkpoints" / "round_0.vecnormalize.pkl")]
    np.testing.assert_array_equal(norms[0].mean, norms[1].mean)
    np.testing.assert_array_equal(norms[0].var, norms[1].var)
    # and the same student: the same seeds and rows; to float rounding only, because the
    # first model built in a process differs from later ones with the same seed by ~1e-6
    # (two recording runs in one process differ so; the second and a third agree exactly)
    for k in mine:
        np.testing.assert_allclose(mine[k], theirs[k], rtol=0, atol=2e-5, err_msg=k)
    meta = json.loads((tmp_path / "bc" / "agent.json").read_text())
    assert meta["settings"]["demos_from"] == str(saved)
    assert meta["record"]["imitation"]["demos"] == 1
    # sets that do not fit this run, and bad combinations, are refused by name
    for kwargs, msg in (({"scenario": "hover"}, "its scenarios"),
                        ({"overrides": {"time_limit": 5.0}}, "its overrides"),
                        ({"config": None, "observation": "vision"}, "its observation"),
                        ({"demos": 3}, "--demos and --demos-from")):
        settings = {"algo": "bc", "scenario": "hover-terminal", "demos_from": str(saved),
                    "eval_episodes": 1, "out": str(tmp_path / "x"), "progress": False,
                    "overrides": TINY, **kwargs}
        with pytest.raises(ValueError, match=msg):
            imitate(ImitationSettings(**settings))
    (tmp_path / "junk.npz").write_bytes(b"junk")
    argv = ["train", "--algo", "bc", "--scenario", "hover-terminal", "--quiet", "--out",
            str(tmp_path / "y"), "--set", "time_limit=4.0"]
    assert main([*argv, "--demos-from", str(tmp_path / "junk.npz")]) == 2
    assert "not a demonstration set" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo", "--demos-from", str(saved), "--out",
                 str(tmp_path / "z")]) == 2
    assert "--demos-from" in capsys.readouterr().err


def test_demonstration_sets_pool_in_order_and_an_episode_twice_is_refused(tmp_path, capsys):
    sets = []
    for seed in (0, 1):
        imitate(ImitationSettings(algo="bc", scenario="hover-terminal", demos=1, seed=seed,
                                  eval_episodes=1, out=str(tmp_path / f"rec{seed}"),
                                  progress=False, overrides=TINY))
        sets.append(Demonstrations.load(tmp_path / f"rec{seed}" / "demonstrations.npz"))
    paths = [str(tmp_path / f"rec{s}" / "demonstrations.npz") for s in (1, 0)]
    argv = ["train", "--algo", "bc", "--scenario", "hover-terminal", "--quiet", "--set",
            "time_limit=4.0", "--eval-episodes", "1"]
    assert main([*argv, "--out", str(tmp_path / "pooled"), "--demos-from", *paths]) == 0
    pooled = Demonstrations.load(tmp_path / "pooled" / "demonstrations.npz")
    # the second set's rows after the first's, each episode's rows still its own
    assert [e["seed"] for e in pooled.episodes] == [sets[1].episodes[0]["seed"],
                                                    sets[0].episodes[0]["seed"]]
    np.testing.assert_array_equal(pooled.obs, np.concatenate([sets[1].obs, sets[0].obs]))
    np.testing.assert_array_equal(pooled.labels,
                                  np.concatenate([sets[1].labels, sets[0].labels]))
    np.testing.assert_array_equal(pooled.episode, np.repeat([0, 1], [len(sets[1]),
                                                                      len(sets[0])]))
    meta = json.loads((tmp_path / "pooled" / "agent.json").read_text())
    assert meta["settings"]["demos_from"] == paths
    assert meta["record"]["imitation"]["demos"] == 2
    assert main([*argv, "--out", str(tmp_path / "twice"), "--demos-from", paths[0],
                 paths[1], paths[0]]) == 2
    assert "also in" in capsys.readouterr().err
    assert not (tmp_path / "twice" / "final_model.zip").exists()
