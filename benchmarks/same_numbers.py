"""Does a change keep every number? Capture the outputs of a checkout, compare two captures.

    python benchmarks/same_numbers.py capture DIR     # with the venv of the tree to capture
    python benchmarks/same_numbers.py compare DIR_A DIR_B

A capture holds ``mjhover stability X --json`` and ``mjhover trim X --json`` of every
built-in insect, and trajectories through public entry points only: the four Gymnasium ids
(seeds 0 to 2, 15 sampled actions: observations, rewards, final qpos), the same ids as
native vector envs (``gymnasium.make_vec``, 3 sub-envs, seed 0) and two dm_control
environments (seeds 0 to 2: observations, rewards, the physics state at every step).
``compare`` prints, per JSON file, the count of numbers and the largest relative difference
(and the keys that only the second capture has, which a change may add), and which
trajectory arrays are not bitwise equal.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

INSECTS = ("dronefly", "hawkmoth", "bumblebee", "fruitfly")
GYM_IDS = ("mjhover/HawkmothHover-v0", "mjhover/DroneflyHoverPlanar-v0",
           "mjhover/HawkmothHoverPlanar-v0", "mjhover/DroneflyHover-v0")
STEPS = 15


def capture(out: Path) -> None:
    import importlib

    import gymnasium as gym


    try:   # the dm_control module's path since the package has subpackages, and before
        dmc = importlib.import_module("mjhover.rl.dmc")
    except ImportError:
        dmc = importlib.import_module("mjhover.dmc")

    out.mkdir(parents=True, exist_ok=True)
    exe = Path(sys.executable).with_name("mjhover")
    for insect in INSECTS:
        for command in ("stability", "trim"):
            run = subprocess.run([str(exe), command, insect, "--json"], capture_output=True,
                                 text=True, check=True)
            (out / f"{command}_{insect}.json").write_text(run.stdout)
    arrays: dict[str, np.ndarray] = {}
    for env_id in GYM_IDS:
        env = gym.make(env_id)
        for seed in range(3):
            obs, _ = env.reset(seed=seed)
            env.action_space.seed(seed)
            rows, rewards = [obs], []
            for _ in range(STEPS):
                obs, reward, terminated, *_ = env.step(env.action_space.sample())
                rows.append(obs)
                rewards.append(reward)
                if terminated:
                    break
            arrays[f"gym {env_id} {seed} obs"] = np.array(rows)
            arrays[f"gym {env_id} {seed} rew"] = np.array(rewards)
            arrays[f"gym {env_id} {seed} qpos"] = env.unwrapped.data.qpos.copy()
        env.close()
        envs = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
        obs, _ = envs.reset(seed=0)
        envs.action_space.seed(0)
        rows, rewards, ends = [obs], [], []
        for _ in range(STEPS):
            obs, reward, terminated, truncated, _ = envs.step(envs.action_space.sample())
            rows.append(obs)
            rewards.append(reward)
            ends.append(np.concatenate([terminated, truncated]))
        arrays[f"vec {env_id} obs"] = np.array(rows)
        arrays[f"vec {env_id} rew"] = np.array(rewards)
        arrays[f"vec {env_id} ends"] = np.array(ends)
        envs.close()
    for insect, body in (("hawkmoth", "free"), ("dronefly", "planar")):
        for seed in range(3):
            env = dmc.load(insect, "hover", body=body, task_kwargs={"random": seed})
            step = env.reset()
            rng = np.random.default_rng(seed)
            spec = env.action_spec()
            obs = [np.concatenate([np.ravel(v) for v in step.observation.values()])]
            rewards, states = [], [env.physics.get_state().copy()]
            for _ in range(STEPS):
                step = env.step(rng.uniform(spec.minimum, spec.maximum))
                obs.append(np.concatenate([np.ravel(v) for v in step.observation.values()]))
                rewards.append(step.reward)
                states.append(env.physics.get_state().copy())
                if step.last():
                    break
            arrays[f"dmc {insect} {body} {seed} obs"] = np.array(obs)
            arrays[f"dmc {insect} {body} {seed} rew"] = np.array(rewards, dtype=float)
            arrays[f"dmc {insect} {body} {seed} physics"] = np.array(states)
    np.savez(out / "trajectories.npz", **arrays)
    print(f"captured {len(arrays)} arrays and {2 * len(INSECTS)} JSON files in {out}")


def _numbers(a: object, b: object, path: str, out: list[tuple[float, str]],
             added: list[str]) -> None:
    """The relative difference of every number of ``a`` against ``b`` into ``out``; the keys
    only ``b`` has (what the newer capture adds) into ``added``, unread."""
    if isinstance(a, dict):
        if not isinstance(b, dict) or set(a) - set(b):
            raise SystemExit(f"{path}: keys differ (missing from the second: "
                             f"{sorted(set(a) - set(b)) if isinstance(b, dict) else b!r})")
        added.extend(f"{path}.{key}" for key in b if key not in a)
        for key in a:
            _numbers(a[key], b[key], f"{path}.{key}", out, added)
    elif isinstance(a, list):
        if not isinstance(b, list) or len(a) != len(b):
            raise SystemExit(f"{path}: lengths differ")
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _numbers(x, y, f"{path}[{i}]", out, added)
    elif isinstance(a, int | float) and not isinstance(a, bool):
        scale = max(abs(a), abs(b), 1e-300)
        out.append((0.0 if a == b else abs(a - b) / scale, path))
    elif a != b:
        raise SystemExit(f"{path}: {a!r} != {b!r}")


def compare(a: Path, b: Path) -> None:
    for insect in INSECTS:
        for command in ("stability", "trim"):
            name = f"{command}_{insect}.json"
            found: list[tuple[float, str]] = []
            added: list[str] = []
            _numbers(json.loads((a / name).read_text()), json.loads((b / name).read_text()),
                     name, found, added)
            same_bytes = (a / name).read_bytes() == (b / name).read_bytes()
            worst = max(found)
            print(f"{name}: {len(found)} numbers, max relative difference {worst[0]:.3g} "
                  f"({worst[1]}); byte-identical: {same_bytes}"
                  + (f"; keys added: {', '.join(added)}" if added else ""))
    ta, tb = np.load(a / "trajectories.npz"), np.load(b / "trajectories.npz")
    differ = [k for k in ta.files if k not in tb.files or ta[k].shape != tb[k].shape
              or not np.array_equal(ta[k], tb[k])]
    print(f"trajectories: {len(ta.files) - len(differ)} of {len(ta.files)} arrays bitwise equal")
    for key in differ:
        print(f"  differs: {key}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("capture").add_argument("out", type=Path)
    p = sub.add_parser("compare")
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    args = parser.parse_args(argv)
    if args.command == "capture":
        capture(args.out)
    else:
        compare(args.a, args.b)
    return 0


if __name__ == "__main__":
    sys.exit(main())
