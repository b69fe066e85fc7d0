"""The package as a user installs it (issue 18): the built wheel carries the shipped agents,
the configurations and ``py.typed``, and from outside the clone a shipped agent is named
on the command line."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The wheel built from this tree and installed (no dependencies) into a folder that is
    put ahead of everything else on the path."""
    tmp = tmp_path_factory.mktemp("wheel")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                            str(tmp), str(ROOT)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = next(tmp.glob("aerial_recovery-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for want in ("agents/trained/dagger-hover/best_model.zip",
                 "agents/trained/ppo-hover-terminal/agent.json",
                 "agents/configs/imitation-state.json", "aerial_recovery_env/py.typed"):
        assert want in names, f"{want} is not in the wheel"
    target = tmp / "site"
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                           "--target", str(target), str(wheel)],
                          capture_output=True, text=True, timeout=600)
    assert inst.returncode == 0, inst.stderr[-3000:]
    return target


def test_a_shipped_agent_by_name_from_the_installed_package(installed, tmp_path):
    pytest.importorskip("stable_baselines3")
    env = {**os.environ, "PYTHONPATH": str(installed)}
    where = subprocess.run([sys.executable, "-c", "import agents; print(agents.__file__)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert where.stdout.strip().startswith(str(installed)), where.stdout + where.stderr
    listed = subprocess.run([sys.executable, "-m", "aerial_recovery_env", "agents"],
                            cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=120)
    assert listed.returncode == 0 and "| ppo-hover-terminal | ppo |" in listed.stdout
    run = subprocess.run([sys.executable, "-m", "aerial_recovery_env", "evaluate", "--policy",
                          "ppo-hover-terminal", "--scenario", "hover-terminal", "--episodes",
                          "1", "--set", "camera=False", "--quiet", "--out", "ev"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "ppo-hover-terminal" in run.stdout and (tmp_path / "ev" / "summary.json").is_file()
