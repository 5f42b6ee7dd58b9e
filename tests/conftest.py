"""Shared fixtures. MuJoCo's callbacks are process-global: every test starts and ends clean."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjhover.analysis.trim import body_fixed_trim
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator
from mjhover.spec import BUILTIN_INSECTS, load_spec


@pytest.fixture(autouse=True)
def clean_callbacks():
    mujoco.set_mjcb_passive(None)
    mujoco.set_mjcb_control(None)
    yield
    assert not REGISTRY.is_installed, "a test left the mjhover callbacks installed"
    assert mujoco.get_mjcb_passive() is None and mujoco.get_mjcb_control() is None
    mujoco.set_mjcb_passive(None)
    mujoco.set_mjcb_control(None)


@pytest.fixture(scope="session")
def specs():
    return {name: load_spec(name) for name in BUILTIN_INSECTS}


@pytest.fixture(scope="session")
def trims(specs):
    """Body-fixed trims of the built-in insects (computed once per session)."""
    return {name: body_fixed_trim(Simulator(spec)) for name, spec in specs.items()}


@pytest.fixture
def dm_control_flown(tmp_path):
    """A function (spec, key, value) -> (dm_control environment, its last time step): the
    planar dm_control environment of ``spec``'s file with ``[aero] key = value`` added (an
    assumption tag), reset and stepped three times with zero actions."""
    from mjhover.rl import dmc

    def fly(spec, key: str, value: str):
        path = tmp_path / f"{spec.name}_{key}_{value}.toml"
        lines = Path(spec.path).read_text().splitlines()
        lines.insert(lines.index("[aero]") + 1,
                     f'{key} = {{ value = "{value}", tag = "A", source = "test" }}')
        path.write_text("\n".join(lines) + "\n")
        env = dmc.load(str(path), body="planar", time_limit_wingbeats=3)
        env.reset()
        for _ in range(3):
            step = env.step(np.zeros(env.action_spec().shape))
        return env, step

    return fly
