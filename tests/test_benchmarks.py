"""The benchmark scripts run and print their figures (a smoke test with tiny runs: the
figures themselves are measured by hand, never asserted here)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_env_throughput_prints_its_figures():
    got = json.loads(_run("benchmarks/env_throughput.py", "--steps", "20", "--repeats", "1",
                          "--scenarios", "hover-terminal", "--set", "camera=False",
                          "--json").strip().splitlines()[-1])
    row = got["hover-terminal"]
    assert row["sps"][0] > 0 and row["floor_rtf"] > 0


def test_pipeline_prints_every_part_and_the_recovery_share():
    text = _run("benchmarks/pipeline.py", "--seconds", "0.3", "--solvers", "active-set,osqp")
    for part in ("compiled call", "mpc step", "controller", "filter call", "whole step",
                 "environment step, camera off", "in the recovery itself (osqp",
                 "the Python around the compiled call"):
        assert part in text, text
    got = json.loads(_run("benchmarks/pipeline.py", "--seconds", "0.3", "--solvers",
                          "active-set", "--json").strip().splitlines()[-1])
    # (the whole step in one compiled call: the generator's step is inside it)
    assert all(got[k] > 0 for k in ("env_step_ms", "active-set compiled call_ms",
                                    "active-set whole step_ms"))
    assert got["active-set mpc step_ms"] is None


def test_vector_and_vision_print_their_tables():
    text = _run("benchmarks/vector.py", "--steps", "5", "--rounds", "1", "--sizes", "1,2")
    assert "x single" in text and text.strip().splitlines()[-1].split()[0] == "2"
    assert "tiny" in _run("benchmarks/vision.py", "--frames", "3")


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="compares commits of a git checkout")
def test_compare_commits_runs_a_commit_against_the_working_tree():
    text = _run("benchmarks/compare_commits.py", "HEAD", "--rounds", "1", "--steps", "20",
                "--scenarios", "hover-terminal", "--set", "camera=False")
    assert "hover-terminal" in text.strip().splitlines()[-1]


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="replays a commit's solver module")
@pytest.mark.slow  # compiles a commit's solver kernels afresh (about 25 s)
def test_solver_replays_a_commit_against_the_working_tree():
    text = _run("benchmarks/solver.py", "HEAD", "--seconds", "1", "--rounds", "1",
                "--every", "4")
    assert "every status, plan and model state the same" in text, text


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="imports a commit's baselines")
@pytest.mark.slow  # compiles a commit's pipeline kernels afresh (about 30 s)
def test_lockstep_flies_a_commit_beside_the_working_tree():
    text = _run("benchmarks/lockstep.py", "HEAD", "--seconds", "1", "--repeats", "1",
                "--chunk", "20")
    assert "every action the same as recorded" in text and "HEAD / BASE per chunk" in text
