"""Hold hover with the Floquet-based periodic LQR, print the hover error, save a video.

    python envs/lqr_hover.py [--insect hawkmoth] [--wingbeats 200] [--noise 0.02]
                             [--video lqr_hawkmoth.mp4]

The controller is mjhover.control.PeriodicLQR: a discrete LQR on the once-per-wingbeat map
of the hover limit cycle (monodromy matrix; input matrices from finite differences of the
period map). The same start is flown open loop first, for comparison.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import imageio
import numpy as np

import mjhover  # noqa: F401  (registers the environments)
from mjhover.control import PeriodicLQR


def fly(env, policy, wingbeats: int, seed: int, frames: list | None = None) -> dict:
    env.reset(seed=seed)
    if policy is not None:
        policy.reset()
    worst_pos = worst_att = 0.0
    flown = 0
    for _ in range(wingbeats):
        action = policy(env) if policy is not None else np.zeros(env.action_space.shape)
        _, _, terminated, _, info = env.step(action)
        flown += 1
        worst_pos = max(worst_pos, info["position_error_body_lengths"])
        worst_att = max(worst_att, info["attitude_error_deg"])
        if frames is not None:
            frames.append(env.render())
        if terminated:
            break
    return {"wingbeats": flown, "terminated": terminated,
            "max_position_error_body_lengths": worst_pos, "max_attitude_error_deg": worst_att}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--insect", default="hawkmoth", choices=["dronefly", "hawkmoth"])
    parser.add_argument("--wingbeats", type=int, default=200)
    parser.add_argument("--noise", type=float, default=0.02, help="reset noise, non-dim.")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--video", default=None, help="MP4 of the closed-loop flight")
    args = parser.parse_args()
    env_id = f"mjhover/{args.insect.capitalize()}Hover-v0"
    env = gym.make(env_id, reset_noise_scale=args.noise, max_episode_steps=None,
                   render_mode="rgb_array" if args.video else None)
    open_loop = fly(env, None, args.wingbeats, args.seed)
    print(f"open loop:   {open_loop}")
    policy = PeriodicLQR(env)
    worst = np.max(np.abs(policy.closed_loop_multipliers))
    print(f"closed-loop multipliers: max |mu| = {worst:.4f}")
    frames = [] if args.video else None
    closed = fly(env, policy, args.wingbeats, args.seed, frames)
    print(f"closed loop: {closed}")
    if args.video:
        fps = round(env.metadata["render_fps"])
        imageio.mimwrite(args.video, frames, fps=min(fps, 60))
        print(f"wrote {args.video}")
    env.close()


if __name__ == "__main__":
    main()
