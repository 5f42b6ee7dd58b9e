"""Threaded rollouts and mujoco.batch with the compiled callbacks (no Python in the step)."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from mjhover.physics import native
from mjhover.physics.simulator import Simulator

pytestmark = pytest.mark.skipif(native.library() is None,
                                reason=f"compiled backend not built: {native.unavailable_reason()}")


@pytest.fixture(autouse=True)
def only_compiled_handlers():
    gc.collect()   # numpy simulators of earlier modules would force Python dispatch
    yield


def test_threaded_rollout_is_bitwise_serial(specs, trims):
    from mjhover.analysis.periods import run_period, run_periods

    sim = Simulator(specs["hawkmoth"], "free", backend="c")
    kin = trims["hawkmoth"].kinematics
    starts = [{"u": 0.01 * i, "q": 1e-4 * i, "p": 1e-4 * i} for i in range(6)]
    batched = run_periods(sim, starts, [kin] * len(starts))
    for start, run in zip(starts, batched, strict=True):
        serial = run_period(sim, start, kin)
        assert serial.end == run.end
        assert serial.mean_theta == pytest.approx(run.mean_theta, rel=1e-12, abs=1e-15)


def test_mujoco_batch_runs_the_compiled_callbacks(specs, trims):
    """mujoco.batch refuses Python callbacks; the compiled ones step it like a serial loop.

    The compiled callbacks find a model by its address, so the batch must run on the
    registered MjModel itself (set_models), not on an expanded copy."""
    import mujoco.batch

    from mjhover.physics.callbacks import REGISTRY

    sim = Simulator(specs["dronefly"], "free", backend="c")
    sim.set_kinematics(trims["dronefly"].kinematics)
    sim.reset({"u": 0.05})
    with REGISTRY.installed():
        batch = mujoco.batch.Batch(sim.model, nsim=3, nthread=2)
        batch.set_models([sim.model] * 3)   # the registered model: the C table keys on it
        qpos = batch.bind("qpos")
        qvel = batch.bind("qvel")
        userdata = batch.bind("userdata")
        qpos[:] = sim.data.qpos
        qvel[:] = sim.data.qvel
        userdata[:] = sim.data.userdata
        for _ in range(20):
            batch.step()
        sim.step(20)
        assert np.array_equal(np.asarray(qpos)[0], sim.data.qpos)
        assert np.array_equal(np.asarray(qpos)[2], sim.data.qpos)


def test_rollouts_fall_back_to_serial_when_python_would_run(specs, trims):
    """A numpy handler alive in the process forces Python dispatch: no threads then."""
    from mjhover.analysis.periods import run_period, run_periods
    from mjhover.physics.callbacks import REGISTRY

    fast = Simulator(specs["dronefly"], backend="c")
    assert REGISTRY.dispatches_natively()
    slow = Simulator(specs["dronefly"], backend="numpy")
    assert not REGISTRY.dispatches_natively()
    kin = trims["dronefly"].kinematics
    runs = run_periods(fast, [{"u": 0.01}, {"q": 1e-4}], [kin, kin])
    assert runs[0].end == run_period(fast, {"u": 0.01}, kin).end
    del slow
    gc.collect()
    assert REGISTRY.dispatches_natively()


def test_a_blown_up_period_is_reported_not_finite(specs, trims):
    """MuJoCo silently resets a state that blows up; the period maps must not pass it on."""
    from mjhover.analysis.periods import run_period, run_periods

    sim = Simulator(specs["dronefly"], backend="c")
    kin = trims["dronefly"].kinematics
    wild = {"u": 1e9, "q": 1e6}
    for run in (run_period(sim, wild, kin), run_periods(sim, [wild, {"u": 0.0}], [kin, kin])[0]):
        assert all(np.isnan(v) for v in run.end.values())
    fine = run_periods(sim, [wild, {"u": 0.0}], [kin, kin])[1]
    assert np.isfinite(fine.end["u"])
