"""The Ray backend (issue 17): the same episodes as the local backend, in-process and on a
cluster started with ``ray start --head``; a failing task retried once and reported; a sweep
of two trials, resumed. Ray is part of the test install (``.[ray]``): these tests fail, with
the reason, where it cannot be imported or started."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

try:
    import ray  # noqa: F401
except ImportError as e:  # pragma: no cover - the test install includes ray
    raise ImportError("Ray is not installed; the test command installs it with the package's "
                      "'ray' extra (pip install -e '.[rl,ray,test]')") from e

from tests.ray_tasks import square_or_fail  # noqa: E402
from train.backend import Backend  # noqa: E402
from train.cli import main  # noqa: E402
from train.evaluate import PolicySpec, evaluate  # noqa: E402
from train.sweep import load_sweep, sweep  # noqa: E402

FAST = {"camera": False, "time_limit": 3.0}
REF = PolicySpec.parse("reference")


def _local(episodes: int, seed: int) -> list[dict]:
    return [asdict(r) for r in evaluate(REF, "hover-terminal", "state", episodes, seed, FAST)]


def test_ray_gives_the_local_episodes_and_retries_a_failure_once(tmp_path):
    said: list[str] = []
    with Backend("ray", jobs=2, say=said.append) as b:
        assert ray.is_initialized() and b.workers == 2
        for batch in (None, 2):  # one seed per task, and uneven batches (2 + 1)
            got = [asdict(r) for r in evaluate(REF, "hover-terminal", "state", 3, 40, FAST,
                                               backend=b, batch=batch)]
            assert json.dumps(got) == json.dumps(_local(3, 40))  # NaN-safe, bit for bit
        order: list[int] = []
        out = b.map(square_or_fail, [(x, "once", str(tmp_path)) for x in range(5)],
                    progress=order.append, describe=lambda a: f"x={a[0]}")
        assert out == [0, 1, 4, 9, 16] and sorted(order) == out
        assert b.retried == ["x=3"] and any("x=3 failed" in m and "retrying" in m
                                            for m in said)
        with pytest.raises(RuntimeError, match=r"1 of 5 task\(s\) failed twice.*x=3"):
            b.map(square_or_fail, [(x, "always", str(tmp_path)) for x in range(5)],
                  describe=lambda a: f"x={a[0]}")
    assert not ray.is_initialized()  # the backend stops the instance it started


def test_backend_settings_are_checked():
    with pytest.raises(ValueError, match="--backend must be one of local, ray"):
        Backend("dask")
    with pytest.raises(ValueError, match="--address applies to --backend ray only"):
        Backend("local", address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="--jobs must be an integer >= 1"):
        Backend("ray", jobs=0)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster():
    """A Ray head on the loopback address, started as a user would and stopped afterwards."""
    exe = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    assert exe, "the 'ray' command is not on PATH (pip install '.[ray]')"
    port = _free_port()
    start = subprocess.run(
        [exe, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
         "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats"],
        capture_output=True, text=True, timeout=120)
    assert start.returncode == 0, f"ray start --head failed:\n{start.stdout}\n{start.stderr}"
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([exe, "stop", "--force"], capture_output=True, timeout=120)


def test_cli_on_a_cluster_started_with_ray_start(cluster, tmp_path, capsys):
    base = ["--policy", "reference", "--scenario", "hover-terminal", "--episodes", "3",
            "--seed", "7", "--set", "camera=False", "--set", "time_limit=3.0", "--quiet"]
    assert main(["evaluate", *base, "--out", str(tmp_path / "local")]) == 0
    assert main(["evaluate", *base, "--backend", "ray", "--address", cluster,
                 "--out", str(tmp_path / "ray")]) == 0
    assert ((tmp_path / "ray" / "episodes.csv").read_text()
            == (tmp_path / "local" / "episodes.csv").read_text())
    s_local, s_ray = (json.loads((tmp_path / k / "summary.json").read_text())
                      for k in ("local", "ray"))
    s_local.pop("wall_time_s"), s_ray.pop("wall_time_s")
    assert json.dumps(s_ray) == json.dumps(s_local)
    cmp = ["compare", "--policy", "reference", "--policy", "hover", "--scenario",
           "hover-terminal", "--episodes", "2", "--set", "camera=False", "--set", "time_limit=3.0"]
    assert main([*cmp, "--out", str(tmp_path / "cl")]) == 0
    assert main([*cmp, "--backend", "ray", "--address", cluster,
                 "--out", str(tmp_path / "cr")]) == 0
    a, b = (json.loads((tmp_path / k / "comparison.json").read_text()) for k in ("cl", "cr"))
    for x in (*a, *b):
        x.pop("wall_time_s")
    assert json.dumps(a) == json.dumps(b)
    capsys.readouterr()
    assert main(["evaluate", *base, "--address", cluster]) == 2
    assert "--address applies to --backend ray only" in capsys.readouterr().err


SWEEP = {"format": "aerial-recovery-sweep", "version": 1,
         "train": {"algo": "ppo", "scenario": "hover-terminal", "timesteps": 128, "envs": 1,
                   "eval_freq": 128, "eval_episodes": 1, "checkpoint_freq": 128,
                   "overrides": {"camera": False, "time_limit": 2.0}},
         "seeds": [0],
         "grid": {"hyperparameters.learning_rate": [1e-4, 3e-4],
                  "hyperparameters.n_steps": [64], "hyperparameters.batch_size": [64]}}


def test_a_two_trial_sweep_on_ray_then_resumed(tmp_path):
    pytest.importorskip("stable_baselines3")
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(SWEEP))
    out = tmp_path / "out"
    with Backend("ray", jobs=2) as b:
        rows = sweep(path, out, b)
    assert sorted(r["trial"] for r in rows) == ["000-s0", "001-s0"]
    assert [r["rank"] for r in rows] == [1, 2] and {r["status"] for r in rows} == {"trained"}
    for r in rows:
        folder = out / "trials" / r["trial"]
        cfg = json.loads((folder / "config.json").read_text())
        assert cfg["hyperparameters"]["learning_rate"] == json.loads(r["params"])[
            "hyperparameters.learning_rate"]
        assert (folder / "final_model.zip").is_file()
    assert (out / "trials.md").read_text().count("\n| ") == 2
    stamp = (out / "trials" / "000-s0" / "final_model.zip").stat().st_mtime_ns
    with pytest.raises(ValueError, match="pass --resume"):
        sweep(path, out, Backend("local"))
    again = sweep(path, out, Backend("local"), resume=True)
    assert {r["status"] for r in again} == {"done before"}
    assert [r["success_rate"] for r in again] == [r["success_rate"] for r in rows]
    assert (out / "trials" / "000-s0" / "final_model.zip").stat().st_mtime_ns == stamp
    changed = {**SWEEP, "seeds": [1]}
    path.write_text(json.dumps(changed))
    with pytest.raises(ValueError, match="is a different sweep"):
        sweep(path, out, Backend("local"), resume=True)


@pytest.mark.parametrize("edit, msg", [
    ({"format": "x"}, "not a sweep file"),
    ({"grid": {"a": []}}, "grid must map parameters to non-empty lists"),
    ({"random": {"trials": 2, "space": {"x": {"normal": [0, 1]}}}}, "random.space.x must be"),
    ({"train": {"algo": "ppo", "out": "x"}}, "unknown or sweep-set setting"),
    ({"seeds": [0, 0]}, "distinct"),
    ({"warp": 1}, "unknown key"),
])
def test_sweep_files_are_checked(tmp_path, edit, msg):
    path = tmp_path / "s.json"
    spec = {**SWEEP, **edit}
    if "random" in edit:
        spec.pop("grid")
    path.write_text(json.dumps(spec))
    with pytest.raises(ValueError, match=msg):
        load_sweep(path)


def test_random_search_is_seeded(tmp_path):
    from train.sweep import points

    spec = {**SWEEP, "random": {"trials": 3, "seed": 4, "space": {
        "hyperparameters.learning_rate": {"log_uniform": [1e-5, 1e-3]},
        "policy.net_arch": {"choice": [[64], [32, 32]]},
        "hyperparameters.n_epochs": {"int": [3, 5]}}}}
    spec.pop("grid")
    a, b = points(spec), points(spec)
    assert a == b and len(a) == 3
    for p in a:
        assert 1e-5 <= p["hyperparameters.learning_rate"] <= 1e-3
        assert p["hyperparameters.n_epochs"] in (3, 4, 5)


def test_shipped_sweep_files_are_valid():
    from train.sweep import trial_config, trials

    files = sorted((Path(__file__).resolve().parents[1] / "sweeps").glob("*.json"))
    assert files
    for f in files:
        spec = load_sweep(f)
        for t in trials(spec):
            trial_config(spec, t.params)
