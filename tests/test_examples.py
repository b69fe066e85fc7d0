"""Every script in ``examples/`` runs (tiny budgets) and prints what it promises."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = {
    "gymnasium_loop.py": (["--steps", "200"], "200 steps"),
    "custom_scenario.py": (["--time-limit", "20"], "m/s circle of 60 m"),
    "score_your_policy.py": (["--episodes", "2"], "| weak-thrust | hover-terminal | 2"),
    "train_sb3.py": (["--timesteps", "128", "--envs", "1", "--eval-episodes", "1"],
                     "trained 128 steps"),
    "touchdown_anatomy.py": (["--scenario", "hover-terminal", "--seed", "0", "--last", "1"],
                             "  tracking "),
}


def test_every_example_is_tested():
    assert sorted(p.name for p in (ROOT / "examples").glob("*.py")) == sorted(EXAMPLES)


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_example_runs(name, tmp_path):
    if name == "train_sb3.py":
        pytest.importorskip("stable_baselines3")
    args, expect = EXAMPLES[name]
    if name == "train_sb3.py":
        args = [*args, "--out", str(tmp_path / "ppo")]
    run = subprocess.run([sys.executable, str(ROOT / "examples" / name), *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert expect in run.stdout, run.stdout[-2000:]
    assert "pybullet build time" not in run.stderr  # the banner is silenced
    if name == "train_sb3.py":  # and through the vector entry point's batched step
        run = subprocess.run([sys.executable, str(ROOT / "examples" / name), *args,
                              "--batched"], cwd=ROOT, capture_output=True, text=True,
                             timeout=600)
        assert run.returncode == 0, run.stderr[-3000:]
        assert expect in run.stdout, run.stdout[-2000:]
