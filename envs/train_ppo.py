"""Train PPO (stable-baselines3) to hover; needs the optional extra: pip install -e ".[rl]".

    python envs/train_ppo.py [--env mjhover/HawkmothHoverPlanar-v0] [--timesteps 100000]
                             [--save ppo_hover.zip]

Each environment step is one wingbeat. The planar ids learn fastest; the 6-DoF ids add roll
and yaw. Note that on a machine without a GPU, `pip install torch==2.13.0` before the extra
keeps pip from fetching a multi-GB CUDA build.
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import mjhover  # noqa: F401  (registers the environments)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="mjhover/HawkmothHoverPlanar-v0")
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--n-steps", type=int, default=512)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", default=None)
    args = parser.parse_args(argv)
    try:
        from stable_baselines3 import PPO
    except ImportError:
        raise SystemExit("train_ppo.py needs stable-baselines3: pip install -e \".[rl]\"") from None
    env = gym.make(args.env)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=min(64, args.n_steps),
                seed=args.seed, verbose=1)
    model.learn(total_timesteps=args.timesteps)
    if args.save:
        model.save(args.save)
        print(f"saved {args.save}")
    env.close()


if __name__ == "__main__":
    main()
