"""The Ray backend against the local one: wall time of ``evaluate`` and Ray's overheads.

    python benchmarks/ray_backend.py [--scenario hover-terminal] [--episodes 20] [--repeats 3]
        [--camera]

In one run, alternating the backends ``--repeats`` times, it times

* ``evaluate`` of the reference on the same seeds: in this process (``--jobs 1``), in two
  local worker processes (``--jobs 2``), and as Ray tasks on an in-process instance of the
  machine's CPUs (one seed per task, and the default batches), the Ray instance started
  once beforehand (its start-up is timed apart);
* Ray's overhead per task (trivial tasks, submitted and gathered) and per episode: the Ray
  run's wall time over the ideal ``(in-process time) / workers``, per episode.

Prints medians; the results of every backend are checked to be the same episodes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from dataclasses import asdict

from train.backend import Backend
from train.evaluate import PolicySpec, evaluate


def _noop(x: int) -> int:
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hover-terminal")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--camera", action="store_true", help="camera and tag detection on")
    args = ap.parse_args()
    spec = PolicySpec.parse("reference")
    overrides = {"camera": args.camera}
    cpus = os.cpu_count() or 1

    def run(backend: Backend | None, jobs: int = 1, batch: int | None = None) -> tuple:
        t0 = time.perf_counter()
        res = evaluate(spec, args.scenario, "state", args.episodes, args.seed, overrides,
                       jobs=jobs, backend=backend, batch=batch)
        return time.perf_counter() - t0, json.dumps([asdict(r) for r in res])

    t0 = time.perf_counter()
    ray_backend = Backend("ray", jobs=cpus).__enter__()
    start = time.perf_counter() - t0
    times: dict[str, list[float]] = {k: [] for k in
                                     ("local, 1 process", "local, --jobs 2",
                                      "ray, 1 seed per task", "ray, default batches")}
    reference = None
    for _ in range(args.repeats):
        for name, call in (("local, 1 process", lambda: run(None)),
                           ("local, --jobs 2", lambda: run(None, jobs=2)),
                           ("ray, 1 seed per task", lambda: run(ray_backend, batch=1)),
                           ("ray, default batches", lambda: run(ray_backend))):
            wall, out = call()
            reference = reference or out
            assert out == reference, f"{name}: different episodes"
            times[name].append(wall)
    n = 200
    per_task = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        ray_backend.map(_noop, list(range(n)))
        per_task.append((time.perf_counter() - t0) / n)
    workers = ray_backend.workers
    ray_backend.__exit__(None, None, None)

    print(f"{args.scenario}, {args.episodes} episodes of the reference, camera "
          f"{'on' if args.camera else 'off'}, {cpus} CPUs, medians of {args.repeats}")
    print(f"ray start-up (in-process instance): {start:.1f} s")
    base = statistics.median(times["local, 1 process"])
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"  {name:<22} {m:7.1f} s   speed-up {base / m:4.2f}x")
    ray_t = statistics.median(times["ray, default batches"])
    print(f"ray overhead per task (trivial tasks): {1e3 * statistics.median(per_task):.1f} ms")
    print(f"ray overhead per episode (default batches, over in-process / {workers} workers): "
          f"{(ray_t - base / workers) / args.episodes:.2f} s")


if __name__ == "__main__":
    main()
