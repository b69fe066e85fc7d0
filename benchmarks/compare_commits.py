"""Environment throughput (or the reference pipeline's step) of two commits side by side,
interleaved, in one run.

    python benchmarks/compare_commits.py BASE [HEAD] [--rounds 5] [--steps 2000]
                                         [--scenarios hover-terminal,circling-terminal,hover]
                                         [--set camera=False] [--observation state] [--cpu 1]
    python benchmarks/compare_commits.py BASE [HEAD] --bench pipeline [--rounds 3] [--cpu 0]
    python benchmarks/compare_commits.py BASE [HEAD] --bench train --steps 32768 [--rounds 3]
                                         [--base-runs subproc:2] [--head-runs batched:32:2]

Checks both commits out as temporary git worktrees and runs this checkout's
``benchmarks/env_throughput.py`` against each (``PYTHONPATH`` set to the worktree, so the
package under test is the commit's), alternating BASE, HEAD, BASE, HEAD, ... for
``--rounds`` rounds, so machine-load drift falls on both alike. Prints, per scenario, the
median steps per second of each, the ratio of the medians, the median and min-max of the
per-round ratios (each round's HEAD over the BASE run just before it), both real-time
factors, and the PyBullet floor measured in HEAD's runs (``env_throughput.py``).
HEAD defaults to the working tree as it is (uncommitted changes included). With ``--bench
pipeline`` it runs this checkout's ``benchmarks/pipeline.py --json --solvers active-set``
instead (a circling recovery flown by the reference; the commit's package under test) and
prints per round each side's median whole step, its ratio to the same run's camera-off
environment step, and HEAD over BASE. With ``--bench train`` it runs this checkout's
``benchmarks/vector.py --train`` (PPO on ``hover-terminal``, the shipped configuration) with
``--base-runs`` on BASE and ``--head-runs`` on HEAD, interleaved, and prints each run's agent
steps per minute and its median over the rounds against BASE's first run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "env_throughput.py"
PIPELINE = ROOT / "benchmarks" / "pipeline.py"
VECTOR = ROOT / "benchmarks" / "vector.py"


def _worktree(commit: str, where: Path) -> Path:
    path = where / commit.replace("/", "_")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), commit],
                   check=True, capture_output=True)
    return path


def _remove(trees: dict[str, Path]) -> None:
    for tree in trees.values():
        if tree != ROOT:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(tree)], capture_output=True)


def _run(tree: Path, args: argparse.Namespace) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    extra = [x for item in args.set for x in ("--set", item)]
    pin = ["taskset", "-c", str(args.cpu)] if args.cpu is not None else []
    out = subprocess.run([*pin, sys.executable, str(BENCH), "--json", "--repeats", "1",
                          "--steps", str(args.steps), "--scenarios", args.scenarios,
                          "--observation", args.observation, *extra],
                         env=env, cwd=tree, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"the benchmark failed on {tree}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _run_pipeline(tree: Path, args: argparse.Namespace) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    pin = ["taskset", "-c", str(args.cpu)] if args.cpu is not None else []
    out = subprocess.run([*pin, sys.executable, str(PIPELINE), "--json", "--solvers",
                          "active-set"], env=env, cwd=tree, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"the pipeline benchmark failed on {tree}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _compare_pipeline(trees: dict[str, Path], args: argparse.Namespace) -> None:
    whole = "active-set whole step_ms"
    print(f"reference pipeline, circling: {args.rounds} interleaved rounds; ms median")
    print(f"{'round':>5s} {'base step':>10s} {'base/env':>9s} {'head step':>10s} "
          f"{'head/env':>9s} {'head/base':>10s}")
    for k in range(args.rounds):
        b, h = (_run_pipeline(trees[side], args) for side in ("base", "head"))
        print(f"{k + 1:5d} {b[whole]:10.3f} {b[whole] / b['env_step_ms']:9.2f} "
              f"{h[whole]:10.3f} {h[whole] / h['env_step_ms']:9.2f} {h[whole] / b[whole]:10.3f}")


def _run_train(tree: Path, args: argparse.Namespace, runs: str) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    pin = ["taskset", "-c", str(args.cpu)] if args.cpu is not None else []
    out = subprocess.run([*pin, sys.executable, str(VECTOR), "--train", "--timesteps",
                          str(args.steps), "--runs", runs], env=env, cwd=tree,
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"the training benchmark failed on {tree}:\n{out.stderr[-2000:]}")
    rows = [line.split() for line in out.stdout.strip().splitlines()[1:]]
    return {name: float(rate) for name, rate in rows}


def _compare_train(trees: dict[str, Path], args: argparse.Namespace) -> None:
    print(f"PPO training, agent steps per minute ({args.steps} timesteps a run): base "
          f"{args.base_runs}, head {args.head_runs}; {args.rounds} interleaved rounds")
    rates: dict[str, list[float]] = {}
    for k in range(args.rounds):
        row = {}
        for side, runs in (("base", args.base_runs), ("head", args.head_runs)):
            for name, rate in _run_train(trees[side], args, runs).items():
                row[f"{side} {name}"] = rate
                rates.setdefault(f"{side} {name}", []).append(rate)
        print(f"round {k + 1}: " + ", ".join(f"{n} {r:.0f}" for n, r in row.items()))
    base = statistics.median(rates[f"base {args.base_runs.split(',')[0]}"])
    for name, values in rates.items():
        m = statistics.median(values)
        print(f"{name:28s} median {m:8.0f}  x base {m / base:5.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("head", nargs="?", default=None, help="commit (default: the working tree)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--scenarios", default="hover-terminal,circling-terminal,hover")
    ap.add_argument("--observation", default="state", choices=("state", "vision"))
    ap.add_argument("--cpu", type=int, default=None,
                    help="pin every run to this core (taskset), as the README's figures are")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override passed on, e.g. camera=False (repeatable)")
    ap.add_argument("--bench", default="env", choices=("env", "pipeline", "train"),
                    help="env: environment throughput (default); pipeline: the reference's "
                         "step; train: PPO's agent steps per minute (--steps timesteps a run)")
    ap.add_argument("--base-runs", default="subproc:2",
                    help="--bench train: BASE's runs (benchmarks/vector.py --runs)")
    ap.add_argument("--head-runs", default="batched:32:2",
                    help="--bench train: HEAD's runs")
    args = ap.parse_args()
    if args.rounds < 1 or args.steps < 1:
        ap.error("--rounds and --steps must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"base": _worktree(args.base, Path(tmp))}
        trees["head"] = ROOT if args.head is None else _worktree(args.head, Path(tmp))
        if args.bench in ("pipeline", "train"):
            try:
                (_compare_pipeline if args.bench == "pipeline" else _compare_train)(trees, args)
            finally:
                _remove(trees)
            return
        sps: dict[str, dict[str, list[float]]] = {"base": {}, "head": {}}
        floor: dict[str, list[float]] = {}
        hz: dict[str, int] = {}
        try:
            for _ in range(args.rounds):
                for side in ("base", "head"):
                    for name, r in _run(trees[side], args).items():
                        sps[side].setdefault(name, []).extend(r["sps"])
                        hz[name] = r["control_hz"]
                        if side == "head" and r.get("floor_rtf") is not None:
                            floor.setdefault(name, []).append(r["floor_rtf"])
        finally:
            _remove(trees)
    head_label = args.head or "working tree"
    print(f"base {args.base}, head {head_label}: {args.rounds} interleaved rounds of "
          f"{args.steps} steps, {args.observation} {' '.join(args.set)}")
    print(f"{'scenario':20s} {'base steps/s':>13s} {'head steps/s':>13s} {'ratio':>6s} "
          f"{'paired':>7s} {'paired min-max':>15s} {'base RTF':>9s} {'head RTF':>9s} "
          f"{'floor RTF':>10s}")
    for name in sps["base"]:
        b, h = sps["base"][name], sps["head"][name]
        ratios = [y / x for x, y in zip(b, h)]
        print(f"{name:20s} {statistics.median(b):13.0f} {statistics.median(h):13.0f} "
              f"{statistics.median(h) / statistics.median(b):6.3f} "
              f"{statistics.median(ratios):7.3f} {min(ratios):7.3f}-{max(ratios):<7.3f} "
              f"{statistics.median(b) / hz[name]:9.1f} {statistics.median(h) / hz[name]:9.1f} "
              f"{statistics.median(floor.get(name, [float('nan')])):10.1f}")


if __name__ == "__main__":
    main()
