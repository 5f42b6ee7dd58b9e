"""dm_control suite-style hover environments on mjhover's physics.

    env = mjhover.rl.dmc.load("hawkmoth", "hover")     # a dm_env.Environment
    time_step = env.reset()
    time_step = env.step(np.zeros(env.action_spec().shape))

As in ``dm_control.suite``: a :class:`Physics` subclass with the named accessors and a
:class:`HoverSuiteTask` with reward and observation. The physics flies its own model, the same
MJCF as the Gymnasium environment's, given its wing drive and aerodynamics by
:func:`mjhover.physics.handler.attach`. The task delegates to :class:`mjhover.rl.task.HoverTask`,
the rules the Gymnasium environment uses too: the same action mapping, start, non-dimensional
observation (here by part, as an OrderedDict), reward and episode end. One control step is
one wingbeat; the action has the meaning of :class:`mjhover.rl.hover_env.HoverEnv`'s and is
applied phase-continuously.

A flight MuJoCo flags (a bad acceleration or control: :mod:`mjhover.physics.guard`) ends the episode
as it does in Gymnasium, instead of raising dm_control's ``PhysicsError``; on the step a flight
diverges (its observation no longer finite) the observation is the last finite one and the
reward the action cost alone, as in Gymnasium. Rendering
(``physics.render()``) makes the first GL context, with the backend of :mod:`mjhover.core.gl`: the
user's ``MUJOCO_GL``, else EGL on Linux without a display; nothing is loaded before.

Every way dm_control builds a physics on a new model from this one (``physics.copy()``,
``copy.copy``/``copy.deepcopy`` and pickling, which go through ``__getstate__``, and the
``reload_from_*`` methods) attaches the new model with the same insect, so a copy flies
exactly like the original. ``env.close()`` (or ``physics.close()``/``free()``) frees the
model's slot in the compiled backend's table at once.
"""

from __future__ import annotations

import collections
import copy as copy_module
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from dm_env import specs
from mujoco import mj_step1

from mjhover.analysis.orbit import hover_cycle
from mjhover.core.errors import NotAttachedError, ParameterError, require_int
from mjhover.core.gl import import_dm_control
from mjhover.insect.model import BodyJoints, check_body, model_xml
from mjhover.physics.callbacks import REGISTRY, compile_xml
from mjhover.physics.guard import DivergenceGuard
from mjhover.physics.simulator import Simulator
from mjhover.rl.task import HoverTask, TaskArguments
from mjhover.spec import InsectSpec, load_spec

MAX_TIME_LIMIT_WINGBEATS = 10**9   # a time limit in ms stays an exact float

import_dm_control()   # dm_control's GL backend is chosen at its first frame, not here
from dm_control import mujoco  # noqa: E402
from dm_control.mujoco import wrapper  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402

TASKS = ("hover",)


@dataclass(frozen=True)
class Insect:
    """What a physics attaches to each model it flies (a copy's model too)."""

    spec: InsectSpec
    body: BodyJoints = "free"
    aerodynamics: bool = True
    backend: str = "auto"


class Physics(mujoco.Physics):
    """An insect's physics: steps and forward passes run with mjhover's callbacks.

    Build it with :meth:`for_insect`; ``physics.sim`` is the
    :class:`~mjhover.physics.simulator.Simulator` of this physics' own model and data (resets, wing
    settling and kinematics scheduling), not a second model. A copy
    (``copy(share_model=False)``, pickling) attaches its own model and flies exactly like the
    original; ``copy(share_model=True)`` flies the original's model, attached by the original
    (closing the original detaches it for both).
    """

    sim: Simulator
    insect: Insect | None = None
    _owns_model = False   # whether closing this physics detaches its model

    @classmethod
    def for_insect(cls, spec: InsectSpec, body: BodyJoints = "free") -> Physics:
        """The physics of an insect, with its aerodynamics and wing drive attached."""
        physics = cls.__new__(cls)
        physics.insect = Insect(spec, body)
        model = wrapper.MjModel(compile_xml(model_xml(spec, body)))
        physics.__init__(wrapper.MjData(model))
        return physics

    def after_reset(self) -> None:
        """dm_control runs this public hook on every new model or data (construction, copy,
        unpickling, ``reload_from_*``: ``self.data`` is the new data), and after a task's
        resets: attach a new model first (a no-op for the model already attached), so the
        forward pass here, and every step after, fly with the insect's physics."""
        data = self.data
        sim = getattr(self, "sim", None)
        if self.insect is not None and not (sim is not None and sim.model is data.model.ptr):
            userdata = np.array(data.ptr.userdata)
            fresh = not np.any(userdata)   # no kinematics yet (a new model's data)
            insect = self.insect
            self.sim = Simulator(insect.spec, insect.body, insect.aerodynamics,
                                 backend=insect.backend, model=data.model.ptr, data=data.ptr)
            if not fresh:   # a copy carries its kinematics (and any switch in progress)
                data.ptr.userdata[:] = userdata
            self._owns_model = True
        elif sim is not None and sim.data is not data.ptr:   # new data on the same model
            self.sim = copy_module.copy(sim)
            self.sim.data = data.ptr
            self.sim._workers = []
        super().after_reset()

    def copy(self, share_model: bool = False) -> Physics:
        """A copy of this physics (dm_control's ``Physics.copy``), attached: with
        ``share_model=False`` its own model, attached with the same insect; with
        ``share_model=True`` the original's model."""
        ptr = self.data.ptr   # copied as dm_control copies it: MuJoCo's own (deep)copy
        new_data = wrapper.MjData(copy_module.copy(ptr) if share_model
                                  else copy_module.deepcopy(ptr))
        new = self.__class__.__new__(self.__class__)
        new.insect = self.insect
        if share_model:
            new.sim = self.sim   # after_reset gives it its own data
        new.__init__(new_data)
        return new

    def __getstate__(self):
        return {"data": self.data, "insect": self.insect}

    def __setstate__(self, state) -> None:
        if isinstance(state, dict):
            self.insect = state["insect"]
            state = state["data"]
        super().__setstate__(state)

    def close(self) -> None:
        """Detach this physics' model now (its table slot goes; idempotent). A copy that
        shares the model detaches nothing."""
        if self._owns_model and getattr(self, "sim", None) is not None:
            self.sim.close()

    def free(self) -> None:
        self.close()
        super().free()

    def _check_open(self) -> None:
        sim = getattr(self, "sim", None)
        if sim is not None and sim.closed:
            raise NotAttachedError("this physics was closed: its model is no longer attached")

    def step(self, nstep: int = 1) -> None:
        """dm_control's step, of ``nstep`` timesteps of the insect's step grid (a refined
        grid's steps as :meth:`Simulator.step` flies them, then dm_control's ``mj_step1``)."""
        self._check_open()
        # the task's divergence guard ends a flagged episode, as the Gymnasium env does
        with REGISTRY.installed(), self.suppress_physics_errors():
            sim = getattr(self, "sim", None)
            if sim is None or sim.fine_model is None:
                super().step(nstep)
                return
            with self.check_invalid_state():
                sim.step(nstep, self.data.ptr)
                if self.legacy_step:
                    mj_step1(self.model.ptr, self.data.ptr)

    def forward(self) -> None:
        self._check_open()
        with REGISTRY.installed():
            super().forward()

    def body_state(self) -> dict[str, float]:
        """Body state in Sun's convention (:mod:`mjhover.insect.bodystate`), simulation units."""
        return self.sim.body_state(self.data.ptr)


class Environment(control.Environment):
    """dm_control's ``control.Environment`` whose ``close()`` (also at the end of a ``with``
    block) frees the physics' slot in the compiled backend's table at once."""

    def close(self) -> None:
        self.physics.close()
        super().close()


class HoverSuiteTask(base.Task):
    """Hold the hover point (the rules of :class:`mjhover.rl.task.HoverTask`).

    ``arguments`` are HoverTask's (:class:`mjhover.rl.task.TaskArguments`: ``action_scale_deg``,
    ``reset_noise_scale``, the reward weights and the episode-end limits, checked when made;
    None: the defaults); ``random`` is dm_control's.
    """

    def __init__(self, spec: InsectSpec, body: BodyJoints,
                 arguments: TaskArguments | None = None, random=None):
        super().__init__(random=random)
        self.rules = HoverTask(spec, body, hover_cycle(spec, body), arguments)
        self._guard: DivergenceGuard | None = None   # made by initialize_episode
        self._action = np.zeros(len(self.rules.action_names))   # the last action applied
        self._last_parts: dict[str, np.ndarray] | None = None   # the last finite observation
        #: this step's observation parts and whether the flight diverged (after_step)
        self._step: tuple[dict[str, np.ndarray], bool] | None = None

    def initialize_episode(self, physics: Physics) -> None:
        sim = physics.sim
        start = self.rules.initial_state(self.random)
        sim.set_kinematics(self.rules.hover.kinematics)
        sim.reset(start, time=0.0)
        self._guard = self.rules.guard(sim.data)
        self._action = np.zeros(len(self.rules.action_names))
        self._last_parts = None
        self._step = None
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        n = len(self.rules.action_names)
        return specs.BoundedArray((n,), np.float64, -np.ones(n), np.ones(n), name="kinematics")

    def before_step(self, action, physics: Physics) -> None:
        self._step = None
        self._action = self.rules.check_action(action)
        left, right = self.rules.kinematics(self._action)
        sim = physics.sim
        sim.schedule_kinematics(left, right, t_switch=sim.data.time)

    def after_step(self, physics: Physics) -> None:
        """This step's observation parts and whether the flight diverged, made once: the
        reward, the termination and the observation each ask for them."""
        self._step = self._observed(physics)

    def _observed(self, physics: Physics) -> tuple[dict[str, np.ndarray], bool]:
        """The observation parts of the physics' state now, and whether they are not finite
        (this step's, from :meth:`after_step`, once the physics has stepped)."""
        if self._step is not None:
            return self._step
        parts = self.rules.observation_parts(physics.body_state(), physics.data.time,
                                             self._action)
        return parts, self.rules.diverged(np.concatenate(list(parts.values())))

    def _diverged(self, physics: Physics) -> bool:
        return self._observed(physics)[1]

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        parts, diverged = self._observed(physics)
        if diverged:
            if self._last_parts is not None:   # the last finite one, as in Gymnasium
                parts = self._last_parts
            else:
                parts = {k: np.zeros_like(v) for k, v in parts.items()}
        self._last_parts = {k: np.array(v) for k, v in parts.items()}
        return collections.OrderedDict((k, np.array(v)) for k, v in parts.items())

    def get_reward(self, physics: Physics) -> float:
        if self._diverged(physics):
            terms = self.rules.diverged_reward_terms(self._action)
        else:
            terms = self.rules.reward_terms(physics.body_state(), self._action)
        return float(sum(terms.values()))

    def get_termination(self, physics: Physics) -> float | None:
        ended = (self._diverged(physics)
                 or self.rules.terminated(physics.body_state(), self._guard))
        return 0.0 if ended else None


def load(insect: str, task: str = "hover", body: BodyJoints = "free",
         time_limit_wingbeats: int = 500, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None) -> control.Environment:
    """A dm_control environment of a built-in insect (or spec path) and a task.

    ``time_limit_wingbeats`` is a whole number in [1, 1e9]; ``task_kwargs`` are checked as the
    Gymnasium env's arguments are (ParameterError naming the argument), before anything is
    built."""
    if task not in TASKS:
        raise ParameterError(f"task: {task!r} is not one of {', '.join(TASKS)}")
    body = check_body(body)
    time_limit_wingbeats = require_int("time_limit_wingbeats", time_limit_wingbeats, 1,
                                       MAX_TIME_LIMIT_WINGBEATS)
    for name, kwargs in (("task_kwargs", task_kwargs), ("environment_kwargs", environment_kwargs)):
        if kwargs is not None and not isinstance(kwargs, Mapping):
            raise ParameterError(f"{name}: must be a mapping of keyword arguments, got "
                                 f"{type(kwargs).__name__}")
    task_kwargs = dict(task_kwargs or {})
    random = task_kwargs.pop("random", None)
    arguments = TaskArguments(**task_kwargs)   # checked before anything is built
    spec = load_spec(insect)
    physics = Physics.for_insect(spec, body)
    task_obj = HoverSuiteTask(spec, body, arguments, random=random)
    return Environment(physics, task_obj,
                       n_sub_steps=spec.simulation.steps_per_wingbeat,
                       time_limit=time_limit_wingbeats * physics.sim.period,
                       **(environment_kwargs or {}))
