"""Gymnasium and dm_control environments and the periodic LQR baseline."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mjhover
from mjhover.cli import main
from mjhover.core.io import assets_folder
from mjhover.rl.control import PeriodicLQR

IDS = list(mjhover.rl.registration.IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes_with_rendering(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_make_without_prior_import():
    code = ("import gymnasium as gym; env = gym.make('mjhover:mjhover/HawkmothHover-v0'); "
            "obs, _ = env.reset(seed=0); print(obs.shape)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "MUJOCO_GL": "egl"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("(21,)")


def rollout(env, steps=6, seed=3):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(env.action_space.sample())
        out.append(obs)
    return np.array(out)


def test_same_seed_same_trajectory_and_isolation():
    hawk = gym.make("mjhover/HawkmothHover-v0")
    drone = gym.make("mjhover/DroneflyHover-v0")
    alone = {"hawk": rollout(hawk), "drone": rollout(drone)}
    assert np.array_equal(rollout(hawk), alone["hawk"])          # same seed, same episode
    assert not np.array_equal(rollout(hawk, seed=4), alone["hawk"])
    # interleaved in one process, each gives what it gives alone
    for env in (hawk, drone):
        env.reset(seed=3)
        env.action_space.seed(3)
    mixed = {"hawk": [], "drone": []}
    for _ in range(6):
        for name, env in (("hawk", hawk), ("drone", drone)):
            obs, *_ = env.step(env.action_space.sample())
            mixed[name].append(obs)
    for name in mixed:
        assert np.array_equal(np.array(mixed[name]), alone[name][1:])


@pytest.mark.parametrize("vector", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_vector_envs_with_four_copies(vector):
    envs = vector([lambda: gym.make("mjhover/DroneflyHoverPlanar-v0") for _ in range(4)])
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 12)
    for _ in range(3):
        obs, reward, *_ = envs.step(envs.action_space.sample())
    assert obs.shape == (4, 12) and reward.shape == (4,) and np.all(np.isfinite(obs))
    assert len(set(map(tuple, np.round(obs, 12)))) == 4   # seeds 0..3: distinct episodes
    envs.close()


def test_rendered_frame_shows_the_insect(tmp_path):
    import imageio

    env = gym.make("mjhover/HawkmothHover-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    path = tmp_path / "frame.png"
    imageio.imwrite(path, frame)
    assert path.stat().st_size > 1000
    sky = np.median(frame.reshape(-1, 3), axis=0)
    differs = np.abs(frame.astype(int) - sky).sum(axis=2) > 60
    assert 0.01 < differs.mean() < 0.8            # the insect covers part of the view
    body_brown = (frame[..., 0] > frame[..., 2] + 30).sum()
    assert body_brown > 100                        # the body's colour is there
    depth = gym.make("mjhover/HawkmothHover-v0", render_mode="depth_array")
    depth.reset(seed=0)
    d = depth.render()
    assert d.shape == frame.shape[:2] and np.all(np.isfinite(d)) and d.std() > 0


@pytest.mark.parametrize("insect", ["dronefly", "hawkmoth"])
def test_periodic_lqr_holds_hover_that_open_loop_loses(insect):
    env = gym.make(f"mjhover/{insect.capitalize()}Hover-v0", reset_noise_scale=0.02,
                   max_episode_steps=None)

    def fly(policy, wingbeats):
        env.reset(seed=1)
        worst_pos = worst_att = 0.0
        for k in range(wingbeats):
            action = policy(env) if policy else np.zeros(env.action_space.shape)
            _, _, terminated, _, info = env.step(action)
            worst_pos = max(worst_pos, info["position_error_body_lengths"])
            worst_att = max(worst_att, info["attitude_error_deg"])
            if terminated:
                return k + 1, worst_pos, worst_att
        return wingbeats, worst_pos, worst_att

    flown, pos, att = fly(None, 100)
    assert pos > 1.0 or att > 10.0          # open loop leaves hover within 100 wingbeats
    policy = PeriodicLQR(env)
    assert np.max(np.abs(policy.closed_loop_multipliers)) < 1
    flown, pos, att = fly(policy, 200)
    assert flown == 200 and pos < 1.0 and att < 10.0


@pytest.mark.parametrize("body", ["free", "planar"])
def test_dm_control_env_matches_the_gymnasium_env(body):
    """One hover task: the same observation, reward and state, bitwise, step by step."""
    import dm_env

    import mjhover.rl.dmc as dmc

    env = dmc.load("hawkmoth", "hover", body=body, task_kwargs={"reset_noise_scale": 0.0})
    assert isinstance(env, dm_env.Environment)
    ts = env.reset()
    assert list(ts.observation) == ["position_error", "velocity", "attitude", "rates", "phase",
                                    "last_action"]
    suffix = "" if body == "free" else "Planar"
    g = gym.make(f"mjhover/HawkmothHover{suffix}-v0", reset_noise_scale=0.0)
    obs, _ = g.reset(seed=0)
    assert np.array_equal(np.concatenate(list(ts.observation.values())), obs)
    action = np.linspace(-0.5, 0.5, g.action_space.shape[0])
    for _ in range(4):
        ts = env.step(action)
        obs, reward, *_ = g.step(action)
        assert np.array_equal(np.concatenate(list(ts.observation.values())), obs)
        assert ts.reward == reward
    assert np.array_equal(env.physics.data.qpos, g.unwrapped.data.qpos)


def test_render_command_writes_a_gif(tmp_path, capsys):
    out = tmp_path / "hover.gif"
    assert main(["render", "dronefly", "--cycles", "1", "--out", str(out),
                 "--frames-per-wingbeat", "4"]) == 0
    assert out.stat().st_size > 1000
    # 4 frames a wingbeat of 1/164 s at 25 frames/s: 26.2 times slower than life
    assert "slow motion 26.2x" in capsys.readouterr().out


def test_train_script_smoke(tmp_path):
    """A few hundred steps of the training recipe write every file evaluate.py reads, and
    the saved policy flies the evaluation."""
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "envs"))
    import evaluate
    import train_ppo

    out = tmp_path / "policy"
    assert train_ppo.main(["--insect", "dronefly", "--timesteps", "300", "--envs", "2",
                           "--eval-every", "200", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} >= {"policy.zip", "vecnormalize.pkl",
                                               "settings.json", "curve.csv", "curve.png"}
    settings = json.loads((out / "settings.json").read_text())
    assert settings["timesteps"] >= 300 and settings["algorithm"] == "sac"
    assert settings["env_id"] == "mjhover/DroneflyHover-v0"
    assert settings["saved_policy"]["timesteps"] in (200, 300, 400)   # validated, or the last
    # the saved policy loads and acts; after 300 steps it need not hover yet
    result = evaluate.evaluate(str(out), "dronefly", episodes=2)
    zero = evaluate.evaluate("zero", "dronefly", episodes=2)
    assert result["mean_abs_action"] > 0 and zero["mean_abs_action"] == 0
    for key in ("success_rate", "mean_max_position_error_body_lengths",
                "mean_max_attitude_error_deg", "wingbeats_survived_median"):
        assert np.isfinite(result[key])


def test_reward_is_positive_and_largest_at_hover():
    """The shaping reward: every surviving step earns at least alive - ctrl; at the hover
    point with no action, the most there is."""
    env = gym.make("mjhover/DroneflyHover-v0", reset_noise_scale=0.0)
    env.reset(seed=0)
    _, at_hover, *_ = env.step(np.zeros(7, dtype=np.float32))
    assert at_hover == pytest.approx(3.0, abs=0.01)    # alive 1 + position 1 + attitude 1
    env = gym.make("mjhover/DroneflyHover-v0", reset_noise_scale=0.05)
    env.reset(seed=0)
    ones = np.ones(7, dtype=np.float32)
    for _ in range(30):
        _, reward, terminated, _, info = env.step(ones)
        assert 1.0 - 0.07 <= reward < at_hover
        assert info["reward_position"] >= 0 and info["reward_attitude"] >= 0
        if terminated:
            break


SCRIPTS = os.path.join(os.path.dirname(__file__), "..", "..", "envs")


@pytest.mark.parametrize("script, args, field", [
    ("evaluate.py", ["--policy", "zero", "--episodes", "0"], "--episodes"),
    ("evaluate.py", ["--policy", "zero", "--episodes", "1000000000"], "--episodes"),
    ("evaluate.py", ["--policy", "nowhere/at/all"], "--policy"),
    ("evaluate.py", ["--policy", "zero", "--perturb", "mass+50%"], "--perturb"),
    ("evaluate.py", ["--policy", "zero", "--insect", "fruitfly"], "--insect"),
    ("train_ppo.py", ["--insect", "bumblebee"], "--insect"),
    ("train_ppo.py", ["--minutes", "0"], "--minutes"),
    ("train_ppo.py", ["--out", __file__], "--out"),
    # lqr_hover.py: tracebacks (--noise nan, --seed -1, --video x.avi, --fps 0), a usage
    # block for argparse's errors, --wingbeats -1 flown as nothing with exit 0
    ("lqr_hover.py", ["--noise", "nan"], "--noise"),
    ("lqr_hover.py", ["--noise", "-1"], "--noise"),
    ("lqr_hover.py", ["--seed", "-1"], "--seed"),
    ("lqr_hover.py", ["--wingbeats", "-1"], "--wingbeats"),
    ("lqr_hover.py", ["--wingbeats", "nan"], "--wingbeats"),
    ("lqr_hover.py", ["--wingbeats", "2", "--video", "x.avi"], "--video"),
    ("lqr_hover.py", ["--wingbeats", "2", "--video", "x.gif", "--fps", "0"], "--fps"),
    ("lqr_hover.py", ["--wingbeats", "2", "--video", "x.gif", "--frames-per-wingbeat", "0"],
     "--frames-per-wingbeat"),
    ("lqr_hover.py", ["--wingbeats", "100000", "--video", "x.gif", "--frames-per-wingbeat",
                      "10000"], "--wingbeats"),
    ("learning_report.py", ["--episodes", "nan"], "--episodes"),
    ("learning_report.py", ["--episodes", "1000000000"], "--episodes"),
    ("learning_report.py", ["--seed", "-1"], "--seed"),
    # random_policy.py: tracebacks for --seed -1 and --env bogus, 1e23 steps ran on
    ("random_policy.py", ["--seed", "-1"], "--seed"),
    ("random_policy.py", ["--env", "mjhover/Bogus-v0"], "--env"),
    ("random_policy.py", ["--steps", "99999999999999999999999"], "--steps"),
    ("random_policy.py", ["--steps", "-1"], "--steps"),
    # benchmarks/bench.py: --repeats 0 was a StatisticsError traceback after minutes of work
    ("../benchmarks/bench.py", ["--repeats", "0"], "--repeats"),
    ("../benchmarks/bench.py", ["--repeats", "nan"], "--repeats"),
])
def test_learning_scripts_reject_bad_input_in_one_line(script, args, field):
    """Exit 2 and one line naming the field, before any training or flight."""
    if script == "train_ppo.py":
        pytest.importorskip("stable_baselines3")
    proc = subprocess.run([sys.executable, os.path.join(SCRIPTS, script), *args],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and field in lines[0], proc.stderr


@pytest.mark.parametrize("insect", ["hawkmoth", "dronefly"])
def test_shipped_policies_hold_hover_that_open_loop_loses(insect):
    """The shipped learned policy, on held-out starts it never saw, keeps the insect flying
    for 200 wingbeats where doing nothing loses it."""
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, SCRIPTS)
    import evaluate

    folder = os.path.join(SCRIPTS, "policies", insect)
    learned = evaluate.evaluate(folder, insect, episodes=6, seed=5000)
    zero = evaluate.evaluate("zero", insect, episodes=6, seed=5000)
    assert zero["success_rate"] == 0.0
    assert learned["success_rate"] >= 5 / 6, learned


# -- arguments, the spec attribute, the wingbeat count, complex actions, divergence (issue 20)

PLANAR = {"insect": "dronefly", "body": "planar"}
NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("argument, value", [
    ("alive_reward", NAN), ("alive_reward", INF), ("ctrl_weight", NAN), ("ctrl_weight", -INF),
    ("position_weight", NAN), ("position_weight", INF), ("attitude_weight", NAN),
    ("attitude_weight", INF), ("reset_noise_scale", NAN), ("action_scale_deg", INF),
    ("max_attitude_deg", NAN), ("wingbeats_per_step", 10**9), ("wingbeats_per_step", NAN),
    ("wingbeats_per_step", 1.5), ("width", NAN),
    # a bool or a string is no number (float() would take them), nor an int beyond floats
    ("alive_reward", True), ("ctrl_weight", "0.1"), ("action_scale_deg", np.True_),
    ("position_weight", False),
    pytest.param("wingbeats_per_step", 10**400, id="wingbeats_per_step-10**400"),
    pytest.param("width", 10**400, id="width-10**400"),
])
def test_hover_env_refuses_non_finite_and_unbounded_arguments(argument, value):
    """At construction, a ParameterError naming the argument and its allowed range: NaN
    and infinite weights would make every reward nan or inf, and a step of 10**9 wingbeats
    fails only when stepped."""
    from mjhover.core.errors import ParameterError
    from mjhover.rl.hover_env import HoverEnv

    with pytest.raises(ParameterError, match=argument) as error:
        HoverEnv(**PLANAR, **{argument: value})
    assert "allowed" in str(error.value)


def test_dm_control_task_refuses_what_the_gymnasium_env_refuses():
    import mjhover.rl.dmc as dmc
    from mjhover.core.errors import ParameterError

    with pytest.raises(ParameterError, match="alive_reward"):
        dmc.load("dronefly", body="planar", task_kwargs={"alive_reward": NAN})
    with pytest.raises(ParameterError, match="ctrl_weight"):
        dmc.load("dronefly", body="planar", task_kwargs={"ctrl_weight": INF})
    with pytest.raises(ParameterError, match="time_limit_wingbeats"):
        dmc.load("dronefly", body="planar", time_limit_wingbeats=NAN)


def test_dm_control_load_refuses_a_limit_beyond_floats_and_kwargs_not_mappings():
    import mjhover.rl.dmc as dmc
    from mjhover.core.errors import ParameterError

    with pytest.raises(ParameterError, match=r"time_limit_wingbeats.*allowed"):
        dmc.load("dronefly", body="planar", time_limit_wingbeats=10**400)
    for name in ("task_kwargs", "environment_kwargs"):
        with pytest.raises(ParameterError, match=f"^{name}: must be a mapping"):
            dmc.load("dronefly", body="planar", **{name: "alive_reward=2"})


@pytest.mark.parametrize("argument, value, needle", [
    ("render_mode", "bogus", "render_mode: 'bogus' is not one of"),
    ("spec_overrides", "body.mass_mg=150", "spec_overrides: must be a mapping"),
    ("spec_overrides", [("body.mass_mg", 150.0)], "spec_overrides: must be a mapping"),
])
def test_hover_env_refuses_a_render_mode_or_overrides_it_cannot_use(argument, value, needle):
    from mjhover.core.errors import ParameterError
    from mjhover.rl.hover_env import HoverEnv

    with pytest.raises(ParameterError, match=needle):
        HoverEnv(**PLANAR, **{argument: value})


def test_a_boolean_action_is_refused():
    """True is no normalised action (it would fly as 1.0, the largest change)."""
    from mjhover.core.errors import ParameterError

    env = gym.make("mjhover/DroneflyHoverPlanar-v0")
    env.reset(seed=0)
    with pytest.raises(ParameterError, match="booleans"):
        env.step(np.array([True, False, False, False]))
    env.close()


def test_gymnasium_owns_the_spec_attribute():
    """The insect is env.insect_spec; env.spec is Gymnasium's EnvSpec (None without make), so
    Gymnasium's checker and wrappers work on a HoverEnv made directly."""
    from gymnasium.envs.registration import EnvSpec
    from gymnasium.wrappers import TimeLimit

    from mjhover.rl.hover_env import HoverEnv
    from mjhover.spec import InsectSpec

    env = HoverEnv(**PLANAR)
    assert env.spec is None and isinstance(env.insect_spec, InsectSpec)
    check_env(env)   # warnings allowed, no exception
    limited = TimeLimit(HoverEnv(**PLANAR), 10)
    assert limited.spec is None
    made = gym.make("mjhover/DroneflyHoverPlanar-v0")
    assert isinstance(made.spec, EnvSpec) and made.spec.id == "mjhover/DroneflyHoverPlanar-v0"
    assert isinstance(made.unwrapped.spec, EnvSpec)
    assert made.unwrapped.insect_spec.name == "dronefly"
    for e in (env, limited, made):
        e.close()


@pytest.mark.parametrize("per_step", [1, 3])
def test_info_counts_whole_wingbeats(per_step):
    env = gym.make("mjhover/DroneflyHoverPlanar-v0", wingbeats_per_step=per_step,
                   max_episode_steps=None)
    _, info = env.reset(seed=0)
    assert info["wingbeats"] == 0
    for k in range(1, 61):
        _, _, _, _, info = env.step(np.zeros(4))
        assert type(info["wingbeats"]) is int and info["wingbeats"] == k * per_step
    env.close()


def test_a_complex_action_is_refused():
    """Its imaginary part would be dropped silently: a non-real action is a bug upstream."""
    from mjhover.core.errors import ParameterError

    env = gym.make("mjhover/DroneflyHoverPlanar-v0")
    env.reset(seed=0)
    with pytest.raises(ParameterError, match="complex"):
        env.step(np.array([0.1 + 0.5j, 0, 0, 0]))
    with pytest.raises(ParameterError, match="complex"):
        env.step([0.1 + 0j, 0.0, 0.0, 0.0])
    env.step(np.array([0.1, 0, 0, 0]))   # a real one still flies
    env.close()


def test_the_step_a_flight_diverges_gives_no_nan():
    """Terminated, the action cost as reward (not alive, every shaping term 0), the last
    finite observation, and info['diverged']."""
    env = gym.make("mjhover/DroneflyHover-v0")
    env.reset(seed=11)
    action = np.full(7, 0.5, dtype=np.float32)
    obs, reward, terminated, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert info["diverged"] is False
    env.unwrapped.data.qvel[:] = 1e12
    diverged_obs, reward, terminated, _, info = env.step(action)
    assert not np.all(np.isfinite(env.unwrapped.data.qpos))   # the physics did diverge
    assert terminated and info["diverged"] is True
    assert np.array_equal(diverged_obs, obs) and np.all(np.isfinite(diverged_obs))
    assert reward == pytest.approx(-0.01 * float(action.astype(float) @ action))
    assert info["reward_alive"] == info["reward_position"] == info["reward_attitude"] == 0
    env.close()


def test_the_dm_control_task_ends_a_diverged_flight_as_gymnasium_does():
    import mjhover.rl.dmc as dmc

    env = dmc.load("dronefly", body="planar")
    first = env.reset()
    env.physics.data.qvel[:] = 1e12
    ts = env.step(np.full(4, 0.5))
    assert ts.last() and np.isfinite(ts.reward) and ts.reward == pytest.approx(-0.01 * 4 * 0.25)
    for key, value in ts.observation.items():
        assert np.array_equal(value, first.observation[key]), key
    env.close()


def test_the_task_arguments_are_checked_once_into_floats():
    """HoverEnv, HoverTask and dm_control share one checked value, TaskArguments: made, its
    fields are floats and cannot change; a bad one is refused naming it."""
    import dataclasses

    from mjhover.core.errors import ParameterError
    from mjhover.rl.task import TaskArguments

    arguments = TaskArguments(ctrl_weight=1, max_attitude_deg=np.float32(45))
    assert type(arguments.ctrl_weight) is float and arguments.max_attitude_deg == 45.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        arguments.ctrl_weight = -1.0
    with pytest.raises(ParameterError, match="alive_reward"):
        TaskArguments(alive_reward=True)


def refined_hawkmoth(folder: Path) -> Path:
    """The hawkmoth's spec file with a refined step grid (200 steps, 8 substeps within
    0.04 T of each flip)."""
    text = (assets_folder() / "hawkmoth.toml").read_text()
    text = re.sub(r"steps_per_wingbeat = \{ value = \d+", "steps_per_wingbeat = { value = 200",
                  text)
    text = re.sub(r"(?m)^flip_(substeps|window_wingbeats) = .*\n", "", text)   # the spec's own
    text = text.replace("[simulation]\n", "[simulation]\n"
                        'flip_substeps = { value = 8, tag = "A", source = "a test grid" }\n'
                        'flip_window_wingbeats = { value = 0.04, tag = "A", source = "a test" }\n')
    path = folder / "hawkmoth_refined.toml"
    path.write_text(text)
    return path


def test_the_environments_fly_a_refined_grid_alike(tmp_path):
    """dm_control's physics, the Gymnasium env and the Simulator step a refined grid the same
    way: the same state, bitwise, after each wingbeat."""
    import mjhover.rl.dmc as dmc

    path = refined_hawkmoth(tmp_path)
    env = dmc.load(str(path), "hover", body="planar", task_kwargs={"reset_noise_scale": 0.0})
    env.reset()
    g = gym.make("mjhover/HawkmothHoverPlanar-v0", insect=str(path), reset_noise_scale=0.0)
    g.reset(seed=0)
    sim = g.unwrapped.sim
    assert env.physics.sim.fine_model is not None and sim.fine_model is not None
    action = np.zeros(g.action_space.shape[0])
    for _ in range(2):
        env.step(action)
        g.step(action)
        assert np.array_equal(env.physics.data.qpos, g.unwrapped.data.qpos)
        assert g.unwrapped.data.time == pytest.approx(sim.period * (_ + 1), abs=1e-9)
    env.close()
    g.close()
