"""The reference pipeline of this checkout against a commit's, in one process, in lockstep.

    python benchmarks/lockstep.py BASE [--scenario circling] [--seconds 40] [--seed 0]
                                       [--repeats 6] [--chunk 50] [--allow-different]

Flies one recovery with this checkout's reference policy (the camera on, as an evaluation
flies it) and records its observations and actions. Then imports ``BASE``'s ``baselines``
package under another name (``git archive BASE baselines``, unpacked into a temporary
directory as ``baselines_base``: the package imports itself relatively, so the two live side
by side, both on this checkout's environment package) and feeds the recorded observations to
both pipelines side by side, ``--chunk`` steps of one, then the same steps of the other, the
order alternating chunk by chunk, ``--repeats`` times over the recovery (after a warm-up
pass). Machine-load drift, which moves a process-level comparison by tens of percent on a
shared machine, then falls on both within milliseconds. Prints the median and quartiles of
the per-chunk time ratios (HEAD over BASE), the ratio of the total times and BASE's mean
microseconds a step. Each pipeline's actions are checked against the recorded ones (both
must fly exactly as this checkout did; ``--allow-different`` times a BASE whose behaviour
differs). ``benchmarks/pipeline.py`` times the pipeline inside a recovery; this one gives
the finer A/B. Pin it with ``taskset -c 0`` for a one-core figure.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def record(scenario: str, seconds: float, seed: int,
           compiled: bool = True) -> tuple[list, list]:
    """The observations and actions of one recovery flown by this checkout's reference
    (``compiled=False``: its Python step, which calls the generator's kernel from Python;
    the same actions)."""
    from aerial_recovery_env import AerialRecoveryEnv
    from baselines.reference import ReferencePolicy

    env = AerialRecoveryEnv(scenario=scenario, observation="vision")
    policy = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=seed)
    if not compiled:
        policy.predict(obs)
        policy.reset()
        policy.pipeline(0).compiled = None
    observations, actions = [], []
    for _ in range(int(seconds * env.scenario.control_hz)):
        observations.append(obs["state"].copy())
        a, _ = policy.predict(obs)
        actions.append(a.tobytes())
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    env.close()
    return observations, actions


def base_policy_class(commit: str, where: Path):
    """``BASE``'s ``ReferencePolicy``, from its ``baselines`` imported as ``baselines_base``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "baselines"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    (where / "baselines").rename(where / "baselines_base")
    sys.path.insert(0, str(where))
    return importlib.import_module("baselines_base.reference").ReferencePolicy


def fly(policy, observations: list, actions: list, lo: int, hi: int, check: bool) -> float:
    """Seconds to step ``policy`` over observations ``lo..hi-1``."""
    t0 = time.perf_counter()
    for k in range(lo, hi):
        a, _ = policy.predict(observations[k])
        if check and a.tobytes() != actions[k]:
            raise SystemExit(f"step {k}: the actions differ from the recorded ones "
                             "(--allow-different times them anyway)")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", help="a commit whose baselines package to fly beside this one")
    ap.add_argument("--scenario", default="circling")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=6)
    ap.add_argument("--chunk", type=int, default=50)
    ap.add_argument("--allow-different", action="store_true")
    args = ap.parse_args()
    if args.repeats < 1 or args.chunk < 1 or not args.seconds > 0.0:
        ap.error("--repeats and --chunk must be >= 1 and --seconds > 0")
    from aerial_recovery_env import AerialRecoveryEnv
    from baselines.reference import ReferencePolicy

    observations, actions = record(args.scenario, args.seconds, args.seed)
    env = AerialRecoveryEnv(scenario=args.scenario, observation="vision")
    with tempfile.TemporaryDirectory() as tmp:
        base = base_policy_class(args.base, Path(tmp)).from_env(env)
        head = ReferencePolicy.from_env(env)
        env.close()
        check = not args.allow_different
        ratios, total = [], {"BASE": 0.0, "HEAD": 0.0}
        n = len(observations)
        for rep in range(args.repeats + 1):       # the first pass warms both up
            base.reset()
            head.reset()
            for c, lo in enumerate(range(0, n, args.chunk)):
                hi = min(lo + args.chunk, n)
                order = [("BASE", base), ("HEAD", head)]
                if (c + rep) % 2:
                    order.reverse()
                t = {name: fly(pol, observations, actions, lo, hi, check) for name, pol in order}
                if rep > 0:
                    ratios.append(t["HEAD"] / t["BASE"])
                    for name in total:
                        total[name] += t[name]
    r = np.array(ratios)
    per_step = 1e6 * total["BASE"] / (n * args.repeats)
    print(f"{args.scenario}, seed {args.seed}: {n} steps, {args.repeats} repeats in "
          f"{args.chunk}-step chunks against {args.base}"
          + ("" if args.allow_different else "; every action the same as recorded"))
    print(f"HEAD / BASE per chunk: median {np.median(r):.3f}, quartiles "
          f"{np.percentile(r, 25):.3f}-{np.percentile(r, 75):.3f}; of the totals "
          f"{total['HEAD'] / total['BASE']:.3f}; BASE {per_step:.1f} us a step")


if __name__ == "__main__":
    main()
