"""The MPC generator's compiled step alone, replayed: this checkout's against a commit's.

    python benchmarks/solver.py [BASE] [--scenario circling] [--seconds 40] [--seed 0]
                                [--every 5] [--rounds 15]

Flies one recovery with the reference policy (the camera on, as an evaluation flies it) and
records the arguments of every ``every``-th call of the generator's compiled step
(``baselines.qp.generator_step``: the three axes' active-set solves and the model's
advance). Then replays those calls, each from a fresh copy of its recorded arguments, through
this checkout's ``baselines/qp.py`` and, given ``BASE``, through that commit's (``git show
BASE:baselines/qp.py`` loaded as a module of its own: the solver's module imports nothing of
the project), alternating the two round by round so that machine-load drift falls on both.
Compares every recorded call's status, plan and advanced model state between the two (the
two commits' ``generator_step`` must take the same arguments: those from the commit that
replaced ``g``'s matrices by the Riccati gains on), saying whether they are the same bit
for bit or else the largest difference of a plan (a change of the solver's numerics), and
prints each side's mean microseconds a call per round, their medians, and the per-round
ratios (HEAD over BASE). Without the pipeline's Python around it and without the
environment between calls, this isolates the solver's own time; ``benchmarks/pipeline.py``
times the whole step. Pin it with ``taskset -c 0`` for a one-core figure.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = (18, 24, 25)   # generator_step's plan, x_next and u_next (written in place)


def record(scenario: str, seconds: float, seed: int, every: int) -> list[tuple]:
    """Arguments (copied) of every ``every``-th generator step of one recovery (the one
    ``lockstep.py`` records)."""
    from lockstep import record as fly  # this directory's: the same recovery

    import baselines.condensed as condensed

    calls: list[tuple] = []
    original = condensed.generator_step

    def spy(*args):
        if len(calls) * every <= spy.count:
            calls.append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args))
        spy.count += 1
        return original(*args)

    spy.count = 0
    condensed.generator_step = spy
    try:
        fly(scenario, seconds, seed, compiled=False)  # (the Python step calls it from Python)
    finally:
        condensed.generator_step = original
    return calls


def load_base(commit: str, where: Path) -> ModuleType:
    """``baselines/qp.py`` at ``commit`` as a module of its own."""
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:baselines/qp.py"],
                            check=True, capture_output=True, text=True).stdout
    path = where / "qp_base.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("qp_base", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def replay(step, calls: list[tuple]) -> tuple[float, list]:
    """Mean seconds a call, and each call's result and outputs."""
    total, results = 0.0, []
    for args in calls:
        fresh = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        t0 = time.perf_counter()
        out = step(*fresh)
        total += time.perf_counter() - t0
        results.append((out, *(fresh[i] for i in OUTPUTS)))
    return total / len(calls), results


def same(a: list, b: list) -> bool:
    return all(x[0] == y[0] and all(np.array_equal(u, v) for u, v in zip(x[1:], y[1:]))
               for x, y in zip(a, b))


def largest_difference(a: list, b: list) -> tuple[int, float]:
    """Calls whose status differs, and the largest difference of a plan between the two."""
    statuses = sum(x[0][0] != y[0][0] for x, y in zip(a, b))
    plans = max(float(np.max(np.abs(x[1] - y[1]))) for x, y in zip(a, b))
    return statuses, plans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", nargs="?", help="a commit whose baselines/qp.py to replay beside")
    ap.add_argument("--scenario", default="circling")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    if args.every < 1 or args.rounds < 1 or not args.seconds > 0.0:
        ap.error("--every and --rounds must be >= 1 and --seconds > 0")
    from baselines.qp import generator_step

    calls = record(args.scenario, args.seconds, args.seed, args.every)
    if not calls:
        sys.exit("no generator step was recorded (a longer --seconds?)")
    with tempfile.TemporaryDirectory() as tmp:
        sides = {"HEAD": generator_step}
        if args.base:
            sides = {"BASE": load_base(args.base, Path(tmp)).generator_step, **sides}
        times: dict[str, list[float]] = {name: [] for name in sides}
        for name, step in sides.items():   # compiles
            try:
                replay(step, calls[:1])
            except TypeError as err:
                sys.exit(f"{name}'s generator_step takes other arguments: {err}")
        results = {}
        for _ in range(args.rounds):
            for name, step in sides.items():
                t, results[name] = replay(step, calls)
                times[name].append(1e6 * t)
    print(f"{args.scenario}, seed {args.seed}: {len(calls)} generator steps replayed, "
          f"{args.rounds} rounds; mean us a call per round")
    for name, ts in times.items():
        print(f"{name:5s} " + " ".join(f"{t:6.1f}" for t in ts)
              + f"   median {statistics.median(ts):.1f}")
    if args.base:
        ratios = [h / b for h, b in zip(times["HEAD"], times["BASE"])]
        print(f"HEAD / BASE per round: median {statistics.median(ratios):.3f}, "
              f"{min(ratios):.3f}-{max(ratios):.3f}")
        if same(results["BASE"], results["HEAD"]):
            print("every status, plan and model state the same bit for bit")
        else:
            statuses, plans = largest_difference(results["BASE"], results["HEAD"])
            print(f"not the same bits: {statuses} statuses differ; plans differ by up to "
                  f"{plans:.3g}")


if __name__ == "__main__":
    main()
