"""Fly a random policy in an mjhover environment and report what happened.

    python envs/random_policy.py [--env mjhover/HawkmothHover-v0] [--steps 200] [--seed 0]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mjhover  # noqa: F401  (registers the environments)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="mjhover/HawkmothHover-v0")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = gym.make(args.env)
    env.action_space.seed(args.seed)
    obs, info = env.reset(seed=args.seed)
    episode_return, episodes, length = 0.0, 0, 0
    for _ in range(args.steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        episode_return += reward
        length += 1
        if terminated or truncated:
            episodes += 1
            print(f"episode {episodes}: {length} wingbeats, return {episode_return:.2f}, "
                  f"final position error {info['position_error_body_lengths']:.2f} body lengths")
            obs, info = env.reset()
            episode_return, length = 0.0, 0
    print(f"{args.env}: {args.steps} random steps, {episodes} episodes ended; "
          f"last observation {np.round(obs, 3)}")
    env.close()


if __name__ == "__main__":
    main()
