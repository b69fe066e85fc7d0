"""Compute time of the reference pipeline per 100 Hz step: filter, MPC step, controller.

    python benchmarks/pipeline.py [--scenario circling] [--seconds 40] [--seed 0]
                                  [--solvers active-set,osqp] [--json]

Flies one recovery with the reference policy for each MPC solver (the exact active-set
method, the default, and OSQP, the previous one), timing each part of every step with
``time.perf_counter`` (the environment's own time is not counted), then times the
environment's own step with the camera off (a hover-thrust action, as
``benchmarks/env_throughput.py`` flies) in the same run. Prints the median, mean and 99th
percentile in milliseconds, the whole step's ratio to the environment's, the whole step in
the same recovery flown with the camera off (state observations: no tag fixes, no frames
rendered between the pipeline's steps, which evict its data from the caches), and the share
of the recovery's own time (the environment stepped with its camera, as an evaluation steps
it) that the pipeline takes. Pin to one core
with ``taskset -c 0`` for a one-core figure.
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np

from aerial_recovery_env import AerialRecoveryEnv
from baselines.mpc import MPCConfig
from baselines.reference import ReferencePolicy


def fly(scenario: str, seconds: float, seed: int, solver: str,
        camera: bool = True) -> dict[str, np.ndarray]:
    env = AerialRecoveryEnv(scenario=scenario, camera=camera)
    policy = ReferencePolicy.from_env(env, mpc=MPCConfig(solver=solver))
    obs, _ = env.reset(seed=seed)
    policy.predict(obs)  # builds the pipeline (and loads the compiled solver)
    policy.reset()
    pipe = policy.pipeline(0)
    timings: dict[str, list[float]] = {"filter": [], "mpc": [], "controller": [], "call": []}

    def timed(name, fn):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            timings[name].append(time.perf_counter() - t0)
            return out
        return wrapper

    kf = pipe.kf
    if getattr(pipe, "whole", None) is not None:
        # the whole step in one compiled call (baselines/whole.py) from the second step on:
        # the tracker, the state machine, the generator and the controller all within it
        import baselines.reference as reference_module

        reference_module.packed_step = timed("call", reference_module.packed_step)
    compiled = getattr(pipe, "compiled", None)   # (None before the compiled step)
    if compiled is not None:   # the tracker's whole step is one compiled call
        pipe.tracker.step_vector = timed("filter", pipe.tracker.step_vector)
    else:
        kf.predict = timed("filter", kf.predict)
        kf.update_radio = timed("filter", kf.update_radio)
        kf.update_vision = timed("filter", kf.update_vision)
    fused = getattr(pipe, "fused", None)
    if fused is not None:
        # one compiled call from the estimate to the action: timed as the generator's step
        # (the reference over the horizon, the solve and the model's advance, and the
        # controller with it: no controller of its own)
        import baselines.fused as fused_module

        fused_module.fused_step = timed("mpc", fused_module.fused_step)
    pipe.mpc.step = timed("mpc", pipe.mpc.step)   # the solve and the model's advance
    if compiled is not None:
        # the compiled end of the step (the yaw, the gust features, the SE(3) law and the
        # encoding) stands for the controller's call: it is timed as the controller
        compiled.command = timed("controller", compiled.command)
    else:
        pipe.controller = timed("controller", pipe.controller)
    whole, flown = [], []
    outcome = "running"
    for _ in range(int(seconds * env.scenario.control_hz)):
        t0 = time.perf_counter()
        a, _ = policy.predict(obs)
        t1 = time.perf_counter()
        obs, _, term, trunc, info = env.step(a)
        whole.append(t1 - t0)
        flown.append(time.perf_counter() - t1)
        if term or trunc:
            outcome = info["outcome"]
            break
    env.close()
    # (the filter's calls are predict plus any updates in a step; each is timed alone)
    if getattr(pipe, "whole", None) is not None:
        reference_module.packed_step = reference_module.packed_step.__wrapped__
    return {"compiled call": np.array(timings["call"]), "mpc step": np.array(timings["mpc"]),
            "controller": np.array(timings["controller"]),
            "filter call": np.array(timings["filter"]), "whole step": np.array(whole),
            "recovery env step": np.array(flown), "outcome": outcome}


def env_step(scenario: str, steps: int, seed: int) -> np.ndarray:
    env = AerialRecoveryEnv(scenario=scenario, camera=False)
    rng = np.random.default_rng(seed)
    actions = np.tile(env.hover_action, (steps, 1))
    actions[:, 1:] += 0.02 * rng.standard_normal((steps, 3))
    env.reset(seed=seed)
    env.step(actions[0])
    out = []
    for k in range(steps):
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(actions[k])
        out.append(time.perf_counter() - t0)
        if term or trunc:
            env.reset()
    env.close()
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="circling")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solvers", default="active-set,osqp",
                    help="MPC solvers to fly, comma-separated (the first is the default's)")
    ap.add_argument("--json", action="store_true",
                    help="print one JSON object of the medians (ms) instead of the table")
    args = ap.parse_args()
    solvers = args.solvers.split(",")
    if not solvers or any(x not in ("active-set", "osqp") for x in solvers):
        ap.error(f"--solvers: choose from active-set, osqp; got {args.solvers!r}")
    runs = {s: fly(args.scenario, args.seconds, args.seed, s) for s in solvers}
    # the same recovery without the camera (state observations, no tag fixes, no frames
    # rendered between the pipeline's steps), the default solver
    dark = fly(args.scenario, args.seconds, args.seed, solvers[0], camera=False)
    own = env_step(args.scenario, 3000, args.seed)
    if args.json:
        import json

        print(json.dumps({"env_step_ms": 1e3 * float(np.median(own)), **{
            f"{s} {name}_ms": 1e3 * float(np.median(r[name])) if len(r[name]) else None
            for s, r in runs.items()
            for name in ("compiled call", "mpc step", "controller", "whole step")},
            f"{solvers[0]} camera-off whole step_ms": 1e3 * float(np.median(dark["whole step"]))}))
        return
    print(f"{args.scenario}, seed {args.seed}: "
          + ", ".join(f"{s} {len(r['whole step'])} steps ({r['outcome']})"
                      for s, r in runs.items()))
    print("milliseconds per 100 Hz step: median / mean / p99 (the compiled call: the whole "
          "step in one call, baselines/whole.py, from the second step on, with the tracker, "
          "the state machine, the generator and the controller in it; otherwise, where the "
          "step is compiled, the mpc step is one call from the platform's estimate to the "
          "action, the controller within it, and the filter call the tracker's whole step)")
    print(f"{'part':13s} " + " ".join(f"{s:>24s}" for s in runs))
    for name in ("compiled call", "mpc step", "controller", "filter call", "whole step"):
        cells = [f"{1e3 * np.median(r[name]):6.3f} {1e3 * np.mean(r[name]):6.3f} "
                 f"{1e3 * np.percentile(r[name], 99):6.3f}" if len(r[name]) else "-"
                 for r in runs.values()]
        print(f"{name:13s} " + " ".join(f"{c:>24s}" for c in cells))
    med = np.median(own)
    print(f"environment step, camera off: {1e3 * med:.3f} ms median "
          f"({1e3 * np.mean(own):.3f} mean)")
    for s, r in runs.items():
        print(f"whole pipeline step / environment step ({s}): "
              f"{np.median(r['whole step']) / med:.2f} (medians)")
        if len(r["compiled call"]):
            print(f"  of the whole step ({s}), the Python around the compiled call: "
                  f"{1e3 * (np.median(r['whole step']) - np.median(r['compiled call'])):.3f} "
                  f"ms (difference of the medians)")
    print(f"the same recovery with the camera off ({solvers[0]}): whole pipeline step "
          f"{1e3 * np.median(dark['whole step']):.3f} ms median, "
          f"{np.median(dark['whole step']) / med:.2f} of the environment step")
    for s, r in runs.items():
        env_t, pipe_t = r["recovery env step"], r["whole step"]
        print(f"in the recovery itself ({s}, camera on): environment step "
              f"{1e3 * np.median(env_t):.3f} ms median, {1e3 * np.mean(env_t):.3f} mean; "
              f"the pipeline {pipe_t.sum() / (pipe_t.sum() + env_t.sum()):.0%} of the time")


if __name__ == "__main__":
    main()
