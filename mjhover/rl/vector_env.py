"""The native vector environment: N hover environments flown together, one wingbeat at a time.

    envs = gymnasium.make_vec("mjhover/HawkmothHover-v0", num_envs=8,
                              vectorization_mode="vector_entry_point")

:class:`HoverVectorEnv` is Gymnasium's :class:`~gymnasium.vector.SyncVectorEnv` over N
:class:`~mjhover.rl.hover_env.HoverEnv` sub-environments (each with its own model and data), except
for the physics of a step: the N wingbeats are flown in one threaded ``mujoco.rollout`` call
(threads: the cores this process may use, :func:`mjhover.analysis.periods.threads`), the wing
kinematics travelling as each rollout's ``userdata`` control. Everything else is
SyncVectorEnv's or the sub-environment's own code: action checks and kinematics before the
wingbeat, observation, reward and episode end after it, seeding (``reset(seed=s)`` seeds
sub-environment i with s + i), ``render`` (a tuple of frames), ``call``/``get_attr``/
``set_attr`` and ``close``.

Each sub-environment's trajectory is bitwise that of ``gymnasium.make(id)`` reset with the
same seed (observations, rewards, ends, infos, and the physics state: time, qpos, qvel,
userdata): the rollout steps the same model from the same full physics state with the same
``mj_step`` as the single environment, and its end state is written back into the
sub-environment's data. Quantities MuJoCo derives from the state (``xpos``, ``qacc``, ...)
are not written back; with a ``render_mode`` the vector env recomputes them with
``mj_forward`` for the frame, which shows the state at the end of the wingbeat.

A rollout that MuJoCo flags (a diverging flight: its time falls short or its state is not
finite, :func:`mjhover.analysis.periods.rollouts_completed`) is flown again serially from the
untouched
sub-environment data, so that the warning lands there and its guard ends the episode; so is
every step whose aerodynamics run as Python callbacks (the numpy backend, which must not run
in rollout threads).

Episodes are truncated after ``max_episode_steps`` steps (the registered ids: 500), as
``TimeLimit`` does for the single environment, and sub-environments reset automatically in
Gymnasium 1.x's ``autoreset_mode`` (default ``NEXT_STEP``; ``SAME_STEP`` puts ``final_obs``
and ``final_info`` in ``info``; ``DISABLED``), exactly as in SyncVectorEnv.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from mujoco import rollout

from mjhover.analysis.periods import rollouts_completed, threads
from mjhover.physics.callbacks import REGISTRY
from mjhover.rl.hover_env import HoverEnv

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def fly_wingbeats(envs: list[HoverEnv], workers: list[mujoco.MjData]) -> None:
    """Advance each environment's data by its ``frame_skip`` steps, with the kinematics already
    scheduled in its ``userdata``: one threaded rollout over ``workers`` (one per thread), and
    serially those that a rollout cannot fly or did not fly cleanly (see the module
    docstring)."""
    if not REGISTRY.dispatches_natively() or len(envs) <= 1:
        _fly_serially(envs)
        return
    nstep = envs[0].frame_skip
    x0 = np.stack([_full_state(env) for env in envs])
    controls = np.stack([env.data.userdata for env in envs])[:, None, :]
    with REGISTRY.installed():
        states, _ = rollout.rollout([env.model for env in envs], workers, x0, controls,
                                    nstep=nstep, control_spec=mujoco.mjtState.mjSTATE_USERDATA,
                                    persistent_pool=True)
    completed = rollouts_completed(x0, states[:, -1], nstep, envs[0].model.opt.timestep)
    # a rollout MuJoCo flagged: its sub-environment's data are untouched, so fly it alone,
    # where the warning lands in its own data and its guard ends the episode
    _fly_serially([env for env, done in zip(envs, completed, strict=True) if not done])
    for env, end, done in zip(envs, states[:, -1], completed, strict=True):
        if not done:
            continue
        mujoco.mj_setState(env.model, env.data, end, STATE)
        if env.render_mode is not None:   # the bodies' positions, for the renderer
            with REGISTRY.installed():
                mujoco.mj_forward(env.model, env.data)


def _full_state(env: HoverEnv) -> np.ndarray:
    x = np.empty(mujoco.mj_stateSize(env.model, STATE))
    mujoco.mj_getState(env.model, env.data, x, STATE)
    return x


def _fly_serially(envs: list[HoverEnv]) -> None:
    with REGISTRY.installed():
        for env in envs:
            mujoco.mj_step(env.model, env.data, nstep=env.frame_skip)


class HoverVectorEnv(SyncVectorEnv):
    """N hover environments stepped together (see the module docstring).

    ``num_envs`` sub-environments of :class:`~mjhover.rl.hover_env.HoverEnv` with the keyword
    arguments ``env_kwargs`` (``insect``, ``body``, ``reset_noise_scale``, ``render_mode``,
    ...); ``max_episode_steps`` (None: no limit) truncates episodes; ``autoreset_mode`` and
    ``copy`` are SyncVectorEnv's.
    """

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 copy: bool = True, **env_kwargs: Any) -> None:
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs: must be a whole number >= 1, got {num_envs}")
        if max_episode_steps is not None and (int(max_episode_steps) != max_episode_steps
                                              or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps: must be a whole number >= 1 or None, "
                             f"got {max_episode_steps}")
        super().__init__([lambda: HoverEnv(**env_kwargs)] * int(num_envs), copy=copy,
                         autoreset_mode=autoreset_mode)
        self.max_episode_steps = max_episode_steps
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._has_reset = False   # step before reset is Gymnasium's ResetNeeded, as for gym.make
        self._workers = [mujoco.MjData(self.envs[0].model)
                         for _ in range(min(threads(), self.num_envs))]

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        mask = None if options is None else options.get("reset_mask")
        obs, infos = super().reset(seed=seed, options=options)
        self._elapsed[np.ones(self.num_envs, bool) if mask is None else mask] = 0
        self._has_reset = True
        return obs, infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        if not self._has_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions: expected shape {self.action_space.shape} "
                             f"(num_envs, actions), got {actions.shape}")
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        if self.autoreset_mode == AutoresetMode.DISABLED:
            assert not self._autoreset_envs.any(), f"{self._autoreset_envs=}"
        flying = [i for i in range(self.num_envs) if not (next_step and self._autoreset_envs[i])]
        # every action is checked before any sub-environment's kinematics change
        checked = {i: self.envs[i].checked_action(actions[i]) for i in flying}
        for i, action in checked.items():
            self.envs[i].schedule_action(action)
        fly_wingbeats([self.envs[i] for i in flying], self._workers)
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if i not in checked:   # NEXT_STEP: this sub-environment ended last step
                self._env_obs[i], env_info = env.reset()
                self._elapsed[i] = 0
                self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False
            else:
                obs, reward, terminated, truncated, env_info = env.finish_step(checked[i])
                self._elapsed[i] += 1   # as TimeLimit counts
                truncated = truncated or (self.max_episode_steps is not None
                                          and self._elapsed[i] >= self.max_episode_steps)
                self._env_obs[i], self._rewards[i] = obs, reward
                self._terminations[i], self._truncations[i] = terminated, truncated
                if self.autoreset_mode == AutoresetMode.SAME_STEP and (terminated or truncated):
                    infos = self._add_info(infos, {"final_obs": obs, "final_info": env_info}, i)
                    self._env_obs[i], env_info = env.reset()
                    self._elapsed[i] = 0
            infos = self._add_info(infos, env_info, i)
        self._observations = np.stack(self._env_obs, out=self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return (self._observations.copy() if self.copy else self._observations,
                np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    def __repr__(self) -> str:
        name = self.spec.id if self.spec is not None else "HoverVectorEnv"
        return f"HoverVectorEnv({name}, num_envs={self.num_envs})"
