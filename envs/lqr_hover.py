"""Hold hover with the Floquet-based periodic LQR, print the hover error, save a video.

    python envs/lqr_hover.py [--insect hawkmoth] [--wingbeats 200] [--noise 0.02]
                             [--video lqr_hawkmoth.mp4] [--frames-per-wingbeat 8] [--fps 30]

The controller is mjhover.rl.control.PeriodicLQR: a discrete LQR on the once-per-wingbeat map
of the hover limit cycle (monodromy matrix; input matrices from finite differences of the
period map). The same perturbed start (the same reset seed) is flown open loop, for
comparison.

The video shows both flights side by side, from the same start: open loop on the left,
closed loop on the right, each panel labelled, with ``--frames-per-wingbeat`` frames inside
each wingbeat (one environment step), so the wings flap: mjhover.viz.render.StepFilm replays
each step on a scratch copy of the state and checks that the replay ends bitwise where the
environment did; the environments, their dynamics and the policy's timing are untouched.
When the open-loop flight leaves hover (the environment terminates it) its panel holds its
last frame, saying at which wingbeat. Each camera follows its insect; the ground grid below
shows its motion (and is lowered with an insect that falls, never passed through).
"""

from __future__ import annotations

import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import mjhover  # noqa: F401  (registers the environments)
from mjhover.cli import FPS, MAX_WINGBEATS, PER_WINGBEAT, FlagParser, bounded, in_flags
from mjhover.core.errors import OutputPathError, ParameterError
from mjhover.core.io import check_output_file
from mjhover.rl.control import PeriodicLQR
from mjhover.rl.registration import env_id
from mjhover.spec import InsectSpec, load_spec
from mjhover.viz.render import MAX_FRAMES, StepFilm, describe_slow_motion, video_writer


def fly(env: gym.Env, policy: PeriodicLQR | None, wingbeats: int, seed: int,
        film: StepFilm | None = None) -> dict:
    env.reset(seed=seed)
    if policy is not None:
        policy.reset()
    flight = Flight(env, policy, film)
    for _ in range(wingbeats):
        if not flight.step():
            break
    return flight.summary()


class Flight:
    """One flight of the environment (already reset) under ``policy`` (None: open loop, the
    hover kinematics unchanged), a wingbeat a :meth:`step`, filmed where ``film`` is given."""

    def __init__(self, env: gym.Env, policy: PeriodicLQR | None,
                 film: StepFilm | None = None) -> None:
        self.env, self.policy, self.film = env, policy, film
        self.flown, self.terminated = 0, False
        self.worst_pos = self.worst_att = 0.0

    def step(self) -> bool:
        """Fly one wingbeat; whether the flight goes on (False once terminated)."""
        env, base = self.env, self.env.unwrapped
        action = (self.policy(env) if self.policy is not None
                  else np.zeros(env.action_space.shape))
        if self.film is not None:
            self.film.before(base.data)
        _, _, self.terminated, _, info = env.step(action)
        if self.film is not None:
            self.film.after(base.data, base.frame_skip)
        self.flown += 1
        self.worst_pos = max(self.worst_pos, info["position_error_body_lengths"])
        self.worst_att = max(self.worst_att, info["attitude_error_deg"])
        return not self.terminated

    def summary(self) -> dict:
        return {"wingbeats": self.flown, "terminated": self.terminated,
                "max_position_error_body_lengths": self.worst_pos,
                "max_attitude_error_deg": self.worst_att}


def side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Two panels in one frame, a dark seam between them."""
    frame = np.concatenate([left, right], axis=1)
    seam = left.shape[1]
    frame[:, seam - 2: seam + 2] = 20
    return frame


def film_both(envs: dict[str, gym.Env], policy: PeriodicLQR | None, wingbeats: int, seed: int,
              args: Any, spec: InsectSpec) -> tuple[dict, dict, int, float]:
    """Fly open and closed loop in lockstep from the same start and write them side by side
    (``args.video``); the two summaries, the frames written and the slow-motion factor."""
    base = envs["closed"].unwrapped
    frames: dict[str, list[np.ndarray]] = {"open": [], "closed": []}
    titles = {"open": ("open loop", "hover kinematics"), "closed": ("closed loop", "periodic LQR")}
    n_written = 0
    with video_writer(args.video, args.fps) as append, ExitStack() as stack:
        films = {key: stack.enter_context(StepFilm(
            base.model if key == "closed" else envs[key].unwrapped.model, base.period,
            args.frames_per_wingbeat, fps=args.fps, camera=args.camera,
            wingbeats_per_step=base.wingbeats_per_step, sink=frames[key].append,
            insect=spec, title=titles[key],
            simulator=base.sim if key == "closed" else envs[key].unwrapped.sim)) for key in envs}
        flights = {}
        for key, env in envs.items():
            env.reset(seed=seed)
            flights[key] = Flight(env, policy if key == "closed" else None, films[key])
        if policy is not None:
            policy.reset()
        held = None                         # the open loop's last frame, once it has ended
        for _ in range(wingbeats):
            if not flights["closed"].step():
                break
            if held is None and not flights["open"].step():
                films["open"].title = ("open loop", f"left hover in wingbeat "
                                                    f"{flights['open'].flown}")
                held = films["open"].frame(envs["open"].unwrapped.data)
            opened = frames["open"] if held is None or frames["open"] else []
            for k, right in enumerate(frames["closed"]):
                left = opened[k] if k < len(opened) else held
                append(side_by_side(left, right))
                n_written += 1
            frames["open"].clear()
            frames["closed"].clear()
        factor = films["closed"].slow_motion
    return flights["open"].summary(), flights["closed"].summary(), n_written, factor


WINGBEATS = bounded(int, 1, MAX_WINGBEATS)
NOISE = bounded(float, 0, 1)          # reset noise, Sun's units: 1 is a full U, or a radian
SEED = bounded(int, 0, 2**63 - 1)


def main(argv: list[str] | None = None) -> int:
    parser = FlagParser(description=__doc__.splitlines()[0])
    parser.error = lambda message: parser.exit(2, f"lqr_hover.py: error: {message}\n")
    parser.add_argument("--insect", default="hawkmoth", choices=["dronefly", "hawkmoth"])
    parser.add_argument("--wingbeats", type=WINGBEATS, default=200,
                        help=f"wingbeats to fly, {WINGBEATS.allowed}")
    parser.add_argument("--noise", type=NOISE, default=0.02,
                        help=f"reset noise, non-dim., {NOISE.allowed}")
    parser.add_argument("--seed", type=SEED, default=1, help=f"{SEED.allowed}")
    parser.add_argument("--video", default=None,
                        help="video of the open- and closed-loop flights side by side "
                             "(.mp4 or .gif)")
    parser.add_argument("--frames-per-wingbeat", type=PER_WINGBEAT, default=8,
                        help=f"{PER_WINGBEAT.allowed}")
    parser.add_argument("--fps", type=FPS, default=30,
                        help=f"video frames per second, {FPS.allowed}")
    parser.add_argument("--camera", default="track", choices=["track", "portrait"])
    args = parser.parse_args(argv)
    try:
        if args.video is not None:   # before any flight: the name, then the frame count
            check_output_file("video", args.video, tuple(MAX_FRAMES))
            per_step = load_spec(args.insect).simulation.steps_per_wingbeat
            frames = args.wingbeats * min(args.frames_per_wingbeat, per_step)
            most = MAX_FRAMES[Path(args.video).suffix]
            if frames > most:
                raise ParameterError(f"--wingbeats: {args.wingbeats} wingbeats at "
                                     f"{args.frames_per_wingbeat} frames per wingbeat make "
                                     f"{frames} frames; allowed at most {most} in a "
                                     f"{Path(args.video).suffix}")
        return run(args)
    except (ParameterError, OutputPathError) as exc:
        parser.error(in_flags(exc, parser.flags))   # one line, exit 2
        return 2


def run(args: Any) -> int:
    """Fly (and film) open and closed loop as the checked ``args`` say."""

    def make() -> gym.Env:
        return gym.make(env_id(args.insect), reset_noise_scale=args.noise,
                        max_episode_steps=None)

    env = make()
    if args.video:
        other = make()
        policy = PeriodicLQR(env)
        worst = np.max(np.abs(policy.closed_loop_multipliers))
        open_loop, closed, n_frames, factor = film_both(
            {"open": other, "closed": env}, policy, args.wingbeats, args.seed, args,
            load_spec(args.insect))
        print(f"open loop:   {open_loop}")
        print(f"closed-loop multipliers: max |mu| = {worst:.4f}")
        print(f"closed loop: {closed}")
        print(f"wrote {args.video} ({n_frames} frames at {args.fps} frames/s, open loop left, "
              f"closed loop right, {describe_slow_motion(factor)})")
        other.close()
    else:
        open_loop = fly(env, None, args.wingbeats, args.seed)
        print(f"open loop:   {open_loop}")
        policy = PeriodicLQR(env)
        worst = np.max(np.abs(policy.closed_loop_multipliers))
        print(f"closed-loop multipliers: max |mu| = {worst:.4f}")
        closed = fly(env, policy, args.wingbeats, args.seed)
        print(f"closed loop: {closed}")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
