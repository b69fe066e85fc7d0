"""Open ``render_mode="human"`` (PyBullet's GUI), fly the reference for 1.5 s of
``hover-terminal`` and save a screenshot of the display (run under Xvfb by
``tests/test_viewer.py``): ``python tests/viewer_shot.py OUT.png``."""

from __future__ import annotations

import os
import sys
import time

import gymnasium as gym
from PIL import ImageGrab

import aerial_recovery_env  # noqa: F401
from baselines.reference import ReferencePolicy


def main(out: str) -> None:
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", render_mode="human")
    policy = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=1)
    t0 = time.perf_counter()
    for _ in range(150):
        obs, *_ = env.step(policy.predict(obs)[0])
    wall = time.perf_counter() - t0
    time.sleep(0.5)  # the GUI draws in its own thread
    ImageGrab.grab(xdisplay=os.environ["DISPLAY"]).crop((0, 0, 960, 720)).save(out)
    env.close()
    print(f"wall {wall:.2f} s for {env.unwrapped.t:.2f} s simulated")


if __name__ == "__main__":
    main(sys.argv[1])
