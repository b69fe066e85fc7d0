"""Environment throughput: steps per second and real-time factor on one core.

    python benchmarks/env_throughput.py [--steps 3000] [--repeats 5] [--observation state]
                                        [--set camera=False]

Each repeat runs ``--steps`` control steps of ``gymnasium.make("AerialRecovery-v0", ...)`` (all
the default wrappers) with a hover-thrust action plus small random body rates, resetting when
an episode ends, and times them with ``time.perf_counter``, after one untimed warm-up step
(it loads the compiled physics step, a one-time ~0.15 s from Numba's cache, ~3 s the first
time after an install). Printed: the median over repeats of steps per second and of the
real-time factor (simulated seconds per wall second), the spread (min-max), and the floor:
the real-time factor PyBullet's bare ``stepSimulation`` of this scene alone would allow at
this many physics steps per control step (what a simulator that hands every physics step
to PyBullet cannot beat; the free-flight integrator can). Pin to one core with
``taskset -c 0`` for a one-core figure.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import aerial_recovery_env  # noqa: F401


def run(scenario: str, observation: str, steps: int, repeats: int, seed: int,
        extra: dict) -> dict:
    env = gym.make("AerialRecovery-v0", scenario=scenario, observation=observation, **extra)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    actions = np.tile(u.hover_action, (steps, 1))
    actions[:, 1:] += 0.02 * rng.standard_normal((steps, 3))
    env.reset(seed=seed)
    env.step(actions[0])  # warm-up: load the compiled kernels
    sps, rtf = [], []
    for rep in range(repeats):
        env.reset(seed=seed + rep)
        t0 = time.perf_counter()
        for k in range(steps):
            _, _, term, trunc, _ = env.step(actions[k])
            if term or trunc:
                env.reset()
        wall = time.perf_counter() - t0
        sps.append(steps / wall)
        rtf.append(steps * u.control_dt / wall)
    # (a release before the floor was measured has no bare_step_seconds: no floor for it)
    floor = (1.0 / (u.world.bare_step_seconds() * u.scenario.physics_hz)
             if hasattr(u.world, "bare_step_seconds") else float("nan"))
    env.close()
    return {"sps": sps, "rtf": rtf, "control_hz": u.scenario.control_hz,
            "physics_hz": u.scenario.physics_hz, "floor_rtf": floor}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="hover-terminal,circling-terminal,hover")
    ap.add_argument("--observation", default="state")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override, e.g. camera=False (repeatable)")
    ap.add_argument("--json", action="store_true",
                    help="print one JSON object of the raw figures instead of the table")
    args = ap.parse_args()
    extra = {}
    for item in args.set:
        key, _, value = item.partition("=")
        extra[key] = {"True": True, "False": False}.get(value, value)
        if isinstance(extra[key], str):
            try:
                extra[key] = float(value) if "." in value else int(value)
            except ValueError:
                pass
    if args.json:
        import json

        print(json.dumps({name: run(name, args.observation, args.steps, args.repeats,
                                    args.seed, extra)
                          for name in args.scenarios.split(",")}))
        return
    label = args.observation + ("" if not args.set else " " + ",".join(args.set))
    print(f"{'scenario':20s} {'obs / settings':24s} {'ctrl/phys Hz':>12s} {'steps/s':>9s} "
          f"{'RTF':>7s} {'RTF min-max':>14s} {'floor RTF':>10s}")
    for name in args.scenarios.split(","):
        r = run(name, args.observation, args.steps, args.repeats, args.seed, extra)
        print(f"{name:20s} {label:24s} {r['control_hz']:>5d}/{r['physics_hz']:<6d} "
              f"{statistics.median(r['sps']):9.0f} {statistics.median(r['rtf']):7.1f} "
              f"{min(r['rtf']):6.1f}-{max(r['rtf']):<6.1f} {r['floor_rtf']:10.1f}")


if __name__ == "__main__":
    main()
