"""Vector environment and training throughput.

    python benchmarks/vector.py [--steps 300] [--rounds 3] [--sizes 1,4,16] [--in-turn]
                                [--scenario hover-terminal]
    python benchmarks/vector.py --train [--timesteps 16384] [--runs subproc:2,batched:16]

Without ``--train``: aggregate environment steps per second of
``gymnasium.make_vec("AerialRecovery-v0", num_envs=N, vectorization_mode="vector_entry_point")``
(``state``, camera off, ``--scenario``, by default ``hover-terminal``, random actions,
autoreset) for each N, beside a
single ``gymnasium.make`` environment, interleaved round by round in this process (with
``--in-turn`` also the vector environment stepping its environments in turn instead of its
batched step); pin it with ``taskset -c 0`` for a one-core figure. With ``--train``: agent
steps (SB3 timesteps) per minute of ``aerial-recovery train --algo ppo`` (the shipped PPO
configuration, ``state``, ``hover-terminal``) for each ``vector:envs[:workers]`` run
(``batched:32:2``: 32 environments in two worker processes), wall time including PPO's
updates.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import gymnasium as gym
import numpy as np

import aerial_recovery_env  # noqa: F401

KW = dict(scenario="hover-terminal", camera=False)


def _single(steps: int, seed: int) -> float:
    env = gym.make("AerialRecovery-v0", **KW)
    env.reset(seed=seed)
    env.step(env.action_space.sample())
    rng = np.random.default_rng(seed)
    acts = env.unwrapped.hover_action + 0.05 * rng.standard_normal((steps, 4))
    t0 = time.perf_counter()
    for a in acts.astype(np.float32):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - t0
    env.close()
    return steps / wall


def _vector(n: int, steps: int, seed: int, batched: bool = True) -> float:
    # (a release before the batched step takes no ``batched``: it steps in turn)
    extra = {} if batched else {"batched": False}
    venv = gym.make_vec("AerialRecovery-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        **KW, **extra)
    venv.reset(seed=seed)
    hover = venv.envs[0].unwrapped.hover_action
    venv.step(np.tile(hover, (n, 1)))
    rng = np.random.default_rng(seed)
    acts = (hover + 0.05 * rng.standard_normal((steps, n, 4))).astype(np.float32)
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    wall = time.perf_counter() - t0
    venv.close()
    return n * steps / wall


def _train(vector: str, envs: int, timesteps: int, workers: int = 1) -> float:
    import dataclasses

    from train.training import TrainSettings, train

    # a release before the vector choice (run with PYTHONPATH at its checkout) has only
    # subprocesses
    names = {f.name for f in dataclasses.fields(TrainSettings)}
    extra: dict = {"vector": vector} if "vector" in names else {}
    if not extra and vector != "subproc":
        raise SystemExit(f"this release's train has no --vector; {vector!r} needs one")
    if workers > 1:
        if "workers" not in names:
            raise SystemExit("this release's train has no --workers")
        extra["workers"] = workers
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rec = train(TrainSettings(algo="ppo", scenario="hover-terminal", timesteps=timesteps,
                                  envs=envs, out=tmp, eval_freq=10**9, eval_episodes=1,
                                  checkpoint_freq=10**9, progress=False, device="cpu",
                                  **extra))
        wall = time.perf_counter() - t0
    return 60.0 * rec["timesteps"] / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300, help="vector steps per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sizes", default="1,4,16")
    ap.add_argument("--scenario", default="hover-terminal",
                    help="the environments' scenario (camera off)")
    ap.add_argument("--in-turn", action="store_true",
                    help="also the same vector environments stepped in turn (batched=False)")
    ap.add_argument("--train", action="store_true")
    ap.add_argument("--timesteps", type=int, default=16384)
    ap.add_argument("--runs", default="subproc:2,batched:16,subproc:16")
    args = ap.parse_args()
    KW["scenario"] = args.scenario
    if args.train:
        print(f"{'run':16s} {'agent steps/min':>16s}")
        for run in args.runs.split(","):
            vector, envs, *workers = run.split(":")
            rate = _train(vector, int(envs), args.timesteps, int(workers[0]) if workers else 1)
            print(f"{run:16s} {rate:16.0f}")
        return
    sizes = [int(x) for x in args.sizes.split(",")]
    single: list[float] = []
    vec: dict[int, list[float]] = {n: [] for n in sizes}
    turn: dict[int, list[float]] = {n: [] for n in sizes}
    for r in range(args.rounds):
        single.append(_single(args.steps * 4, r))
        for n in sizes:
            vec[n].append(_vector(n, args.steps, r))
            if args.in_turn:
                turn[n].append(_vector(n, args.steps, r, batched=False))
    base = statistics.median(single)
    print(f"single environment: {base:.0f} steps/s (median of {args.rounds})")
    print(f"{'num_envs':>8s} {'aggregate steps/s':>18s} {'x single':>9s}"
          + (f" {'in turn, x single':>18s}" if args.in_turn else ""))
    for n in sizes:
        m = statistics.median(vec[n])
        line = f"{n:8d} {m:18.0f} {m / base:9.2f}"
        if args.in_turn:
            line += f" {statistics.median(turn[n]) / base:18.2f}"
        print(line)


if __name__ == "__main__":
    main()
