"""A scenario of your own: a named one with settings replaced (every setting is checked
against its unit and range), flown by the reference pipeline.

    python examples/custom_scenario.py [--speed 8] [--radius 60] [--wind 2] [--seed 0]

The same settings work as keyword arguments of ``gymnasium.make`` and as ``--set KEY=VALUE``
on the command line; ``aerial-recovery scenarios --settings`` lists them all.
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import aerial_recovery_env  # noqa: F401  (registers AerialRecovery-v0)
from aerial_recovery_env import make_scenario
from baselines.reference import ReferencePolicy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=8.0, help="the mother's speed, m/s")
    ap.add_argument("--radius", type=float, default=60.0, help="her circle's radius, m")
    ap.add_argument("--wind", type=float, default=2.0, help="steady wind, m/s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=30.0)
    args = ap.parse_args()

    scenario = make_scenario("circling-terminal", mother_speed=args.speed,
                             mother_radius=args.radius, wind_speed=args.wind,
                             turbulence="light", time_limit=args.time_limit, camera=False)
    env = gym.make("AerialRecovery-v0", scenario=scenario)
    policy = ReferencePolicy.from_env(env)
    obs, info = env.reset(seed=args.seed)
    while True:
        action, _ = policy.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    print(f"{scenario.mother_speed:g} m/s circle of {scenario.mother_radius:g} m, wind "
          f"{scenario.wind_speed:g} m/s: {info['outcome']} after {info['time_s']:.1f} s, "
          f"landing error {info['landing_error_m']:.3f} m")
    env.close()


if __name__ == "__main__":
    main()
