"""Reliability, class 4: actions and arguments are checked.

A NaN action used to poison the state and the reward; a 7-vector on the 4-action planar env
applied the 6-DoF terms, a 2-vector was padded with zeros. Both environments now refuse them
with a clear ValueError, and a relative spec path works in gymnasium.make.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

import mjhover.rl.dmc as dmc
from mjhover.core.errors import ParameterError
from mjhover.spec import resolve_insect

BAD_ACTIONS = {
    "nan": lambda n: np.full(n, np.nan),
    "inf": lambda n: np.r_[np.inf, np.zeros(n - 1)],
    "one too many": lambda n: np.zeros(n + 1),
    "the 6-DoF vector": lambda n: np.zeros(7) if n == 4 else np.zeros(4),
    "too short": lambda n: np.zeros(2),
    "empty": lambda n: np.zeros(0),
    "a matrix": lambda n: np.zeros((1, n)),
    "a string": lambda n: "up",
}


@pytest.fixture(scope="module")
def planar_env():
    env = gym.make("mjhover/DroneflyHoverPlanar-v0")
    yield env
    env.close()


@pytest.fixture(scope="module")
def free_env():
    env = gym.make("mjhover/DroneflyHover-v0")
    yield env
    env.close()


@pytest.mark.parametrize("bad", list(BAD_ACTIONS))
@pytest.mark.parametrize("which", ["planar", "free"])
def test_gymnasium_refuses_a_bad_action_and_keeps_its_state(bad, which, planar_env, free_env):
    env = planar_env if which == "planar" else free_env
    env.reset(seed=0)
    before = env.unwrapped.data.qpos.copy()
    with pytest.raises(ValueError, match="action"):
        env.step(BAD_ACTIONS[bad](env.action_space.shape[0]))
    assert np.array_equal(env.unwrapped.data.qpos, before)   # nothing was stepped
    obs, reward, *_ = env.step(np.zeros(env.action_space.shape))
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)


@pytest.fixture(scope="module")
def dm_env_planar():
    return dmc.load("dronefly", "hover", body="planar")


@pytest.mark.parametrize("bad", ["nan", "one too many", "the 6-DoF vector", "too short"])
def test_dm_control_refuses_a_bad_action(bad, dm_env_planar):
    dm_env_planar.reset()
    with pytest.raises(ValueError, match="action"):
        dm_env_planar.step(BAD_ACTIONS[bad](4))


def test_actions_outside_the_box_are_clipped_not_refused(planar_env):
    planar_env.reset(seed=0)
    obs_big, reward_big, *_ = planar_env.step(np.full(4, 5.0))
    planar_env.reset(seed=0)
    obs_one, reward_one, *_ = planar_env.step(np.ones(4))
    assert np.array_equal(obs_big, obs_one) and reward_big == reward_one


def test_a_relative_spec_path_works_in_gymnasium_make(tmp_path, monkeypatch):
    (tmp_path / "my.toml").write_text(resolve_insect("dronefly").read_text())
    monkeypatch.chdir(tmp_path)
    for path in ("my.toml", "./my.toml", os.path.join("..", tmp_path.name, "my.toml")):
        env = gym.make("mjhover/DroneflyHoverPlanar-v0", insect=path)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (12,)   # planar: 8 state and phase values, 4 last actions
        env.close()


@pytest.mark.parametrize(("argument", "value"), [
    ("reset_noise_scale", float("nan")), ("reset_noise_scale", -0.1),
    ("max_attitude_deg", float("nan")), ("max_position_error_body_lengths", 0.0),
    ("wingbeats_per_step", 0), ("wingbeats_per_step", 1.5), ("body", "hovering"),
])
def test_environment_arguments_are_checked(argument, value):
    with pytest.raises(ParameterError, match=rf"^{argument}: "):
        gym.make("mjhover/DroneflyHoverPlanar-v0", **{argument: value})
