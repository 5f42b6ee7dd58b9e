"""Reliability, class 1: threads never change anyone's physics.

Compiling a model used to remove MuJoCo's process-global callbacks for a moment, so a thread
stepping at that moment flew without air loads or wing drive. Any number of threads creating,
stepping and destroying models must give bitwise the trajectories of the same work done
serially.
"""

from __future__ import annotations

import gc
import threading
import time

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from mjhover.analysis.flight import simulate
from mjhover.core.errors import MjhoverError
from mjhover.insect.model import model_xml
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator

ACTIONS = np.linspace(-0.4, 0.4, 7)


def env_trajectory(seed: int) -> np.ndarray:
    env = gym.make("mjhover/HawkmothHover-v0")
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for k in range(6):
        obs, *_ = env.step(np.roll(ACTIONS, k))
        rows.append(obs)
    env.close()
    return np.array(rows)


def simulator_trajectory(spec) -> np.ndarray:
    sim = Simulator(spec, "planar")
    flight = simulate(sim, 3, perturb={"u": 0.01}, samples_per_wingbeat=10)
    return np.column_stack(list(flight.columns.values()))


def test_threads_creating_stepping_and_destroying_models_fly_the_serial_trajectories(specs):
    """4 threads for 20 s, each building, flying and dropping envs and simulators in turn."""
    work = [("env", 0), ("env", 1), ("sim", "dronefly"), ("sim", "hawkmoth")]

    def run(job):
        kind, arg = job
        return env_trajectory(arg) if kind == "env" else simulator_trajectory(specs[arg])

    serial = {job: run(job) for job in work}
    deadline = time.monotonic() + 20.0
    flown, wrong, errors = [], [], []

    def worker(index: int) -> None:
        k = index
        try:
            while time.monotonic() < deadline:
                job = work[k % len(work)]
                got = run(job)
                flown.append(job)
                if not np.array_equal(got, serial[job]):
                    wrong.append(job)
                k += 1
                if k % 3 == 0:
                    gc.collect()   # free models while the other threads step
        except Exception as exc:   # reported below, with the thread's other failures
            errors.append(repr(exc))

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert len(flown) >= 8, "each thread flew something"
    assert not wrong, f"{len(wrong)} of {len(flown)} trajectories differ from the serial ones"


def test_compiling_leaves_a_stepping_threads_callbacks_in_place(specs):
    """With the compiled dispatchers installed, a compile in another thread does not touch
    them (it used to set them to None for the duration)."""
    sim = Simulator(specs["dronefly"])
    xml = model_xml(specs["hawkmoth"], "planar")
    seen = []
    with REGISTRY.installed():
        before = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_control())
        stop = threading.Event()

        def watch() -> None:
            while not stop.is_set():
                seen.append((mujoco.get_mjcb_passive(), mujoco.get_mjcb_control()) == before)

        watcher = threading.Thread(target=watch)
        watcher.start()
        for _ in range(5):
            REGISTRY.compile(xml)   # a compile each time (compile_xml would copy a kept one)
        stop.set()
        watcher.join()
        sim.step(10)
    assert seen and all(seen)


def test_a_compile_under_python_callbacks_waits_for_other_steppers(specs):
    """Python dispatchers (numpy backend): MuJoCo cannot compile under them, so the compile
    waits until no other thread steps, and only then removes them for a moment."""
    sim = Simulator(specs["dronefly"], backend="numpy")
    xml = model_xml(specs["dronefly"], "planar")
    inside, leave, done = threading.Event(), threading.Event(), []

    def stepper() -> None:
        with REGISTRY.installed():
            inside.set()
            sim.step(2)
            leave.wait(timeout=30)
            done.append("stepper")

    t = threading.Thread(target=stepper)
    t.start()
    inside.wait(timeout=30)
    compiler = threading.Thread(target=lambda: (REGISTRY.compile(xml), done.append("compile")))
    compiler.start()
    time.sleep(0.3)
    assert done == []                    # the compile is waiting for the stepper
    leave.set()
    t.join()
    compiler.join()
    assert done == ["stepper", "compile"]


def test_a_compile_inside_a_block_that_would_deadlock_is_refused(specs):
    sim = Simulator(specs["dronefly"], backend="numpy")
    xml = model_xml(specs["dronefly"], "planar")
    inside, leave = threading.Event(), threading.Event()

    def stepper() -> None:
        with REGISTRY.installed():
            inside.set()
            leave.wait(timeout=30)

    t = threading.Thread(target=stepper)
    t.start()
    inside.wait(timeout=30)
    try:
        with REGISTRY.installed(), pytest.raises(MjhoverError, match="compile before"):
            REGISTRY.compile(xml)
    finally:
        leave.set()
        t.join()
    sim.step(1)
