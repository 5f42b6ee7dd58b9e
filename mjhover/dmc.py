"""dm_control suite-style hover environments on mjhover's physics.

    env = mjhover.dmc.load("hawkmoth", "hover")     # a dm_env.Environment
    time_step = env.reset()
    time_step = env.step(np.zeros(env.action_spec().shape))

As in ``dm_control.suite``: a :class:`Physics` subclass with the named accessors and a
:class:`HoverSuiteTask` with reward and observation. The physics flies its own model, the same
MJCF as the Gymnasium environment's, given its wing drive and aerodynamics by
:func:`mjhover.handler.attach`. The task delegates to :class:`mjhover.task.HoverTask`, the
rules the Gymnasium environment uses too: the same action mapping, start, non-dimensional
observation (here by part, as an OrderedDict), reward and episode end. One control step is
one wingbeat; the action has the meaning of :class:`mjhover.hover_env.HoverEnv`'s and is
applied phase-continuously.

A flight MuJoCo flags (a bad acceleration or control: :mod:`mjhover.guard`) ends the episode
as it does in Gymnasium, instead of raising dm_control's ``PhysicsError``. dm_control chooses
its OpenGL backend once, on its first import, from ``MUJOCO_GL``: to render headless, set
``MUJOCO_GL=egl`` before importing it.
"""

from __future__ import annotations

import collections

import numpy as np
from dm_env import specs

from mjhover.gl import quiet_backend_probe

with quiet_backend_probe():   # dm_control picks its GL backend on its first import
    from dm_control import mujoco
    from dm_control.mujoco import wrapper
    from dm_control.rl import control
    from dm_control.suite import base

from mjhover.callbacks import REGISTRY, compile_xml
from mjhover.guard import DivergenceGuard
from mjhover.model import BodyJoints, model_xml
from mjhover.orbit import hover_cycle
from mjhover.simulator import Simulator
from mjhover.spec import InsectSpec, load_spec
from mjhover.task import HoverTask

TASKS = ("hover",)


class Physics(mujoco.Physics):
    """An insect's physics: steps and forward passes run with mjhover's callbacks.

    Build it with :meth:`for_insect`; ``physics.sim`` is the
    :class:`~mjhover.simulator.Simulator` of this physics' own model and data (resets, wing
    settling and kinematics scheduling), not a second model.
    """

    sim: Simulator

    @classmethod
    def for_insect(cls, spec: InsectSpec, body: BodyJoints = "free") -> Physics:
        """The physics of an insect, with its aerodynamics and wing drive attached."""
        physics = cls.from_model(wrapper.MjModel(compile_xml(model_xml(spec, body))))
        physics.sim = Simulator(spec, body, model=physics.model.ptr, data=physics.data.ptr)
        return physics

    def step(self, nstep: int = 1) -> None:
        # the task's divergence guard ends a flagged episode, as the Gymnasium env does
        with REGISTRY.installed(), self.suppress_physics_errors():
            super().step(nstep)

    def forward(self) -> None:
        with REGISTRY.installed():
            super().forward()

    def body_state(self) -> dict[str, float]:
        """Body state in Sun's convention (:mod:`mjhover.bodystate`), simulation units."""
        return self.sim.body_state(self.data.ptr)


class HoverSuiteTask(base.Task):
    """Hold the hover point (the rules of :class:`mjhover.task.HoverTask`).

    ``task_kwargs`` of :func:`load` are HoverTask's arguments (``action_scale_deg``,
    ``reset_noise_scale``, the reward weights and the episode-end limits) and ``random``.
    """

    def __init__(self, spec: InsectSpec, body: BodyJoints, random=None, **task_kwargs):
        super().__init__(random=random)
        self.rules = HoverTask(spec, body, hover_cycle(spec, body), **task_kwargs)
        self._guard: DivergenceGuard | None = None   # made by initialize_episode
        self._action = np.zeros(len(self.rules.action_names))   # the last action applied

    def initialize_episode(self, physics: Physics) -> None:
        sim = physics.sim
        start = self.rules.initial_state(self.random)
        sim.set_kinematics(self.rules.hover.kinematics)
        sim.reset(start, time=0.0)
        self._guard = self.rules.guard(sim.data)
        self._action = np.zeros(len(self.rules.action_names))
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        n = len(self.rules.action_names)
        return specs.BoundedArray((n,), np.float64, -np.ones(n), np.ones(n), name="kinematics")

    def before_step(self, action, physics: Physics) -> None:
        self._action = self.rules.check_action(action)
        left, right = self.rules.kinematics(self._action)
        sim = physics.sim
        sim.schedule_kinematics(left, right, t_switch=sim.data.time)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        parts = self.rules.observation_parts(physics.body_state(), physics.data.time)
        return collections.OrderedDict(parts)

    def get_reward(self, physics: Physics) -> float:
        terms = self.rules.reward_terms(physics.body_state(), self._action)
        return float(sum(terms.values()))

    def get_termination(self, physics: Physics) -> float | None:
        return 0.0 if self.rules.terminated(physics.body_state(), self._guard) else None


def load(insect: str, task: str = "hover", body: BodyJoints = "free",
         time_limit_wingbeats: int = 500, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None) -> control.Environment:
    """A dm_control environment of a built-in insect (or spec path) and a task."""
    if task not in TASKS:
        raise ValueError(f"task: {task!r} is not one of {', '.join(TASKS)}")
    spec = load_spec(insect)
    physics = Physics.for_insect(spec, body)
    task_obj = HoverSuiteTask(spec, body, **(task_kwargs or {}))
    return control.Environment(physics, task_obj,
                               n_sub_steps=spec.simulation.steps_per_wingbeat,
                               time_limit=time_limit_wingbeats * physics.sim.period,
                               **(environment_kwargs or {}))
