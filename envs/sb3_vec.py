"""Stable-baselines3's VecEnv over a Gymnasium vector env (SB3 does not take those directly).

    venv = Sb3VecEnv(gymnasium.make_vec(env_id, num_envs=8,
                                        vectorization_mode="vector_entry_point",
                                        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP))

SB3 resets finished sub-environments in the same step and hands the last observation of the
episode over in ``info["terminal_observation"]`` (with ``info["TimeLimit.truncated"]`` for
a truncation), which is Gymnasium's ``SAME_STEP`` autoreset. The adapter turns Gymnasium's
info dict of arrays into SB3's list of dicts (each sub-environment's own entries; for one that
ended, those of its final step, as SB3's own vector envs give them) and passes seeds and
options on. ``reset_seed`` fixes the starts: every ``reset()`` then seeds sub-environment k
with ``reset_seed + k`` (the training script's validation starts).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvStepReturn

Indices = int | Sequence[int] | None


def entries(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Sub-environment ``i``'s entries of a Gymnasium vector info dict (masks honoured)."""
    return {key: value[i] for key, value in info.items()
            if not key.startswith("_") and (f"_{key}" not in info or info[f"_{key}"][i])}


class Sb3VecEnv(VecEnv):
    """An SB3 VecEnv stepping a Gymnasium VectorEnv in ``SAME_STEP`` autoreset mode."""

    def __init__(self, envs: VectorEnv, reset_seed: int | None = None) -> None:
        if envs.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError("Sb3VecEnv needs a vector env with autoreset_mode=SAME_STEP, got "
                             f"{envs.metadata.get('autoreset_mode')}")
        self.envs = envs
        self.reset_seed = reset_seed
        super().__init__(envs.num_envs, envs.single_observation_space,
                         envs.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        if self.reset_seed is not None:
            seeds = [self.reset_seed + k for k in range(self.num_envs)]
        else:
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if any(self._options) else None
        obs, info = self.envs.reset(seed=seeds, options=options)
        self.reset_infos = [entries(info, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, info = self.envs.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if dones[i]:
                entry = entries(info["final_info"], i)
                entry["terminal_observation"] = info["final_obs"][i]
                entry["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            else:
                entry = {k: v for k, v in entries(info, i).items()
                         if k not in ("final_obs", "final_info")}
            infos.append(entry)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name: str, indices: Indices = None) -> list[Any]:
        return [getattr(self.envs.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Indices = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.envs.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Indices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self.envs.envs[i], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Indices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
