"""The native vector env: bitwise Gymnasium's SyncVectorEnv over single envs, in every
autoreset mode, with seeding, masks, rendering and closing as Gymnasium's vector envs do."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

import mjhover  # noqa: F401  (registers the ids)
from mjhover.core.errors import NotAttachedError, ParameterError
from mjhover.rl.registration import IDS
from mjhover.rl.vector_env import HoverVectorEnv

ENV_ID = "mjhover/DroneflyHover-v0"
#: a large start noise and random actions: some episodes terminate, others reach the limit
KWARGS = {"reset_noise_scale": 0.05, "max_episode_steps": 12, "max_attitude_deg": 15.0}


def both(mode: AutoresetMode, n: int = 4):
    native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                          autoreset_mode=mode, **KWARGS)
    sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **KWARGS)
    return native, sync


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_bitwise_sync_vector_env_of_single_envs(mode):
    """Observations, rewards, ends and infos (final_obs and final_info included) equal
    SyncVectorEnv's over gym.make(id), step by step across episode ends."""
    native, sync = both(mode)
    assert isinstance(native, HoverVectorEnv)
    assert native.metadata["autoreset_mode"] == mode
    assert data_equivalence(native.reset(seed=7), sync.reset(seed=7), exact=True)
    rng = np.random.default_rng(0)
    ended = {"terminated": 0, "truncated": 0}
    for _ in range(40):
        actions = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        got, want = native.step(actions), sync.step(actions)
        assert data_equivalence(got, want, exact=True)
        assert native.observation_space.contains(got[0].astype(np.float64))
        ended["terminated"] += int(got[2].sum())
        ended["truncated"] += int((got[3] & ~got[2]).sum())
    assert ended["terminated"] > 0 and ended["truncated"] > 0, ended
    native.close()
    sync.close()


def test_disabled_autoreset_with_a_reset_mask():
    native, sync = both(AutoresetMode.DISABLED, n=3)
    assert data_equivalence(native.reset(seed=[1, 5, 9]), sync.reset(seed=[1, 5, 9]),
                            exact=True)
    rng = np.random.default_rng(1)
    for _ in range(30):
        actions = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        got, want = native.step(actions), sync.step(actions)
        assert data_equivalence(got, want, exact=True)
        ended = got[2] | got[3]
        if ended.any():
            options = {"reset_mask": ended}
            assert data_equivalence(native.reset(options=dict(options)),
                                    sync.reset(options=dict(options)), exact=True)
    native.close()
    sync.close()


def test_each_sub_env_is_the_single_env_of_its_seed():
    """Sub-environment i of reset(seed=s) flies what gym.make(id) flies after reset(seed=s+i),
    the physics state included, over a long episode (6 DoF hawkmoth, LQR-free zero action)."""
    n = 3
    envs = gym.make_vec("mjhover/HawkmothHover-v0", num_envs=n,
                        vectorization_mode="vector_entry_point", reset_noise_scale=0.005)
    envs.reset(seed=40)
    singles = [gym.make("mjhover/HawkmothHover-v0", reset_noise_scale=0.005) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=40 + i)
    zero = np.zeros(envs.action_space.shape, dtype=np.float32)
    for _ in range(8):
        envs.step(zero)
        for i, env in enumerate(singles):
            env.step(zero[i])
            assert np.array_equal(env.unwrapped.data.qpos, envs.envs[i].data.qpos)
            assert np.array_equal(env.unwrapped.data.qvel, envs.envs[i].data.qvel)
            assert env.unwrapped.data.time == envs.envs[i].data.time
    envs.close()
    for env in singles:
        env.close()


@pytest.mark.parametrize("env_id", list(IDS))
def test_every_id_has_the_native_vector_env(env_id):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(envs, HoverVectorEnv)
    assert envs.max_episode_steps == gym.spec(env_id).max_episode_steps
    single = gym.make(env_id)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (2, *single.observation_space.shape)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == envs.observation_space.shape and obs.dtype == np.float64
    assert envs.np_random_seed == (0, 1)
    envs.close()
    single.close()


def test_render_close_and_bad_actions():
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array", width=64, height=48)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        envs.step(np.zeros(7, dtype=np.float32))
    envs.step(np.zeros(envs.action_space.shape, dtype=np.float32))
    frames = envs.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert all(f.shape == (48, 64, 3) and f.std() > 1 for f in frames)
    subs = list(envs.envs)
    envs.close()
    envs.close()   # idempotent, as Gymnasium's
    assert envs.closed
    with pytest.raises(NotAttachedError):
        subs[0].step(np.zeros(7, dtype=np.float32))


def test_bad_sizes_are_value_errors():
    with pytest.raises(ValueError, match="num_envs"):
        HoverVectorEnv(num_envs=0, insect="dronefly")
    with pytest.raises(ValueError, match="max_episode_steps"):
        HoverVectorEnv(num_envs=1, max_episode_steps=0, insect="dronefly")


def test_the_sb3_adapter_hands_over_final_observations():
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, str(Path(__file__).parents[2] / "envs"))
    from sb3_vec import Sb3VecEnv

    vector = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                          autoreset_mode=AutoresetMode.SAME_STEP, **KWARGS)
    venv = Sb3VecEnv(vector)
    venv.seed(3)
    obs = venv.reset()
    rng = np.random.default_rng(2)
    # a single env beside each sub-env, flown with the same actions, knows the true last
    # observation of every episode (SAME_STEP: the adapter's obs is already the next start)
    singles = [gym.make(ENV_ID, **KWARGS) for _ in range(2)]
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    seen = 0
    for _ in range(30):
        actions = rng.uniform(-1, 1, (2, 7)).astype(np.float32)
        venv.step_async(actions)
        obs, _, dones, infos = venv.step_wait()
        for i, (done, info) in enumerate(zip(dones, infos, strict=True)):
            last, _, terminated, truncated, single_info = singles[i].step(actions[i])
            assert info["wingbeats"] == single_info["wingbeats"]   # per-step infos too
            assert done == (terminated or truncated)
            if done:
                seen += 1
                assert np.array_equal(info["terminal_observation"], last)
                assert not np.array_equal(obs[i], last)
                assert info["TimeLimit.truncated"] == (truncated and not terminated)
                singles[i].reset()
    assert seen > 0
    with pytest.raises(ValueError, match="SAME_STEP"):
        Sb3VecEnv(gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="vector_entry_point"))
    venv.close()


@pytest.mark.slow   # the numpy backend finds the hover orbit 100 times slower
def test_the_numpy_backend_flies_serially_and_bitwise():
    """Python callbacks must not run in rollout threads: on the numpy backend the vector env
    steps its sub-environments one by one, and still matches SyncVectorEnv bitwise."""
    code = ("import gymnasium as gym, numpy as np, mjhover\n"
            "from gymnasium.utils.env_checker import data_equivalence\n"
            "from mjhover.physics.callbacks import REGISTRY\n"
            "kw = dict(num_envs=2, reset_noise_scale=0.05)\n"
            "a = gym.make_vec('mjhover/DroneflyHoverPlanar-v0', "
            "vectorization_mode='vector_entry_point', **kw)\n"
            "b = gym.make_vec('mjhover/DroneflyHoverPlanar-v0', vectorization_mode='sync', **kw)\n"
            "assert not REGISTRY.dispatches_natively()\n"
            "assert data_equivalence(a.reset(seed=2), b.reset(seed=2), exact=True)\n"
            "act = np.full(a.action_space.shape, 0.3, dtype=np.float32)\n"
            "for _ in range(2):\n"
            "    assert data_equivalence(a.step(act), b.step(act), exact=True)\n"
            "print('ok')\n")
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True,
                          text=True, timeout=600,
                          env={**os.environ, "MJHOVER_BACKEND": "numpy"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "ok"


def test_a_diverging_sub_env_ends_as_the_single_env_does():
    """A sub-environment MuJoCo flags mid-batch (a blown-up velocity) is flown again alone:
    its guard ends the episode exactly as the single env's does, and the others fly on
    bitwise as their single envs."""
    n = 3
    envs = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
    singles = [gym.make(ENV_ID) for _ in range(n)]
    envs.reset(seed=11)
    for i, env in enumerate(singles):
        env.reset(seed=11 + i)
    for data in (envs.envs[1].data, singles[1].unwrapped.data):
        data.qvel[:] = 1e12
    zero = np.zeros(envs.action_space.shape, dtype=np.float32)
    got = envs.step(zero)
    want = [env.step(zero[i]) for i, env in enumerate(singles)]
    assert got[2].tolist() == [False, True, False]
    for i in range(n):
        assert np.array_equal(got[0][i], want[i][0], equal_nan=True)
        assert got[2][i] == want[i][2]
        assert np.array_equal(envs.envs[i].data.qpos, singles[i].unwrapped.data.qpos,
                              equal_nan=True)
    envs.close()


def test_order_and_all_or_nothing_actions():
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    zero = np.zeros(envs.action_space.shape, dtype=np.float32)
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(zero)
    envs.reset(seed=0)
    before = [env.data.userdata.copy() for env in envs.envs]
    bad = zero.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        envs.step(bad)
    for env, userdata in zip(envs.envs, before, strict=True):   # nothing was scheduled
        assert np.array_equal(env.data.userdata, userdata)
    envs.close()


# -- issue 20: a reset that raises, complex actions, divergence, bounded sizes

@pytest.mark.parametrize("bad_seeds", [[1, 2, -3], [-3, 1, 2], [1, -3, 2], -3])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_a_reset_that_raises_leaves_what_sync_vector_env_leaves(bad_seeds, mode):
    """After reset(seed=...) raises midway, each sub-environment's episode and step count go
    on as in SyncVectorEnv (those after the failing one keep counting their old episode)."""
    kwargs = {"reset_noise_scale": 0.02, "max_episode_steps": 6}
    ident = "mjhover/DroneflyHoverPlanar-v0"
    native = gym.make_vec(ident, num_envs=3, vectorization_mode="vector_entry_point",
                          autoreset_mode=mode, **kwargs)
    sync = gym.make_vec(ident, num_envs=3, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **kwargs)
    zero = np.zeros(native.action_space.shape, dtype=np.float32)
    runs = []
    for envs in (native, sync):
        envs.reset(seed=0)
        for _ in range(2):
            envs.step(zero)
        with pytest.raises(gym.error.Error, match="Seed"):
            envs.reset(seed=bad_seeds)
        runs.append([envs.step(zero) for _ in range(8)])
    for got, want in zip(*runs, strict=True):
        assert data_equivalence(got, want, exact=True)
    assert any(step[3].any() for step in runs[0])   # a truncation was compared
    native.close()
    sync.close()


def test_complex_actions_are_refused_before_anything_flies():
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    before = [env.data.userdata.copy() for env in envs.envs]
    actions = np.zeros(envs.action_space.shape, dtype=complex)
    actions[1, 0] = 0.2j
    with pytest.raises(ParameterError, match="complex"):
        envs.step(actions)
    for env, userdata in zip(envs.envs, before, strict=True):
        assert np.array_equal(env.data.userdata, userdata)
    envs.close()


def test_a_diverging_sub_env_gives_no_nan_as_sync_vector_env():
    """The step a sub-environment diverges: terminated, a finite reward (the action cost),
    its last finite observation and info['diverged'], bitwise as SyncVectorEnv's over
    gym.make(id); the step after resets it (NEXT_STEP)."""
    native, sync = both(AutoresetMode.NEXT_STEP, n=3)
    assert data_equivalence(native.reset(seed=11), sync.reset(seed=11), exact=True)
    actions = np.full(native.action_space.shape, 0.5, dtype=np.float32)
    last = native.step(actions)
    assert data_equivalence(last, sync.step(actions), exact=True)
    for data in (native.envs[1].data, sync.envs[1].unwrapped.data):
        data.qvel[:] = 1e12
    got, want = native.step(actions), sync.step(actions)
    assert data_equivalence(got, want, exact=True)
    obs, reward, terminated, _, info = got
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    assert np.array_equal(obs[1], last[0][1])
    assert terminated[1] and reward[1] == pytest.approx(-0.01 * 7 * 0.25)
    assert info["diverged"].tolist() == [False, True, False]
    got, want = native.step(actions), sync.step(actions)
    assert data_equivalence(got, want, exact=True) and np.all(np.isfinite(got[0]))
    native.close()
    sync.close()


def test_vector_env_refuses_overrides_that_are_no_mapping_as_the_env_does():
    with pytest.raises(ParameterError, match=r"^spec_overrides: must be a mapping"):
        HoverVectorEnv(num_envs=2, insect="dronefly", spec_overrides="body.mass_mg=150")


@pytest.mark.parametrize("argument, value", [
    ("num_envs", float("nan")), ("num_envs", 10**6), ("num_envs", 2.5),
    ("max_episode_steps", float("inf")), ("max_episode_steps", float("nan")),
])
def test_vector_env_sizes_are_checked_before_any_sub_env_is_made(argument, value):
    from mjhover.physics.native import table_usage

    used = table_usage()[0]
    kwargs = {"num_envs": 1, argument: value}
    with pytest.raises(ParameterError, match=argument) as error:
        HoverVectorEnv(insect="dronefly", body="planar", **kwargs)
    assert "allowed" in str(error.value)
    assert table_usage()[0] == used


def test_the_model_table_limit_applies_only_to_the_compiled_backend(monkeypatch):
    """On the numpy backend no table holds the models: ``num_envs`` beyond the compiled
    table's 256 passes the check (the first sub-environment is then made), and the training
    script's ``--envs`` check (beside its validation envs) uses the same rule."""
    from mjhover.physics import native
    from mjhover.rl import vector_env

    class Made(Exception):
        pass

    def first_sub_env(**kwargs):
        raise Made

    monkeypatch.setattr(native, "library", lambda: None)
    monkeypatch.setattr(vector_env, "HoverEnv", first_sub_env)
    with pytest.raises(Made):
        HoverVectorEnv(num_envs=native.TABLE_CAPACITY + 1)
    assert native.free_slots() is None
    monkeypatch.undo()
    if native.library() is not None:
        free = native.free_slots()
        assert free == native.table_usage()[1] - native.table_usage()[0]
        with pytest.raises(ParameterError, match=r"num_envs: .*allowed \[1, "):
            HoverVectorEnv(num_envs=free + 1)
        with pytest.raises(ParameterError, match=r"envs: .*held back"):
            native.require_table_room("envs", free, reserved=8)


def test_a_refined_grid_flies_bitwise_as_sync_vector_env():
    """The threaded rollouts chain a refined grid's runs as the single env steps them."""
    overrides = {"simulation.steps_per_wingbeat": 200, "simulation.flip_substeps": 8,
                 "simulation.flip_window_wingbeats": 0.04}
    kwargs = {**KWARGS, "spec_overrides": overrides}
    native = gym.make_vec("mjhover/HawkmothHoverPlanar-v0", num_envs=3,
                          vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("mjhover/HawkmothHoverPlanar-v0", num_envs=3,
                        vectorization_mode="sync", **kwargs)
    assert native.unwrapped.envs[0].sim.fine_model is not None
    assert data_equivalence(native.reset(seed=3), sync.reset(seed=3), exact=True)
    rng = np.random.default_rng(1)
    for _ in range(3):
        actions = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        assert data_equivalence(native.step(actions), sync.step(actions), exact=True)
    native.close()
    sync.close()
