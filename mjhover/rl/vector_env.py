"""The native vector environment: N hover environments flown together, one wingbeat at a time.

    envs = gymnasium.make_vec("mjhover/HawkmothHover-v0", num_envs=8,
                              vectorization_mode="vector_entry_point")

:class:`HoverVectorEnv` is a :class:`gymnasium.vector.VectorEnv` of N
:class:`~mjhover.rl.hover_env.HoverEnv` sub-environments (each with its own model and data) that
does what Gymnasium's :class:`~gymnasium.vector.SyncVectorEnv` does over them, with arrays of its
own, except for the physics of a step: the N wingbeats are flown in one threaded
``mujoco.rollout`` call (:func:`mjhover.analysis.periods.fly_rollouts`, the period runs' batch;
threads: the cores this process may use, :func:`mjhover.core.cpus.threads`), the wing
kinematics travelling as each rollout's ``userdata`` control. The rest follows SyncVectorEnv
(Gymnasium 1.4) or is the sub-environment's own code: action checks and kinematics before the
wingbeat, observation, reward and episode end after it, seeding (``reset(seed=s)`` seeds
sub-environment i with s + i), ``options={"reset_mask": mask}``, infos batched with a ``_key``
mask per key (:func:`add_info`), ``render`` (a tuple of frames), ``call``/``get_attr``/
``set_attr`` and ``close`` (idempotent).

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

A ``reset`` that raises midway (``seed=[1, -3, 2]``: the second seed is refused) leaves what
SyncVectorEnv leaves: the sub-environments before the failing one start new episodes, the
failing one's step count restarts (TimeLimit zeroes it before the reset it wraps), and those
after it fly on in their old episodes, counting on toward their truncation.

A complex action is refused (ParameterError; its imaginary part would be lost), as is one of
the wrong shape or not finite, before any sub-environment's kinematics change. On the step a
sub-environment's flight diverges it ends as the single environment's does
(:class:`~mjhover.rl.hover_env.HoverEnv`, "Rewards"): terminated, the action cost as its
reward, its last finite observation, ``info["diverged"]`` True.
"""

from __future__ import annotations

from collections.abc import Sequence
from copy import deepcopy
from typing import Any

import mujoco
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

from mjhover.analysis.periods import STATE, fly_rollouts
from mjhover.core.cpus import threads
from mjhover.core.errors import ParameterError, require_int
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.grid import StepGrid
from mjhover.physics.native import require_table_room
from mjhover.rl.hover_env import HOVER_ENV_INSECT, HoverEnv, insect_specs


def fly_wingbeats(envs: list[HoverEnv], workers: list[mujoco.MjData]) -> None:
    """Advance each environment's data by its ``frame_skip`` steps, with the kinematics already
    scheduled in its ``userdata``: one threaded rollout over ``workers`` (one per thread), and
    serially those that a rollout cannot fly or did not fly cleanly (see the module
    docstring)."""
    if not REGISTRY.dispatches_natively() or len(envs) <= 1:
        _fly_serially(envs)
        return
    x0 = np.stack([_full_state(env) for env in envs])
    controls = np.stack([env.data.userdata for env in envs])[:, None, :]
    states, completed = fly_rollouts([env.sim for env in envs], workers, x0, controls,
                                     envs[0].frame_skip, persistent_pool=True)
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
    for env in envs:
        env.sim.step(env.frame_skip, env.data)


def add_info(infos: dict[str, Any], env_info: dict[str, Any], i: int,
             num_envs: int) -> dict[str, Any]:
    """Sub-environment ``i``'s info added to the batched ``infos`` (and returned), as
    Gymnasium's vector envs batch infos: each key an array over the sub-environments (numbers
    and bools of their own type, arrays stacked, anything else and ``final_obs`` an object
    array; a dict value batched recursively) beside a bool mask ``_key`` of the
    sub-environments that gave it."""
    for key, value in env_info.items():
        if key == "final_obs":
            array = infos.get(key)
            if array is None:
                array = np.full(num_envs, fill_value=None, dtype=object)
            array[i] = value
        elif isinstance(value, dict):
            array = add_info(infos.get(key, {}), value, i, num_envs)
        else:
            array = infos.get(key)
            if array is None:
                if type(value) in (int, float, bool) or issubclass(type(value), np.number):
                    array = np.zeros(num_envs, dtype=type(value))
                elif isinstance(value, np.ndarray):
                    array = np.zeros((num_envs, *value.shape), dtype=value.dtype)
                else:
                    array = np.full(num_envs, fill_value=None, dtype=object)
            array[i] = value
        mask = infos.get(f"_{key}")
        if mask is None:
            mask = np.zeros(num_envs, dtype=np.bool_)
        mask[i] = True
        infos[key], infos[f"_{key}"] = array, mask
    return infos


class HoverVectorEnv(VectorEnv):
    """N hover environments stepped together (see the module docstring).

    ``num_envs`` sub-environments of :class:`~mjhover.rl.hover_env.HoverEnv` with the keyword
    arguments ``env_kwargs`` (``insect``, ``body``, ``reset_noise_scale``, ``render_mode``,
    ...); ``max_episode_steps`` (None: no limit) truncates episodes; ``autoreset_mode`` and
    ``copy`` (return copies of the observations) are SyncVectorEnv's.

    ``num_envs`` is a whole number from 1 to the free slots of the compiled backend's model
    table (256 models attached at once, :func:`mjhover.physics.native.require_table_room`;
    no limit on the numpy backend), checked before any sub-environment is made;
    ``max_episode_steps`` a whole number >= 1 or None.
    A sub-environment that cannot be made closes the ones made before it.
    """

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 copy: bool = True, **env_kwargs: Any) -> None:
        _, flown = insect_specs(env_kwargs.get("insect", HOVER_ENV_INSECT),
                                env_kwargs.get("spec_overrides"))
        num_envs = require_table_room("num_envs", num_envs,
                                      per_item=StepGrid.of(flown).models)
        if max_episode_steps is not None:
            max_episode_steps = require_int("max_episode_steps", max_episode_steps, 1)
        self.copy = copy
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.envs = []
        try:
            for _ in range(num_envs):
                self.envs.append(HoverEnv(**env_kwargs))
        except BaseException:
            for env in self.envs:
                env.close()
            raise
        self.num_envs = len(self.envs)
        first = self.envs[0]
        self.metadata = {**first.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = first.render_mode
        self.single_action_space = first.action_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = first.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.max_episode_steps = max_episode_steps
        n = self.num_envs
        self._env_obs: list[Any] = [None] * n
        self._observations = create_empty_array(self.single_observation_space, n=n,
                                                fn=np.zeros)
        self._rewards = np.zeros(n, dtype=np.float64)
        self._terminations = np.zeros(n, dtype=np.bool_)
        self._truncations = np.zeros(n, dtype=np.bool_)
        self._ended = np.zeros(n, dtype=np.bool_)   # last step ended the episode (autoreset)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._has_reset = False   # step before reset is Gymnasium's ResetNeeded, as for gym.make
        self._workers = [mujoco.MjData(first.model) for _ in range(min(threads(), n))]

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """The sub-environments' seeds."""
        return self.get_attr("np_random_seed")

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The sub-environments' random generators."""
        return self.get_attr("np_random")

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment (or those of ``options["reset_mask"]``, a bool array);
        ``seed``: None, an int s (sub-environment i gets s + i) or one seed per
        sub-environment; ``options`` go to each sub-environment's reset."""
        if seed is None:
            seed = [None] * self.num_envs
        elif isinstance(seed, int):
            seed = [seed + i for i in range(self.num_envs)]
        if len(seed) != self.num_envs:
            raise ValueError(f"If seeds are passed as a list the length must match "
                             f"num_envs={self.num_envs} but got length={len(seed)}.")
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            mask = options.pop("reset_mask")
            self._check_reset_mask(mask)
        self._terminations[mask] = False
        self._truncations[mask] = False
        self._ended[mask] = False
        infos: dict[str, Any] = {}
        for i, (env, single_seed) in enumerate(zip(self.envs, seed, strict=True)):
            if mask[i]:
                # as TimeLimit does, each sub-environment's count restarts just before its own
                # reset: a reset that raises midway leaves those after it counting on, as in
                # SyncVectorEnv
                self._elapsed[i] = 0
                self._env_obs[i], env_info = env.reset(seed=single_seed, options=options)
                infos = add_info(infos, env_info, i, self.num_envs)
        self._observations = concatenate(self.single_observation_space, self._env_obs,
                                         self._observations)
        self._has_reset = True
        return deepcopy(self._observations) if self.copy else self._observations, infos

    def _check_reset_mask(self, mask: Any) -> None:
        if not isinstance(mask, np.ndarray):
            raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
        if mask.shape != (self.num_envs,):
            raise ValueError(f"`options['reset_mask']` must have shape `({self.num_envs},)`, "
                             f"got {mask.shape}")
        if mask.dtype != np.bool_:
            raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, "
                            f"got {mask.dtype}")
        if not np.any(mask):
            raise ValueError(f"`options['reset_mask']` must contain a boolean array with at "
                             f"least one True value, got reset_mask={mask}")

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """One wingbeat of every sub-environment (NEXT_STEP: those whose episode ended last
        step are reset instead)."""
        if not self._has_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        actions = np.asarray(actions)
        if np.iscomplexobj(actions):
            raise ParameterError("actions: must be real, got a complex array (its imaginary "
                                 "part would be lost)")
        if actions.shape != self.action_space.shape:
            raise ParameterError(f"actions: expected shape {self.action_space.shape} "
                             f"(num_envs, actions), got {actions.shape}")
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED:   # the user resets the ended ones
            assert not self._ended.any(), f"sub-environments ended and not reset: {self._ended}"
        flying = [i for i in range(self.num_envs)
                  if not (mode == AutoresetMode.NEXT_STEP and self._ended[i])]
        per_env = list(iterate(self.action_space, actions))
        # every action is checked before any sub-environment's kinematics change
        checked = {i: self.envs[i].checked_action(per_env[i]) for i in flying}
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
                if mode == AutoresetMode.SAME_STEP and (terminated or truncated):
                    infos = add_info(infos, {"final_obs": obs, "final_info": env_info}, i,
                                     self.num_envs)
                    self._env_obs[i], env_info = env.reset()
                    self._elapsed[i] = 0
            infos = add_info(infos, env_info, i, self.num_envs)
        self._observations = concatenate(self.single_observation_space, self._env_obs,
                                         self._observations)
        self._ended = np.logical_or(self._terminations, self._truncations)
        return (deepcopy(self._observations) if self.copy else self._observations,
                np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    def render(self) -> tuple[Any, ...]:
        """Each sub-environment's frame."""
        return tuple(env.render() for env in self.envs)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Each sub-environment's ``name``: called with the arguments if it is callable."""
        results = []
        for env in self.envs:
            function = env.get_wrapper_attr(name)
            results.append(function(*args, **kwargs) if callable(function) else function)
        return tuple(results)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Each sub-environment's attribute ``name``."""
        return self.call(name)

    def set_attr(self, name: str, values: Sequence[Any] | Any) -> None:
        """Set attribute ``name`` of the sub-environments: one value each (a list or tuple),
        or one value for all."""
        if not isinstance(values, list | tuple):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError("Values must be a list or tuple with length equal to the number of "
                             f"environments. Got `{len(values)}` values for {self.num_envs} "
                             "environments.")
        for env, value in zip(self.envs, values, strict=True):
            env.set_wrapper_attr(name, value)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the sub-environments (``close`` runs this once)."""
        for env in getattr(self, "envs", []):
            env.close()

    def __repr__(self) -> str:
        name = self.spec.id if self.spec is not None else "HoverVectorEnv"
        return f"HoverVectorEnv({name}, num_envs={self.num_envs})"
