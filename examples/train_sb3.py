"""Stable-Baselines3 straight on the environment: PPO on ``state`` observations of
``hover-terminal``, with SB3's own vector environment and evaluation.

    python examples/train_sb3.py [--timesteps 200000] [--envs 2] [--out runs/example-ppo]
                                 [--batched]

This is the bare loop a user writes first; ``aerial-recovery train`` adds the project's
adapter, normalisation, curriculum, checkpoints and resume (README, "Learned agents").
``--batched``: the environments through the vector entry point instead of SB3's
``DummyVecEnv``, stepped by its batched step (README, "Speed"), with SB3's view of it
(``agents.vec_env.SB3VectorEnv``): the same episodes at several times the environment
steps per second, though PPO's own work then takes most of the time (16,384 steps with 16
environments on one core: 16.4 s against 18.1 s with ``DummyVecEnv``).
A few minutes of training does not land yet; the shipped agents took 30-60 minutes.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import aerial_recovery_env  # noqa: F401  (registers AerialRecovery-v0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=200_000)
    ap.add_argument("--envs", type=int, default=2)
    ap.add_argument("--eval-episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/example-ppo")
    ap.add_argument("--batched", action="store_true",
                    help="the vector entry point's batched step instead of SB3's DummyVecEnv")
    args = ap.parse_args()

    kwargs = {"scenario": "hover-terminal", "camera": False}
    if args.batched:
        from agents.vec_env import SB3VectorEnv

        venv = SB3VectorEnv(gym.make_vec("AerialRecovery-v0", num_envs=args.envs,
                                         vectorization_mode="vector_entry_point",
                                         autoreset_mode="SameStep", **kwargs))
        venv.seed(args.seed)
    else:
        venv = make_vec_env("AerialRecovery-v0", n_envs=args.envs, seed=args.seed,
                            env_kwargs=kwargs)
    model = PPO("MlpPolicy", venv, n_steps=max(64, min(1024, args.timesteps // args.envs)),
                batch_size=64, seed=args.seed, verbose=0, device="cpu")
    model.learn(total_timesteps=args.timesteps)
    model.save(f"{args.out}/model")
    eval_env = gym.make("AerialRecovery-v0", **kwargs)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes)
    print(f"trained {args.timesteps} steps; mean return {mean:.1f} +- {std:.1f} over "
          f"{args.eval_episodes} episodes; saved {args.out}/model.zip")


if __name__ == "__main__":
    main()
