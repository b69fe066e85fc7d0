"""The students shipped in ``agents/trained/``: each loads and flies as it was trained, and a
derived agent is its source but for the setting it names."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

pytest.importorskip("stable_baselines3")

from agents.checkpoint import load_policy  # noqa: E402
from train.evaluate import run_episode  # noqa: E402

TRAINED = Path(__file__).parent.parent / "agents" / "trained"


@pytest.mark.parametrize("name,scenario,observation", [
    ("dagger-hover", "hover", "state"), ("dagger-circling", "circling", "state"),
    ("bc-circling", "circling", "state"), ("bc-circling-near", "circling", "state"),
    ("dagger-circling-near", "circling", "state"),
    ("dagger-circling-gusty", "circling-gusty", "state"),
    ("bc-circling-gusty", "circling-gusty", "state"),
    ("bc-circling-gusty-ensemble", "circling-gusty", "state"),
    ("bc-circling-gusty-ensemble-100hz", "circling-gusty", "state"),
    ("dagger-vision-hover-terminal", "hover-terminal", "vision")])
def test_shipped_students_load_and_fly(name, scenario, observation):
    folder = TRAINED / name
    meta = json.loads((folder / "agent.json").read_text())
    assert meta["settings"]["algo"] in ("bc", "dagger") and meta["record"]["wall_time_s"] > 0
    assert [r["stage"] for r in meta["record"]["rounds"]] == list(
        range(meta["record"]["imitation"]["rounds"] + 1))
    provenance = json.loads((folder / "demonstrations.json").read_text())
    assert provenance["rows"] == meta["record"]["rows"]
    # as it was trained: the state students with the camera off unless they read the tags
    env = gym.make("AerialRecovery-v0", scenario=scenario, observation=observation,
                   time_limit=3.0, **meta["config"]["train_overrides"])
    res = run_episode(env, load_policy(folder / "best_model.zip", env), 2000)
    assert res.outcome == "timeout" and res.time_s == pytest.approx(3.0)
    env.close()


def test_the_100hz_ensemble_is_the_shipped_ensemble_deciding_every_step():
    """``bc-circling-gusty-ensemble-100hz`` is ``bc-circling-gusty-ensemble``, byte for byte,
    but for its adapter's ``action_repeat`` (2 -> 1) and the note that names the change; and
    the loaded policy's adapter decides every control step."""
    base = TRAINED / "bc-circling-gusty-ensemble"
    fast = TRAINED / "bc-circling-gusty-ensemble-100hz"
    for name in ("best_model.zip", "best_model.vecnormalize.pkl", "demonstrations.json",
                 "evaluations.csv", "learning_curve.png"):
        assert (fast / name).read_bytes() == (base / name).read_bytes(), name
    a, b = (json.loads((d / "agent.json").read_text()) for d in (base, fast))
    assert b.pop("derived_from")["changed"] == {"adapter.action_repeat": [2, 1]}
    assert a["adapter"]["action_repeat"] == a["config"]["adapter"]["action_repeat"] == 2
    assert b["adapter"]["action_repeat"] == b["config"]["adapter"]["action_repeat"] == 1
    b["adapter"]["action_repeat"] = b["config"]["adapter"]["action_repeat"] = 2
    assert a == b
    env = gym.make("AerialRecovery-v0", scenario="circling-gusty", observation="state",
                   time_limit=3.0)
    assert load_policy(fast / "best_model.zip", env).adapter.config.action_repeat == 1
    env.close()
