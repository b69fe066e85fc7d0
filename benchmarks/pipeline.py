"""Compute time of the reference pipeline per 100 Hz step: filter, MPC solve, controller.

    python benchmarks/pipeline.py [--scenario circling] [--seconds 40] [--seed 0]

Flies one recovery with the reference policy, timing each part of every step with
``time.perf_counter`` (the environment's own time is not counted). Prints the median and 99th
percentile in milliseconds. Pin to one core with ``taskset -c 0`` for a one-core figure.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from aerial_recovery_env import AerialRecoveryEnv
from baselines.reference import ReferencePolicy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="circling")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    env = AerialRecoveryEnv(scenario=args.scenario)
    policy = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=args.seed)
    policy.predict(obs)  # builds the pipeline
    pipe = policy.pipeline(0)
    timings: dict[str, list[float]] = {"filter": [], "mpc": [], "controller": []}

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            timings[name].append(time.perf_counter() - t0)
            return out
        return wrapper

    kf = pipe.kf
    kf.predict = timed("filter", kf.predict)
    kf.update_radio = timed("filter", kf.update_radio)
    kf.update_vision = timed("filter", kf.update_vision)
    pipe.mpc.solve = timed("mpc", pipe.mpc.solve)
    pipe.controller = timed("controller", pipe.controller)
    whole = []
    for _ in range(int(args.seconds * env.scenario.control_hz)):
        t0 = time.perf_counter()
        a, _ = policy.predict(obs)
        whole.append(time.perf_counter() - t0)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    env.close()
    n = len(whole)
    print(f"{args.scenario}, {n} steps; milliseconds per 100 Hz step")
    print(f"{'part':12s} {'median':>8s} {'p99':>8s}")
    # the filter runs predict + any updates in one step: sum them per step
    per_step_filter = np.array(timings["filter"])
    rows = {"mpc solve": np.array(timings["mpc"]), "controller": np.array(timings["controller"]),
            "filter call": per_step_filter, "whole step": np.array(whole)}
    for name, v in rows.items():
        print(f"{name:12s} {1e3 * np.median(v):8.3f} {1e3 * np.percentile(v, 99):8.3f}")


if __name__ == "__main__":
    main()
