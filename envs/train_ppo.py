"""Train a hover policy with stable-baselines3 (SAC by default, or PPO) on CPU torch.

    python envs/train_ppo.py --insect hawkmoth [--body free] [--algo sac|ppo] [--minutes 45]
                             [--timesteps N] [--out envs/policies/hawkmoth] [--seed 0]

Needs the optional extra: ``pip install -e ".[rl]"`` (see the README for the torch build).
Each environment step is one wingbeat; ``--envs`` sub-environments (default 8) fly together in
one threaded rollout per wingbeat (:mod:`mjhover.rl.vector_env`), reset at
``reset_noise_scale=0.02`` and truncated at ``--episode-wingbeats`` (200). Observations (and,
in training, rewards) are normalised by SB3's ``VecNormalize``.

SAC is the default because it learns here and PPO did not: on the 6-DoF hawkmoth, PPO's
episodes stayed at 12 wingbeats (the open-loop survival) through 27k steps, while SAC's
reached the full 200 within 10k (README, learning to hover). The script keeps its name,
which the README's commands and older notes use.

Every ``--eval-every`` steps the deterministic policy flies the same 8 validation starts
(seeds 500 to 507; training draws its starts from the streams of seeds ``--seed`` to
``--seed`` + ``--envs`` - 1, 0 to 7 by default; ``envs/evaluate.py`` from 1000 up), and the
best so far is kept. Training stops after ``--timesteps`` steps or ``--minutes`` of wall time,
whichever comes first, and writes into ``--out`` (checked before training starts, each file
written atomically):

- ``policy.zip``: the SB3 model, the best on validation;
- ``vecnormalize.pkl``: the observation normalisation it expects;
- ``settings.json``: the environment's arguments, the algorithm and its settings, the steps,
  the wall time, the validation, the versions: what ``envs/evaluate.py`` needs;
- ``curve.csv`` (rewritten as training goes) and ``curve.png``: the learning curve, the mean
  episode length in wingbeats and the share of episodes lasting the full 200, every 2048
  steps.
"""

from __future__ import annotations

import copy
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

# torch (with triton, in its CUDA build) is imported before any GL library may load
try:
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
except ImportError:
    raise SystemExit("train_ppo.py needs stable-baselines3: pip install -e \".[rl]\"") from None

import gymnasium as gym
import numpy as np
from sb3_vec import Sb3VecEnv
from tqdm import tqdm

import mjhover
from mjhover.cli import FlagParser, in_flags
from mjhover.core.cpus import threads
from mjhover.core.errors import OutputPathError, ParameterError
from mjhover.core.io import atomic_path, check_output_folder, write_csv_atomic, write_json_atomic
from mjhover.rl.registration import env_id

#: the environment the recipes train on (the env's defaults except the episode and the start)
TRAIN_ENV = {"reset_noise_scale": 0.02}
VALIDATION_EPISODES = 8
VALIDATION_SEED = 500
#: each algorithm's settings (SB3 names); the networks are small: the LQR shows that a
#: linear map can hold hover
ALGORITHMS = {
    "ppo": (PPO, {"n_steps": 256, "batch_size": 256, "n_epochs": 10, "learning_rate": 3e-4,
                  "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
                  "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.5}}),
    "sac": (SAC, {"learning_rate": 3e-4, "buffer_size": 300_000, "learning_starts": 2000,
                  "batch_size": 256, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
                  "gradient_steps": -1, "policy_kwargs": {"net_arch": [128, 128]}}),
}


class Curve(BaseCallback):
    """Every ``every`` timesteps: timesteps, wall time, and the episodes that ended since."""

    def __init__(self, full_length: int, total: int, minutes: float, path: Path,
                 every: int = 2048):
        super().__init__()
        self.full_length, self.total, self.deadline = full_length, total, minutes * 60
        self.path = path   # curve.csv, rewritten at every row: a long run can be watched
        self.every = every
        self.rows: list[dict[str, float]] = []
        self._lengths: list[int] = []
        self._start = time.perf_counter()
        self._bar = tqdm(total=total, unit="step", desc="train", disable=None)

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                self._lengths.append(int(info["episode"]["l"]))
        self._bar.update(self.training_env.num_envs)
        if self.num_timesteps >= self.every * (len(self.rows) + 1):
            self._row()
        return time.perf_counter() - self._start < self.deadline

    def _row(self) -> None:
        lengths = np.array(self._lengths, dtype=float)
        ended = len(lengths) > 0   # no episode ended in this stretch: nan, not a warning
        self.rows.append({"timesteps": self.num_timesteps,
                          "wall_s": time.perf_counter() - self._start,
                          "episodes": len(lengths),
                          "mean_wingbeats": float(lengths.mean()) if ended else np.nan,
                          "full_length_share": (float(np.mean(lengths >= self.full_length))
                                                if ended else np.nan)})
        self._bar.set_postfix(wingbeats=f"{self.rows[-1]['mean_wingbeats']:.0f}",
                              full=f"{self.rows[-1]['full_length_share']:.2f}")
        self._lengths = []
        columns = {key: np.array([row[key] for row in self.rows]) for key in self.rows[0]}
        write_csv_atomic(self.path, columns)

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["timesteps"] < self.num_timesteps:
            self._row()   # the last stretch, shorter than ``every``
        self._bar.close()


class SaveBest(BaseCallback):
    """On a new best validation score: the policy and its observation normalisation, saved
    together (atomically), and the timestep noted."""

    def __init__(self, out: Path):
        super().__init__()
        self.out, self.best_timesteps, self.best_score = out, None, None

    def _on_step(self) -> bool:
        save(self.model, self.out)
        self.best_timesteps = int(self.num_timesteps)
        self.best_score = float(self.parent.best_mean_reward)
        return True


def save(model: Any, out: Path) -> None:
    """The policy and its observation normalisation, each written atomically."""
    with atomic_path(out / "policy.zip") as tmp:
        model.save(tmp)
    with atomic_path(out / "vecnormalize.pkl") as tmp:
        model.get_vec_normalize_env().save(tmp)


def make_venv(ident: str, n: int, episode: int, training: bool,
              reset_seed: int | None = None) -> VecNormalize:
    """The SB3 stack on mjhover's vector env: normalisation over episode statistics over the
    adapter (``reset_seed``: every reset starts from the same seeds, for validation)."""
    vector = gym.make_vec(ident, num_envs=n, vectorization_mode="vector_entry_point",
                          max_episode_steps=episode,
                          autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **TRAIN_ENV)
    return VecNormalize(VecMonitor(Sb3VecEnv(vector, reset_seed=reset_seed)),
                        training=training, norm_obs=True, norm_reward=training)


def curve_png(rows: list[dict[str, float]], title: str, path: Path,
              saved_at: int | None = None) -> None:
    """The learning curve's two panels, and a dotted line where the kept policy was saved."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["timesteps"] for r in rows])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    top.plot(steps, [r["mean_wingbeats"] for r in rows])
    top.set_ylabel("episode length (wingbeats)")
    bottom.plot(steps, [r["full_length_share"] for r in rows])
    bottom.set_ylabel("share of full episodes")
    bottom.set_xlabel("training steps (wingbeats)")
    bottom.set_ylim(-0.02, 1.02)
    if saved_at is not None:
        for axis in (top, bottom):
            axis.axvline(saved_at, color="gray", ls=":", lw=1)
        top.annotate("kept (best on validation)", (saved_at, 0.05), color="gray",
                     xycoords=("data", "axes fraction"), ha="right", fontsize=8)
    top.set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = FlagParser(description=__doc__.splitlines()[0])
    parser.add_argument("--insect", default="hawkmoth")
    parser.add_argument("--algo", default="sac", choices=sorted(ALGORITHMS))
    parser.add_argument("--body", default="free", choices=["free", "planar"])
    parser.add_argument("--timesteps", type=int, default=2_000_000)
    parser.add_argument("--minutes", type=float, default=45.0, help="wall-time limit")
    parser.add_argument("--envs", type=int, default=8, help="sub-environments")
    parser.add_argument("--episode-wingbeats", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=10_000,
                        help="timesteps between validations (the best policy is kept)")
    parser.add_argument("--out", default=None, help="folder (default envs/policies/INSECT)")
    args = parser.parse_args(argv)
    try:
        ident = env_id(args.insect, args.body)
        for name in ("timesteps", "envs", "episode_wingbeats", "eval_every"):
            if getattr(args, name) < 1:
                raise ParameterError(f"--{name.replace('_', '-')}: must be >= 1, "
                                     f"got {getattr(args, name)}")
        if not args.minutes > 0:
            raise ParameterError(f"--minutes: must be > 0, got {args.minutes}")
        out = check_output_folder("--out", args.out or Path(__file__).parent / "policies"
                                  / args.insect)
    except (ParameterError, OutputPathError) as exc:   # SpecError is a ParameterError
        print(f"train_ppo.py: error: {in_flags(exc, parser.flags)}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)   # the cores fly the insects; the network is small
    venv = make_venv(ident, args.envs, args.episode_wingbeats, training=True)
    venv.seed(args.seed)
    # model selection on validation starts (seeds 500 + k), apart from training (0 to 7)
    # and from evaluate.py's held-out starts (1000 + k)
    validation = make_venv(ident, VALIDATION_EPISODES, args.episode_wingbeats, training=False,
                           reset_seed=VALIDATION_SEED)
    best = SaveBest(out)
    algorithm, settings = ALGORITHMS[args.algo]
    model = algorithm("MlpPolicy", venv, seed=args.seed, device="cpu", verbose=0,
                      **copy.deepcopy(settings))   # SB3 writes into policy_kwargs
    curve = Curve(args.episode_wingbeats, args.timesteps, args.minutes, out / "curve.csv")
    evaluation = EvalCallback(validation, n_eval_episodes=VALIDATION_EPISODES,
                              eval_freq=max(1, args.eval_every // args.envs),
                              deterministic=True, callback_on_new_best=best, verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=CallbackList([curve, evaluation]))
    wall_s = time.perf_counter() - start
    if best.best_timesteps is None:   # too short a run for a validation: the last policy
        save(model, out)
    record = {"env_id": ident, "insect": args.insect, "body": args.body,
                "env_kwargs": TRAIN_ENV, "episode_wingbeats": args.episode_wingbeats,
                "num_envs": args.envs, "seed": args.seed, "algorithm": args.algo,
                "algorithm_settings": settings,
                "timesteps": int(model.num_timesteps), "wall_s": round(wall_s, 1),
                "saved_policy": {"timesteps": best.best_timesteps or int(model.num_timesteps),
                                 "validation_mean_reward": best.best_score,
                                 "validation": f"{VALIDATION_EPISODES} starts, seeds "
                                               f"{VALIDATION_SEED} and up"},
                "limits": {"timesteps": args.timesteps, "minutes": args.minutes},
                "versions": {"python": platform.python_version(), "torch": torch.__version__,
                             "stable_baselines3": stable_baselines3.__version__,
                             "gymnasium": gym.__version__, "mjhover": mjhover.__version__},
                "machine": {"platform": platform.platform(), "cores": threads()}}
    write_json_atomic(out / "settings.json", record)
    curve_png(curve.rows, f"{args.algo.upper()}, {ident}", out / "curve.png",
              record["saved_policy"]["timesteps"])
    venv.close()
    validation.close()
    print(json.dumps({"out": str(out), "timesteps": record["timesteps"],
                      "wall_s": record["wall_s"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
