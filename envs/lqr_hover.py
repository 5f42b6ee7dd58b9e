"""Hold hover with the Floquet-based periodic LQR, print the hover error, save a video.

    python envs/lqr_hover.py [--insect hawkmoth] [--wingbeats 200] [--noise 0.02]
                             [--video lqr_hawkmoth.mp4] [--frames-per-wingbeat 8] [--fps 30]

The controller is mjhover.rl.control.PeriodicLQR: a discrete LQR on the once-per-wingbeat map
of the hover limit cycle (monodromy matrix; input matrices from finite differences of the
period map). The same start is flown open loop first, for comparison.

The video shows the closed-loop flight with ``--frames-per-wingbeat`` frames inside each
wingbeat (one environment step), so the wings flap: mjhover.viz.render.StepFilm replays each
step on a scratch copy of the state and checks that the replay ends bitwise where the
environment did; the environment, its dynamics and the policy's timing are untouched. The
camera follows the insect; the ground grid below shows its motion.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mjhover  # noqa: F401  (registers the environments)
from mjhover.rl.control import PeriodicLQR
from mjhover.rl.registration import env_id
from mjhover.viz.render import StepFilm, describe_slow_motion, video_writer


def fly(env, policy, wingbeats: int, seed: int, film: StepFilm | None = None) -> dict:
    env.reset(seed=seed)
    if policy is not None:
        policy.reset()
    worst_pos = worst_att = 0.0
    flown = 0
    base = env.unwrapped
    for _ in range(wingbeats):
        action = policy(env) if policy is not None else np.zeros(env.action_space.shape)
        if film is not None:
            film.before(base.data)
        _, _, terminated, _, info = env.step(action)
        if film is not None:
            film.after(base.data, base.frame_skip)
        flown += 1
        worst_pos = max(worst_pos, info["position_error_body_lengths"])
        worst_att = max(worst_att, info["attitude_error_deg"])
        if terminated:
            break
    return {"wingbeats": flown, "terminated": terminated,
            "max_position_error_body_lengths": worst_pos, "max_attitude_error_deg": worst_att}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--insect", default="hawkmoth", choices=["dronefly", "hawkmoth"])
    parser.add_argument("--wingbeats", type=int, default=200)
    parser.add_argument("--noise", type=float, default=0.02, help="reset noise, non-dim.")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--video", default=None,
                        help="video of the closed-loop flight (.mp4 or .gif)")
    parser.add_argument("--frames-per-wingbeat", type=int, default=8)
    parser.add_argument("--fps", type=int, default=30, help="video frames per second")
    parser.add_argument("--camera", default="track", choices=["track", "portrait"])
    args = parser.parse_args(argv)
    env = gym.make(env_id(args.insect), reset_noise_scale=args.noise, max_episode_steps=None)
    open_loop = fly(env, None, args.wingbeats, args.seed)
    print(f"open loop:   {open_loop}")
    policy = PeriodicLQR(env)
    worst = np.max(np.abs(policy.closed_loop_multipliers))
    print(f"closed-loop multipliers: max |mu| = {worst:.4f}")
    if args.video:
        base = env.unwrapped
        with (video_writer(args.video, args.fps) as append,
              StepFilm(base.model, base.period, args.frames_per_wingbeat, fps=args.fps,
                       camera=args.camera, wingbeats_per_step=base.wingbeats_per_step,
                       sink=append) as film):
            closed = fly(env, policy, args.wingbeats, args.seed, film)
        print(f"closed loop: {closed}")
        print(f"wrote {args.video} ({film.n_frames} frames at {args.fps} frames/s, "
              f"{describe_slow_motion(film.slow_motion)})")
    else:
        closed = fly(env, policy, args.wingbeats, args.seed)
        print(f"closed loop: {closed}")
    env.close()


if __name__ == "__main__":
    main()
