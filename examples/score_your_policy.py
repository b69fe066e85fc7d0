"""Score a policy of your own with the project's harness, beside the reference, on the same
seeded episodes: success with its 95 % interval, landing error, touchdown speed, outcomes.

    python examples/score_your_policy.py [--scenario hover-terminal] [--episodes 10]

A policy is anything with Stable-Baselines3's ``predict(obs) -> (action, state)`` (and,
optionally, ``reset()`` at each episode's start). This one is the reference with its thrust
command scaled down by 2 %: a "what if the thrust model were off" experiment.
"""

from __future__ import annotations

import argparse
import time

import aerial_recovery_env  # noqa: F401  (registers AerialRecovery-v0)
from baselines.reference import ReferencePolicy
from train.evaluate import PolicySpec, evaluate, make_env, run_episode, summarise
from train.report import format_comparison


class WeakThrust:
    """The reference, its collective thrust command 2 % low."""

    def __init__(self, env) -> None:
        self.inner = ReferencePolicy.from_env(env)

    def reset(self) -> None:
        self.inner.reset()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action, state = self.inner.predict(obs, state, episode_start, deterministic)
        action = action.copy()
        action[0] = (action[0] + 1.0) * 0.98 - 1.0  # -1 is zero thrust: scale above it
        return action, state


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hover-terminal")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2000)
    args = ap.parse_args()
    overrides = {"camera": False}

    summaries = []
    t0 = time.perf_counter()  # the reference, through the harness
    ref = PolicySpec.parse("reference")
    results = evaluate(ref, args.scenario, "state", args.episodes, args.seed, overrides)
    summaries.append(summarise(results, ref, args.scenario, "state", args.seed,
                               time.perf_counter() - t0, overrides))
    t0 = time.perf_counter()  # your policy: the same episodes, one by one
    env = make_env(args.scenario, "state", overrides)
    mine = WeakThrust(env)
    results = [run_episode(env, mine, args.seed + k) for k in range(args.episodes)]
    env.close()
    summaries.append(summarise(results, PolicySpec("weak-thrust"), args.scenario, "state",
                               args.seed, time.perf_counter() - t0, overrides))
    print(format_comparison(summaries))


if __name__ == "__main__":
    main()
