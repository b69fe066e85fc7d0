"""Where a touchdown's relative speed comes from: one episode of the reference, taken apart.

    python examples/touchdown_anatomy.py [--scenario circling-gusty] [--seed 3007] [--last 3]

Flies the reference pipeline on one seeded episode. It splits the child's horizontal
velocity relative to the platform (what the touchdown is judged on) into three parts. Each
is measured against ground truth, which only a diagnostic may read:

* **navigation**: the child's true velocity less its own navigation velocity;
* **tracking**: the navigation velocity less the reference velocity the tracking controller
  was given (the controller's own error);
* **reference**: that reference velocity less the platform's true velocity (the estimate of
  her motion, and the plan made on it).

The three add up to the relative velocity. The script prints each part's RMS over the
landing below the blind height, then a table of the last ``--last`` seconds. This is how
issue 15's windy slide was found to be the tracking loop's, not the estimate's
(``docs/results.md``, "Where the windy slide comes from").
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import aerial_recovery_env  # noqa: F401  (registers AerialRecovery-v0)
from baselines.reference import ReferencePolicy

PARTS = ("relative", "navigation", "tracking", "reference")


def fly(scenario: str, seed: int) -> tuple[list[tuple], dict, float]:
    """One episode: per step (time, phase, the CoG's height over its resting height on the
    platform, the four horizontal velocities of :data:`PARTS`), the last info and the blind
    height (m)."""
    env = gym.make("AerialRecovery-v0", scenario=scenario)
    u = env.unwrapped
    policy = ReferencePolicy.from_env(env)
    cfg = policy.config
    obs, _ = env.reset(seed=seed)
    policy.reset()
    rows, info, start = [], {}, True
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        pipe = policy.pipeline(0)
        ref_v = None if pipe.log is None else pipe.log.reference.velocity[:2].copy()
        obs, _, terminated, truncated, info = env.step(action)
        if ref_v is not None:
            truth = u.truth()
            plat_v = truth.mother.platform_velocity[:2]
            nav_v = u.sensors["navigation"].solution.velocity[:2]
            true_v = truth.velocity[:2]
            # over the platform's resting height, as the pipeline's blind height is
            height = float(truth.position[2] - truth.mother.platform_position[2]
                           - cfg.rest_height)
            rows.append((truth.time, pipe.mission.phase, height, true_v - plat_v,
                         true_v - nav_v, nav_v - ref_v, ref_v - plat_v))
        if terminated or truncated:
            break
    env.close()
    return rows, info, cfg.blind_height


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="circling-gusty")
    ap.add_argument("--seed", type=int, default=3007)
    ap.add_argument("--last", type=float, default=3.0, help="seconds of the table")
    args = ap.parse_args()
    rows, info, blind = fly(args.scenario, args.seed)
    print(f"{args.scenario} seed {args.seed}: {info.get('outcome', 'timeout')}, touchdown "
          f"speed {info.get('touchdown_speed_mps', float('nan')):.2f} m/s")
    low = [r for r in rows if r[1] == "land" and r[2] < blind]
    if low:
        print(f"landing below the blind height ({len(low)} steps), horizontal RMS (x, y) m/s:")
        for k, name in enumerate(PARTS):
            rms = np.sqrt(np.mean([r[3 + k] ** 2 for r in low], axis=0))
            print(f"  {name:10s} {rms[0]:5.2f} {rms[1]:5.2f}")
    else:
        print("the landing never went below the blind height")
    end = rows[-1][0] if rows else 0.0
    print(f"{'t s':>6s} {'phase':6s} {'h m':>5s} " + " ".join(f"{p:>10s}" for p in PARTS))
    for r in rows:
        if r[0] > end - args.last and round(r[0] * 100) % 20 == 0:
            speeds = " ".join(f"{float(np.hypot(*v)):10.2f}" for v in r[3:])
            print(f"{r[0]:6.2f} {r[1]:6s} {r[2]:5.2f} {speeds}")


if __name__ == "__main__":
    main()
