"""mjhover benchmarks: every figure measured in one run, on this machine.

    python benchmarks/bench.py [--json] [--repeats N]

Prints the step cost of a bare ``mj_step`` of the insect model (no callbacks), the same step
with the numpy and the compiled aerodynamics, their ratio (and the hawkmoth's with every
air-load state on, ``hawkmoth_richest_aero_step``); the wall time of the stability analysis
(trim, orbit, Floquet and both averaged models, no validation) per built-in insect, the same
with every air-load state over quasi-steady (``stability_richest_aero_over_qs``), and of the
whole of ``mjhover stability`` (``stability_full_s``); the wall time per point of a
hawkmoth continuation (``continuation_s_per_point``), of the hawkmoth branch from the command
line (``continuation_cli``: ``mjhover continue`` in a fresh process, start-up included) and of
a small hawkmoth sweep on all cores (``sweep_s_per_point``); the
environment's simulated wingbeats per second beside its physical limit, one compiled-aero step
of this run per MuJoCo timestep (``env_limit_wingbeats_per_s``, and the bare step's limit
``env_bare_limit_wingbeats_per_s``); the native vector environment's, for N = 1, 2, 8
and 32 sub-environments, with its speed-up over the single environment
(``vector_env_wingbeats_per_s``); and Gymnasium's Hopper-v5 steps per second as
an outside anchor when gymnasium's MuJoCo environments are importable.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
from mujoco import rollout
from tqdm import tqdm

from mjhover.analysis.stability import Options, analyse
from mjhover.analysis.trim import body_fixed_trim
from mjhover.cli import bounded
from mjhover.core.cpus import threads
from mjhover.physics import native
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.grid import StepGrid
from mjhover.physics.simulator import Simulator
from mjhover.rl.registration import IDS, env_id
from mjhover.spec import BUILTIN_INSECTS, load_spec
from mjhover.studies.continuation import continue_orbit
from mjhover.studies.sweep import run_sweep

#: the insects with Gymnasium environments (not every built-in has one)
ENV_INSECTS = tuple(dict.fromkeys(kwargs["insect"] for kwargs in IDS.values()))


def median_time(fn, repeats: int) -> float:
    """Median of ``repeats`` timings of fn() (seconds)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def interleaved_minimum(first, second, repeats: int) -> tuple[float, float]:
    """Fastest of ``repeats`` timings (seconds) of each of two functions, run alternately, so
    that both see the same machine: on a shared virtual machine the minimum is the steadiest
    estimate of what the code itself costs, and alternating keeps drifts out of the ratio."""
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for fn, out in ((first, times[0]), (second, times[1])):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
    return min(times[0]), min(times[1])


def step_costs(name: str, steps: int, repeats: int,
               overrides: dict | None = None) -> dict[str, float | None]:
    """Microseconds per RK4 step of the free-body model: bare, numpy and compiled aero
    (``overrides``: spec values changed, such as an air-load model).

    Every variant steps from the same recorded states of one hover wingbeat, one step from
    each, so the bare step is timed on physical states too: run on its own, an undriven wing
    would flail and the bare model blow up. The bare and compiled steps run in C, as one
    ``mujoco.rollout`` over those states (no Python between steps), alternately, and the
    fastest of each counts; the numpy step, whose callbacks are Python, from a Python loop.
    """
    spec = load_spec(name).with_values(overrides or {})
    kin = body_fixed_trim(Simulator(spec)).kinematics
    out: dict[str, float | None] = {"c_aero_step_us": None}
    for backend in ("numpy", "c"):
        if backend == "c" and native.library() is None:
            continue
        out.update(_backend_step_costs(spec, kin, backend, steps, repeats))
        gc.collect()   # frees the model: a numpy handler left registered forces Python dispatch
    if out["c_aero_step_us"] is not None:
        out["c_over_bare"] = out["c_aero_step_us"] / out["bare_step_us"]
        out["numpy_over_c"] = out["numpy_aero_step_us"] / out["c_aero_step_us"]
    return out


def _backend_step_costs(spec, kin, backend: str, steps: int, repeats: int) -> dict[str, float]:
    sim = Simulator(spec, "free", backend=backend)
    sim.set_kinematics(kin)
    sim.reset()
    m, d = sim.model, sim.data
    flags = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states = np.zeros((steps, mujoco.mj_stateSize(m, flags)))
    with REGISTRY.installed():
        for row in states:
            mujoco.mj_getState(m, d, row, flags)
            mujoco.mj_step(m, d)
    if backend == "numpy":
        few = states[:max(10, steps // 10)]

        def run_numpy() -> None:
            with REGISTRY.installed():
                for row in few:
                    mujoco.mj_setState(m, d, row, flags)
                    mujoco.mj_step(m, d)

        return {"numpy_aero_step_us": median_time(run_numpy, repeats) / len(few) * 1e6}
    if not REGISTRY.dispatches_natively():
        raise RuntimeError("a numpy handler is still registered: the compiled step would be "
                           "timed through Python dispatch")

    def run_c(installed: bool) -> None:
        with REGISTRY.installed() if installed else contextlib.nullcontext():
            rollout.rollout(m, d, states, nstep=1)

    on, off = interleaved_minimum(lambda: run_c(True), lambda: run_c(False), 40 * repeats)
    return {"c_aero_step_us": on / steps * 1e6, "bare_step_us": off / steps * 1e6}


def stability_seconds(name: str, repeats: int) -> float:
    spec = load_spec(name)
    options = Options(validate=False, checks=False, lateral=False)
    analyse(spec, options)   # warm-up: imports, thread pools
    return median_time(lambda: analyse(spec, options), repeats)


#: the richest air-load model: every stateful ingredient on (docs/stateful-aero.md)
RICHEST_AERO = {"aero.inflow": "momentum", "aero.circulation": "wagner"}


def stateful_aero_cost(name: str, repeats: int) -> dict[str, float]:
    """The stability analysis of :func:`stability_seconds` with the richest air-load model
    over the quasi-steady one, both timed alternately in this run (fastest of ``repeats``
    each): as run (``ratio``; the product-of-Jacobians cross-check covers the body state
    only, so it is left out with the air-load states), with that cross-check left out of
    both (``ratio_same_checks``), and of the whole of ``mjhover stability`` (``ratio_full``:
    the eps sweep, the timestep-halved rerun and the 6-DoF lateral analysis included, as
    :func:`full_stability_seconds`)."""
    qs, rich = load_spec(name), load_spec(name).with_values(RICHEST_AERO)
    out = {}
    for key, options in (("ratio", Options(validate=False, checks=False, lateral=False)),
                         ("ratio_same_checks", Options(validate=False, checks=False,
                                                       lateral=False, cross_check=False)),
                         ("ratio_full", Options())):
        analyse(qs, options), analyse(rich, options)   # warm-up
        first, second = interleaved_minimum(lambda o=options: analyse(qs, o),
                                            lambda o=options: analyse(rich, o), repeats)
        out[key] = second / first
    return out


def full_stability_seconds(name: str, repeats: int) -> float:
    """Wall time of what ``mjhover stability INSECT`` computes (the eps sweep, the
    timestep-halved rerun, the derivative budget and the 6-DoF lateral exponents included)."""
    spec = load_spec(name)
    analyse(spec)
    return median_time(lambda: analyse(spec), repeats)


def continuation_seconds_per_point(name: str, repeats: int) -> tuple[float, int]:
    """Wall time per point of a planar continuation of the hawkmoth's wing-root offset from
    0.2 to 0 body lengths (events not located), and its number of points."""
    spec = load_spec(name)
    key = "body.wing_root_offset_body_lengths"
    points = []

    def run() -> None:
        result = continue_orbit(spec, key, 0.2, 0.0, step=0.004, locate=False)
        if not result.success:
            raise RuntimeError(f"the benchmark continuation failed: {result.message}")
        points.append(len(result.records))

    return median_time(run, repeats) / points[-1], points[-1]


#: the branch ``continuation_cli`` runs: issue 21's hawkmoth command, its points capped
CLI_BRANCH = ("hawkmoth", "--param", "body.wing_root_offset_body_lengths=0.2:-0.1",
              "--step", "0.003", "--max-points", "100")


def continuation_cli_seconds() -> dict[str, float | int]:
    """Wall time of ``mjhover continue`` (:data:`CLI_BRANCH`) as a user runs it, interpreter
    start-up and the written files included, and its number of points (one run)."""
    command = shutil.which("mjhover", path=os.path.dirname(sys.executable)) or "mjhover"
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        run = subprocess.run([command, "continue", *CLI_BRANCH, "--out", folder],
                             capture_output=True, text=True)
        if run.returncode:
            raise RuntimeError(f"the benchmark's mjhover continue failed: {run.stderr.strip()}")
        seconds = time.perf_counter() - t0
        with open(os.path.join(folder, "points.jsonl"), encoding="utf-8") as points_file:
            points = sum(1 for line in points_file if line.strip())
    return {"seconds": seconds, "points": points, "s_per_point": seconds / points}


def env_limits(result: dict) -> tuple[dict[str, float], dict[str, float]]:
    """The wingbeats per second a bare loop of this run's measured steps would fly, per env
    insect: compiled-aero step and bare step, times the MuJoCo steps of the spec's step grid
    per wingbeat (a refined grid's substeps counted)."""
    costs = {"hawkmoth": result, "dronefly": result["dronefly_step"]}
    aero, bare = {}, {}
    for name in ENV_INSECTS:
        steps = StepGrid.of(load_spec(name)).mujoco_steps_per_wingbeat
        if costs[name].get("c_aero_step_us"):
            aero[name] = 1e6 / (costs[name]["c_aero_step_us"] * steps)
        bare[name] = 1e6 / (costs[name]["bare_step_us"] * steps)
    return aero, bare


def sweep_seconds_per_point(name: str, repeats: int) -> float:
    """Wall time per point of a planar sweep on all cores: four points per core, the wingbeat
    frequency within 1 % of the insect's, on the local pool of one worker per core (one
    rollout thread each; the workers' start-up, about a second, included), each run into a
    fresh folder; the median of ``repeats`` runs."""
    spec = load_spec(name)
    n = 4 * threads()
    key = "kinematics.frequency_hz"
    points = [{key: float(f)} for f in np.linspace(0.99, 1.01, n) * spec.kinematics.frequency_hz]

    def run() -> None:
        with tempfile.TemporaryDirectory() as folder:
            result = run_sweep(spec, (key,), points, folder)
        if not result.success:
            raise RuntimeError(f"the benchmark sweep failed: {result.message}")

    return median_time(run, repeats) / n


def env_wingbeats_per_s(name: str, wingbeats: int, blocks: int = 3) -> float | None:
    """Simulated wingbeats per second of the Gymnasium env in this process, zero action: the
    fastest of ``blocks`` runs of ``wingbeats`` env steps (after one warm-up step)."""
    try:
        import gymnasium as gym

        import mjhover  # noqa: F401  (registers the ids)
    except ImportError:
        return None
    env = gym.make(f"mjhover/{name.capitalize()}Hover-v0")
    env.reset(seed=0)
    action = env.action_space.sample() * 0
    env.step(action)
    per_step = env.unwrapped.wingbeats_per_step
    best = 0.0
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(wingbeats):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        best = max(best, wingbeats * per_step / (time.perf_counter() - t0))
    env.close()
    return best


VECTOR_SIZES = (1, 2, 8, 32)


def vector_env_wingbeats_per_s(name: str, repeats: int, wingbeats: int = 64
                               ) -> dict[str, float] | None:
    """Simulated wingbeats per second of the native vector env (``make_vec``, vector entry
    point, ``num_envs`` N) for each N in VECTOR_SIZES, and its speed-up over the single env
    (``gym.make``): zero action, reset noise 0.02, episodes ending and resetting as they do.
    Each N is timed alternately with the single env (``interleaved_minimum``, at least
    ``wingbeats`` wingbeats a block), so the ratio compares like with like."""
    try:
        import gymnasium as gym

        import mjhover  # noqa: F401  (registers the ids)
    except ImportError:
        return None
    ident = env_id(name)
    single = gym.make(ident, reset_noise_scale=0.02)
    single.reset(seed=0)
    action = np.zeros(single.action_space.shape, dtype=np.float32)

    def single_block() -> None:
        for _ in range(wingbeats):
            _, _, terminated, truncated, _ = single.step(action)
            if terminated or truncated:
                single.reset()

    result: dict[str, float] = {}
    for n in VECTOR_SIZES:
        # SAME_STEP: every step flies all n (NEXT_STEP would count reset-only steps)
        envs = gym.make_vec(ident, num_envs=n, vectorization_mode="vector_entry_point",
                            reset_noise_scale=0.02,
                            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        envs.reset(seed=0)
        actions = np.zeros(envs.action_space.shape, dtype=np.float32)
        envs.step(actions)
        steps = max(1, -(-wingbeats // n))

        def vector_block(envs=envs, actions=actions, steps=steps) -> None:
            for _ in range(steps):
                envs.step(actions)

        t_single, t_vector = interleaved_minimum(single_block, vector_block, repeats)
        envs.close()
        result[f"N={n}"] = round(steps * n / t_vector, 1)
        result[f"speedup_N={n}"] = round((steps * n / t_vector) / (wingbeats / t_single), 3)
        result[f"single_env_beside_N={n}"] = round(wingbeats / t_single, 1)
    single.close()
    return result


def hopper_steps_per_s(steps: int) -> float | None:
    try:
        import gymnasium as gym

        env = gym.make("Hopper-v5")
    except Exception:   # gymnasium's MuJoCo envs not importable here
        return None
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


REPEATS = bounded(int, 1, 1000)   # timings per case (their median is reported)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.error = lambda message: parser.exit(2, f"bench.py: error: {message}\n")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--repeats", type=REPEATS, default=5, help=REPEATS.allowed)
    args = parser.parse_args(argv)
    result = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "python": sys.version.split()[0],
                    "mujoco": mujoco.__version__},
        "backend": native.backend_name(),
        "instruction_set": native.instruction_set(),
    }
    sections = [
        ("step costs, hawkmoth", lambda: result.update(step_costs("hawkmoth", 200,
                                                                   4 * args.repeats))),
        ("step costs, dronefly", lambda: result.__setitem__(
            "dronefly_step", step_costs("dronefly", 200, 4 * args.repeats))),
        ("step costs, hawkmoth with every air-load state", lambda: result.__setitem__(
            "hawkmoth_richest_aero_step", step_costs("hawkmoth", 200, 4 * args.repeats,
                                                     RICHEST_AERO))),
        ("stability analyses", lambda: result.__setitem__(
            "stability_s", {n: stability_seconds(n, args.repeats) for n in BUILTIN_INSECTS})),
        ("stability analyses, richest air loads over QS", lambda: result.__setitem__(
            "stability_richest_aero_over_qs", {n: stateful_aero_cost(n, args.repeats)
                                               for n in BUILTIN_INSECTS})),
        ("full stability analyses", lambda: result.__setitem__(
            "stability_full_s", {n: full_stability_seconds(n, args.repeats)
                                 for n in BUILTIN_INSECTS})),
        ("continuation, hawkmoth", lambda: result.update(zip(
            ("continuation_s_per_point", "continuation_points"),
            continuation_seconds_per_point("hawkmoth", max(1, args.repeats // 2)),
            strict=True))),
        ("continuation from the command line, hawkmoth", lambda: result.__setitem__(
            "continuation_cli", continuation_cli_seconds())),
        ("sweep, hawkmoth", lambda: result.__setitem__(
            "sweep_s_per_point", sweep_seconds_per_point("hawkmoth", args.repeats))),
        ("environment wingbeats", lambda: result.__setitem__(
            "env_wingbeats_per_s", {n: env_wingbeats_per_s(n, 100) for n in ENV_INSECTS})),
        ("environment limits", lambda: result.update(zip(
            ("env_limit_wingbeats_per_s", "env_bare_limit_wingbeats_per_s"),
            env_limits(result), strict=True))),
        ("vector environment wingbeats", lambda: result.__setitem__(
            "vector_env_wingbeats_per_s", {n: vector_env_wingbeats_per_s(n, args.repeats)
                                           for n in ENV_INSECTS})),
        ("Hopper-v5 anchor", lambda: result.__setitem__("hopper_v5_steps_per_s",
                                                        hopper_steps_per_s(5000))),
    ]
    # progress on stderr, on a terminal only; the figures are measured between the updates
    with tqdm(sections, desc="bench", unit="section", leave=False, disable=None) as bar:
        for name, run in bar:
            bar.set_postfix_str(name)
            run()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key:>24}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
