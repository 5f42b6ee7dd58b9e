"""Stable-baselines3's VecEnv over a Gymnasium vector env (SB3 does not take those directly).

    venv = Sb3VecEnv(gymnasium.make_vec(env_id, num_envs=8,
                                        vectorization_mode="vector_entry_point",
                                        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP))

SB3 resets finished sub-environments in the same step and hands the last observation of the
episode over in ``info["terminal_observation"]`` (with ``info["TimeLimit.truncated"]`` for
a truncation), which is Gymnasium's ``SAME_STEP`` autoreset: the adapter only renames.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


class Sb3VecEnv(VecEnv):
    """An SB3 VecEnv stepping a Gymnasium VectorEnv in ``SAME_STEP`` autoreset mode."""

    def __init__(self, envs: VectorEnv):
        if envs.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError("Sb3VecEnv needs a vector env with autoreset_mode=SAME_STEP, got "
                             f"{envs.metadata.get('autoreset_mode')}")
        self.envs = envs
        super().__init__(envs.num_envs, envs.single_observation_space,
                         envs.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.envs.reset(seed=seeds)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.envs.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            entry: dict[str, Any] = {}
            if dones[i]:
                entry["terminal_observation"] = info["final_obs"][i]
                entry["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                final = info["final_info"]
                entry.update({k: v[i] for k, v in final.items() if not k.startswith("_")})
            infos.append(entry)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        values = self.envs.get_attr(attr_name)
        return [values[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._get_indices(indices):
            setattr(self.envs.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [getattr(self.envs.envs[i], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
