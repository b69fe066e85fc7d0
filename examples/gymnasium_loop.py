"""The plain Gymnasium loop: make the environment, reset with a seed, step until the episode
ends, read the outcome.

    python examples/gymnasium_loop.py [--scenario hover-terminal] [--seed 0] [--steps N]

``camera=False`` gives the fast ``state`` environment (the default runs the 30 Hz camera
and the AprilTag detector, about four times dearer); the action here is the hover thrust
with zero body rates, which drifts and does not land: put your policy in its place.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import aerial_recovery_env  # noqa: F401  (registers AerialRecovery-v0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hover-terminal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None, help="stop early after N steps")
    args = ap.parse_args()

    env = gym.make("AerialRecovery-v0", scenario=args.scenario, camera=False)
    obs, info = env.reset(seed=args.seed)
    layout = env.unwrapped.layout  # names the fields of the observation vector
    print("observation fields:", ", ".join(layout.slices))
    hover = env.unwrapped.hover_action  # collective thrust that holds the child up
    total, k = 0.0, 0
    while True:
        action = hover.copy()  # [thrust, roll rate, pitch rate, yaw rate] in [-1, 1]
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        k += 1
        if terminated or truncated or (args.steps and k >= args.steps):
            break
    fields = layout.decode(obs)
    print(f"{k} steps, {info['time_s']:.2f} s, return {total:.1f}, outcome "
          f"{info.get('outcome', 'still flying')}; last navigation position "
          f"{np.round(fields['position'], 2).tolist()} m")
    env.close()


if __name__ == "__main__":
    main()
