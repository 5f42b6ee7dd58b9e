"""The hover environment: Gymnasium's MujocoEnv on mjhover's physics and hover task."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import spaces, utils
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from mjhover.analysis.orbit import hover_cycle
from mjhover.core.errors import NotAttachedError, ParameterError, require_int
from mjhover.core.gl import default_backend_chosen, display_available
from mjhover.core.privates import MujocoEnvHooks
from mjhover.insect.model import asset_path, check_body
from mjhover.physics.simulator import Simulator
from mjhover.rl.task import (
    MAX_WINGBEATS_PER_STEP,
    HoverTask,
    TaskArguments,
)
from mjhover.spec import BUILTIN_INSECTS, InsectSpec, load_spec, resolve_insect

#: the largest frame width or height, pixels (a common OpenGL limit of an offscreen buffer)
MAX_FRAME_PIXELS = 16384
HOVER_ENV_INSECT = "hawkmoth"   # the insect an environment flies by default


def check_spec_overrides(spec_overrides: Any) -> None:
    """:class:`ParameterError` unless ``spec_overrides`` is None or a mapping."""
    if spec_overrides is not None and not isinstance(spec_overrides, Mapping):
        raise ParameterError("spec_overrides: must be a mapping of dotted spec keys to "
                             f"values, got {type(spec_overrides).__name__}")


def insect_specs(insect: str, spec_overrides: Mapping[str, Any] | None = None
                 ) -> tuple[InsectSpec, InsectSpec]:
    """The nominal insect's spec (a built-in's name or a spec file) and the spec of the insect
    that flies, ``spec_overrides`` (dotted keys) applied: what :class:`HoverEnv` builds."""
    check_spec_overrides(spec_overrides)
    nominal = load_spec(insect)
    return nominal, (nominal.with_values(dict(spec_overrides)) if spec_overrides else nominal)


class HoverEnv(MujocoEnvHooks, MujocoEnv, utils.EzPickle):
    """Hold a flapping insect at a hover point.

    A dronefly or a hawkmoth (or any spec file) flies on mjhover's physics: a MuJoCo
    multibody model with prescribed, actuated wings and quasi-steady aerodynamics. The action
    changes the wing kinematics around the hover limit cycle; each step is one wingbeat by
    default. Hover is unstable (an oscillatory mode grows within tens of wingbeats), so doing
    nothing loses the insect.

    ## Action Space
    ``Box(-1, 1, (n,))``, scaled by ``action_scale_deg`` around the hover kinematics and
    applied phase-continuously (the wings blend to the new kinematics over the next wingbeat):

    | index | meaning | effect |
    |---|---|---|
    | 0 | stroke amplitude | +-scale on Phi, both wings |
    | 1 | mean stroke angle | +-scale on phi_bar, both wings (pitch) |
    | 2 | symmetric angle of attack | +-scale on alpha_d and alpha_u |
    | 3 | differential angle of attack | +scale on alpha_d, -scale on alpha_u |
    | 4 | stroke amplitude asymmetry (6 DoF) | left +scale/2, right -scale/2 (roll) |
    | 5 | mean stroke asymmetry (6 DoF) | left +scale/2, right -scale/2 (yaw) |
    | 6 | angle of attack asymmetry (6 DoF) | left +scale/2, right -scale/2 |

    ## Observation Space
    ``Box(-inf, inf)``, non-dimensional: position error from the hover target in body lengths
    (x, y, z; planar: x, z), body-axis velocity in U = 2 Phi n r2 (u, v, w; planar: u, w),
    attitude in rad (roll, pitch from the reference, yaw; planar: pitch), angular rates times
    the wingbeat period (p, q, r; planar: q), the wingbeat phase as (sin, cos), and the last
    action (zeros after a reset). 21 values in 6 DoF, 12 planar. ``info["wingbeats"]`` is the
    number of wingbeats flown since the reset (an int).

    ## Rewards
    ``alive_reward + position_weight exp(-(|pos|/position_scale)^2) + attitude_weight
    exp(-(|att|/attitude_scale)^2) - ctrl_weight |a|^2`` per step (positions in body lengths,
    angles in rad); ``info`` carries each term as ``reward_alive``, ``reward_position``,
    ``reward_attitude``, ``reward_ctrl``. Every term but the small action cost is positive and
    largest at hover: staying alive always pays, and the shaping points toward hover.

    On the step a flight diverges (MuJoCo's state, hence the observation, is no longer
    finite) the step is terminated, its reward is the action cost alone (not alive, and
    infinitely far from hover: every shaping term 0), its observation is the last finite one
    (that of the step before; ``info``'s errors are that state's too), and
    ``info["diverged"]`` is True (False on every other step): no NaN reaches a learner. The
    native vector env does the same for each sub-environment, the dm_control task too.

    ## Changes made for learning (issue 12; the dynamics are unchanged)
    | change | before | why |
    |---|---|---|
    | last action observed | absent | the next state depends on it (see below) |
    | bounded positive shaping | quadratic penalties | ending early paid (see below) |
    | ``spec_overrides`` | absent | a changed insect under the nominal controller |

    The wings blend from the last action to the new one over the next wingbeat, so without it
    the observation is not a state (the LQR uses it too). Near the episode-end limits the old
    penalties ``position_weight |pos|^2 + attitude_weight |att|^2`` (up to 9 + 2.5) outweighed
    the alive reward (1), so an agent was paid to end an episode early; now every surviving
    step earns at least ``alive_reward - ctrl_weight |a|^2``.

    The action scale stays 5 deg: the LQR's first corrections after a start at
    ``reset_noise_scale`` 0.02 reach 0.7 of it on the hawkmoth, and at 1 deg it saturates and
    loses 2 starts in 10. A vector env of these environments that flies all sub-environments'
    wingbeats in one threaded rollout is :class:`mjhover.rl.vector_env.HoverVectorEnv`
    (``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``).

    ## Episode End
    Terminates when |pitch| or |roll| exceeds ``max_attitude_deg`` (default 90), the
    position error exceeds ``max_position_error_body_lengths`` (default 3), the state is not
    finite, or MuJoCo flagged the flight (:mod:`mjhover.physics.guard`). Truncation is left to
    TimeLimit (500 steps for the registered ids).

    ## Starting State
    The hover limit cycle at phase 0 plus uniform noise of ``reset_noise_scale`` (in the
    non-dimensional units of the state) on every velocity, rate and angle. Seeds reproduce it.

    ## Arguments
    | argument | default | meaning |
    |---|---|---|
    | ``insect`` | ``"hawkmoth"`` | built-in name or spec file path |
    | ``body`` | ``"free"`` | ``"free"`` (6 DoF) or ``"planar"`` |
    | ``wingbeats_per_step`` | 1 | control period, whole wingbeats in [1, 1000] |
    | ``action_scale_deg`` | 5.0 | angle change of a unit action |
    | ``reset_noise_scale`` | 0.005 | start noise, non-dimensional, >= 0 |
    | ``alive_reward`` | 1.0 | reward per step alive, any finite number |
    | ``position_weight`` | 1.0 | weight of the position shaping term, >= 0 |
    | ``attitude_weight`` | 1.0 | weight of the attitude shaping term, >= 0 |
    | ``ctrl_weight`` | 0.01 | weight of the squared action, >= 0 |
    | ``max_attitude_deg`` | 90.0 | termination attitude |
    | ``max_position_error_body_lengths`` | 3.0 | termination distance |
    | ``position_scale_body_lengths`` | 0.5 | width of the position shaping term |
    | ``attitude_scale_deg`` | 10.0 | width of the attitude shaping term |
    | ``spec_overrides`` | None | dotted spec keys changed (``{"body.mass_mg": 1800}``) |
    | ``render_mode``, ``width``, ``height`` | | as MujocoEnv (sizes 1 to 16384 pixels) |
    | ``camera_name`` | ``"track"`` | the model's camera following the insect |

    Every number must be finite (the angles, limits and widths > 0): anything else, NaN and
    infinities included, is a ParameterError naming the argument and its allowed range, raised
    at construction (:class:`mjhover.rl.task.TaskArguments`).

    The insect that flies (``spec_overrides`` applied) is ``env.insect_spec``, an
    :class:`~mjhover.spec.InsectSpec`; ``env.spec`` is Gymnasium's ``EnvSpec`` (None for an
    environment made without ``gymnasium.make``).

    ``spec_overrides`` changes the insect that flies, not what the controller knows: the hover
    kinematics the actions are added to, the start and the hover target stay those of the
    nominal insect's limit cycle (no new trim), so a policy or controller flown on it must make
    up the difference itself. A changed insect need not be able to hover on the nominal
    kinematics at all (a 10 % heavier dronefly does not trim at its stroke amplitude).

    The observation, action mapping, reward and episode end are those of
    :class:`mjhover.rl.task.HoverTask`, shared with the dm_control task. An action of the wrong
    shape, one that is not finite, or a complex one (its imaginary part would be lost), is a
    ParameterError (a ValueError).

    Rendering works headless: with ``MUJOCO_GL`` unset on Linux without a display, the first
    frame is made with EGL (:mod:`mjhover.core.gl`); a ``MUJOCO_GL`` of the user's wins. ``human``
    is offered only where a display exists (on a headless machine GLFW would abort the
    process). Each
    environment owns its model, and the callback registry dispatches on it, so environments
    in one process never see each other's forces.

    At most 256 environments (attached models) live at once; :meth:`close` frees this one's
    slot at once (garbage collection would too, later). A closed environment refuses to reset
    or step (:class:`~mjhover.core.errors.NotAttachedError`).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array", "depth_array"]
                                + (["human"] if display_available() else [])}

    def __init__(self, insect: str = HOVER_ENV_INSECT, body: str = "free",
                 wingbeats_per_step: int = 1, action_scale_deg: float = 5.0,
                 reset_noise_scale: float = 0.005,
                 alive_reward: float = 1.0, position_weight: float = 1.0,
                 attitude_weight: float = 1.0, ctrl_weight: float = 0.01,
                 max_attitude_deg: float = 90.0, max_position_error_body_lengths: float = 3.0,
                 position_scale_body_lengths: float = 0.5, attitude_scale_deg: float = 10.0,
                 spec_overrides: dict[str, Any] | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera_name: str | None = "track", **kwargs: Any):
        utils.EzPickle.__init__(self, insect, body, wingbeats_per_step, action_scale_deg,
                                reset_noise_scale, alive_reward, position_weight,
                                attitude_weight, ctrl_weight, max_attitude_deg,
                                max_position_error_body_lengths, position_scale_body_lengths,
                                attitude_scale_deg, spec_overrides, render_mode, width, height,
                                camera_name, **kwargs)
        body = check_body(body)
        wingbeats_per_step = require_int("wingbeats_per_step", wingbeats_per_step, 1,
                                         MAX_WINGBEATS_PER_STEP)
        width = require_int("width", width, 1, MAX_FRAME_PIXELS)
        height = require_int("height", height, 1, MAX_FRAME_PIXELS)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ParameterError(f"render_mode: {render_mode!r} is not one of None, "
                                 f"{', '.join(self.metadata['render_modes'])}")
        check_spec_overrides(spec_overrides)
        task_arguments = TaskArguments(   # all checked before anything is built
            action_scale_deg=action_scale_deg, reset_noise_scale=reset_noise_scale,
            alive_reward=alive_reward, position_weight=position_weight,
            attitude_weight=attitude_weight, ctrl_weight=ctrl_weight,
            max_attitude_deg=max_attitude_deg,
            max_position_error_body_lengths=max_position_error_body_lengths,
            position_scale_body_lengths=position_scale_body_lengths,
            attitude_scale_deg=attitude_scale_deg)
        nominal, self.insect_spec = insect_specs(insect, spec_overrides)
        self.body = body
        self.sim = Simulator(self.insect_spec, body)
        # the hover the actions are added to is the nominal insect's (see spec_overrides)
        self.hover = hover_cycle(nominal, body, self.sim.backend)
        self.task = HoverTask(self.insect_spec, body, self.hover, task_arguments)
        self.wingbeats_per_step = wingbeats_per_step
        self.wingbeats = 0   # flown since the reset
        self.action_scale = self.task.action_scale
        self.period = self.sim.period
        self.guard = self.task.guard(self.sim.data)
        self.last_action = np.zeros(len(self.task.action_names))
        self.last_observation: np.ndarray | None = None   # the last finite one
        self._last_state: dict[str, float] | None = None   # the body state it shows
        n_frames = self.wingbeats_per_step * self.sim.steps_per_wingbeat
        dt_s = self.sim.timestep * n_frames * 1e-3
        self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / dt_s))}
        # MujocoEnv only checks the file exists (the model is ours, see initial_simulation),
        # and would look for a relative path in Gymnasium's own assets: give it an absolute one
        # (the built-in's file, by the name it was asked for: spec_overrides may rename it)
        model_path = (asset_path(insect, body)
                      if insect in BUILTIN_INSECTS else resolve_insect(insect).resolve())
        MujocoEnv.__init__(
            self, str(model_path), n_frames,
            observation_space=spaces.Box(-np.inf, np.inf, (self.task.n_observations,),
                                         np.float64),
            render_mode=render_mode, width=width, height=height, camera_name=camera_name,
            default_camera_config={"trackbodyid": 1,
                                   "distance": 4 * self.insect_spec.body.length_mm,
                                   "elevation": -10.0, "azimuth": 90.0}, **kwargs)

    # -- MujocoEnv hooks ----------------------------------------------------------------
    def initial_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """The model and data MujocoEnv steps: the simulator's own."""
        model = self.sim.model
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, self.sim.data

    def build_action_space(self) -> spaces.Box:
        """``Box(-1, 1, (n,))``, one value per action name of the task."""
        n = len(self.task.action_names)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        return self.action_space

    @property
    def dt(self) -> float:
        """Seconds per step (the model runs in milliseconds)."""
        return self.model.opt.timestep * self.frame_skip * 1e-3

    def reset_model(self) -> np.ndarray:
        start = self.task.initial_state(self.np_random)
        self.sim.set_kinematics(self.hover.kinematics)
        self.sim.reset(start, time=0.0)
        self.guard = self.task.guard(self.data)
        self.last_action = np.zeros(len(self.task.action_names))
        self.wingbeats = 0
        self._last_state = self.sim.body_state()
        self.last_observation = self._get_obs()
        return self.last_observation.copy()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = self.checked_action(action)
        self.schedule_action(action)
        self.sim.step(self.frame_skip, self.data)
        return self.finish_step(action)

    # -- the parts of a step (the vector env checks all actions, schedules them all, flies the
    # -- physics together, then finishes each step) -----------------------------------------
    def checked_action(self, action: np.ndarray) -> np.ndarray:
        """The action as the task takes it; NotAttachedError once closed, ParameterError if it
        has the wrong shape or is not finite. Changes nothing."""
        if self.sim.closed:
            raise NotAttachedError("this environment was closed (create a new one)")
        return self.task.check_action(action)

    def schedule_action(self, action: np.ndarray) -> None:
        """Schedule a checked action's wing kinematics from now (phase-continuous)."""
        left, right = self.task.kinematics(action)
        self.sim.schedule_kinematics(left, right, t_switch=self.data.time)

    def finish_step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Observation, reward, termination and info once the physics has flown the step (a
        diverged flight: the last finite observation, the action cost, terminated)."""
        self.last_action = action
        self.wingbeats += self.wingbeats_per_step
        state = self.sim.body_state()
        obs = self.task.observation(state, self.data.time, action)
        diverged = self.task.diverged(obs)
        if diverged and self.last_observation is not None:
            obs = self.last_observation.copy()
            state = self._last_state   # info's errors: those of the last finite state too
        if diverged:
            terms = self.task.diverged_reward_terms(action)
            terminated = True
        else:
            self.last_observation, self._last_state = obs.copy(), state
            terms = self.task.reward_terms(state, action)
            terminated = self.task.terminated(state, self.guard)
        info = {**terms, **self.task.info(state, self.wingbeats, diverged)}
        if self.render_mode == "human":
            self.render()
        return obs, sum(terms.values()), terminated, False, info

    def close(self) -> None:
        """Free the model's slot in the compiled backend's table and its callback entry now
        (idempotent), then close the renderer."""
        if hasattr(self, "sim"):
            self.sim.close()
        super().close()

    def _get_obs(self) -> np.ndarray:
        return self.task.observation(self.sim.body_state(), self.data.time, self.last_action)

    def render(self) -> np.ndarray | None:
        """Gymnasium's rendering, with the GL backend of :mod:`mjhover.core.gl` for the first
        frame (Gymnasium reads ``MUJOCO_GL`` when it makes its context)."""
        with default_backend_chosen():
            return super().render()

    def reset_info(self) -> dict[str, float]:
        """The info of ``reset``: no wingbeat flown yet."""
        return {"wingbeats": 0}
