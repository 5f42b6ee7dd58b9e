"""Shared fixtures. MuJoCo's callbacks are process-global: every test starts and ends clean."""

from __future__ import annotations

import mujoco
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
