"""dm_control suite-style hover environments on mjhover's physics.

    env = mjhover.dmc.load("hawkmoth", "hover")     # a dm_env.Environment
    time_step = env.reset()
    time_step = env.step(np.zeros(env.action_spec().shape))

As in ``dm_control.suite``: a :class:`Physics` subclass with the named accessors and a
:class:`Hover` task with reward and observation. The physics compiles the same MJCF as the
Gymnasium environment and registers its own model with the callback registry, so the wing drive
and the aerodynamics are identical. One control step is one wingbeat; the action has the
meaning of :class:`mjhover.envs.hover.HoverEnv`'s and is applied phase-continuously.
"""

from __future__ import annotations

import collections
import weakref

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import rewards
from dm_env import specs

from mjhover.callbacks import REGISTRY
from mjhover.envs.hover import ACTIONS, action_to_kinematics, noisy_start
from mjhover.model import model_xml
from mjhover.orbit import hover_cycle
from mjhover.sim import Simulator, WingHandler, forget_model
from mjhover.spec import load_spec

TASKS = ("hover",)


class Physics(mujoco.Physics):
    """An insect's physics: steps and forward passes run with mjhover's callbacks."""

    def step(self, nstep: int = 1) -> None:
        with REGISTRY.installed():
            super().step(nstep)

    def forward(self) -> None:
        with REGISTRY.installed():
            super().forward()

    def attach(self, spec) -> None:
        """Register this physics' model with the callback registry."""
        self.helper = Simulator(spec, self.body_joints)
        model = self.model.ptr
        self.handler = WingHandler(model, spec)
        REGISTRY.register(model, self.handler)
        address = model._address
        weakref.finalize(model, forget_model, id(model), address)   # the model's lifetime

    def body_state(self) -> dict[str, float]:
        """Body state in Sun's convention (see mjhover.sim), simulation units."""
        return self.helper.body_state(self.data.ptr)

    def position_error(self, target: dict[str, float]) -> np.ndarray:
        state = self.body_state()
        keys = ("x", "y", "z") if self.body_joints == "free" else ("x", "z")
        return np.array([state[k] - target.get(k, 0.0) for k in keys])


class Hover(base.Task):
    """Hold the hover point: reward is high while position and attitude errors are small."""

    def __init__(self, spec, body: str, action_scale_deg: float = 5.0,
                 reset_noise_scale: float = 0.005, random=None):
        super().__init__(random=random)
        self.spec_ = spec
        self.body = body
        self.hover = hover_cycle(spec, body)
        self.action_scale = np.radians(action_scale_deg)
        self.reset_noise_scale = reset_noise_scale

    def initialize_episode(self, physics: Physics) -> None:
        sim = physics.helper
        d = physics.data.ptr
        start = noisy_start(sim, self.hover, self.reset_noise_scale, self.random)
        sim.set_kinematics(self.hover.kinematics, data=d)
        sim.reset(start, time=0.0, data=d)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        n = len(ACTIONS[self.body])
        return specs.BoundedArray((n,), np.float64, -np.ones(n), np.ones(n), name="kinematics")

    def before_step(self, action, physics: Physics) -> None:
        left, right = action_to_kinematics(self.hover.kinematics, np.asarray(action),
                                           self.action_scale)
        d = physics.data.ptr
        physics.helper.schedule_kinematics(left, right, t_switch=d.time, data=d)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        state = physics.body_state()
        length = self.spec_.body.length_mm
        obs = collections.OrderedDict()
        obs["position_error"] = physics.position_error(self.hover.state) / length
        keys = ("u", "v", "w", "phi", "theta", "psi", "p", "q", "r")
        if self.body == "planar":
            keys = ("u", "w", "theta", "q")
        obs["body_state"] = np.array([state[k] for k in keys])
        phase = 2 * np.pi * physics.data.time / physics.helper.period
        obs["phase"] = np.array([np.sin(phase), np.cos(phase)])
        return obs

    def get_reward(self, physics: Physics) -> float:
        err = np.linalg.norm(physics.position_error(self.hover.state)) / self.spec_.body.length_mm
        state = physics.body_state()
        attitude = max(abs(state["theta"]), abs(state.get("phi", 0.0)))
        return float(rewards.tolerance(err, bounds=(0, 0.1), margin=1.0)
                     * rewards.tolerance(attitude, bounds=(0, np.radians(5)), margin=1.0))

    def get_termination(self, physics: Physics) -> float | None:
        state = physics.body_state()
        if max(abs(state["theta"]), abs(state.get("phi", 0.0))) > np.pi / 2:
            return 0.0
        return None


def load(insect: str, task: str = "hover", body: str = "free", time_limit_wingbeats: int = 500,
         task_kwargs: dict | None = None, environment_kwargs: dict | None = None
         ) -> control.Environment:
    """A dm_control environment of a built-in insect (or spec path) and a task."""
    if task not in TASKS:
        raise ValueError(f"task: {task!r} is not one of {', '.join(TASKS)}")
    spec = load_spec(insect)
    physics = Physics.from_xml_string(model_xml(spec, body))
    physics.body_joints = body
    physics.attach(spec)
    task_obj = Hover(spec, body, **(task_kwargs or {}))
    n_sub = spec.simulation.steps_per_wingbeat
    period = physics.helper.period
    return control.Environment(physics, task_obj, n_sub_steps=n_sub,
                               time_limit=time_limit_wingbeats * period,
                               **(environment_kwargs or {}))
