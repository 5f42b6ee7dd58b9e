"""The step grid: refined windows at the wing flips, flown alike by every stepping site."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from mjhover.analysis.averaged import sectioned_trapezoid_weights
from mjhover.analysis.monodromy import finite_difference_monodromy, product_monodromy
from mjhover.analysis.orbit import find_orbit
from mjhover.analysis.periods import run_period, run_periods
from mjhover.analysis.stability import EPS, Options, analyse
from mjhover.analysis.trim import body_fixed_trim
from mjhover.core.errors import SpecError
from mjhover.insect.bodystate import REDUCED
from mjhover.numerics.floquet import exponents
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.grid import RUNS_KEPT, StepGrid
from mjhover.physics.simulator import Simulator
from mjhover.studies.point import analyse_point

REFINED = {"simulation.steps_per_wingbeat": 200, "simulation.flip_substeps": 8,
           "simulation.flip_window_wingbeats": 0.04}


@pytest.fixture(scope="module")
def refined_spec(specs):
    return specs["hawkmoth"].with_values(REFINED)


def test_the_windows_cover_each_flip_and_nothing_else():
    grid = StepGrid.around(200, 8, 0.04, [0.0, 0.5])
    phases = (np.arange(200) + 0.5) / 200   # each outer step's middle
    distance = np.minimum.reduce([np.abs((phases - p + 0.5) % 1 - 0.5) for p in (0, 0.5)])
    # a step is refined exactly when its interval [k, k+1)/N overlaps a window
    assert np.array_equal(grid.refined, distance < 0.04 + 0.5 / 200 - 1e-12)
    assert grid.refined.sum() == 32                  # 8 steps each side of 2 flips
    assert grid.refined[0] and grid.refined[199]     # the window wraps around phase 0
    assert grid.mujoco_steps_per_wingbeat == 200 + 7 * 32
    assert not grid.refined.flags.writeable


@pytest.mark.parametrize("start, count", [(0, 200), (195, 17), (3, 1), (90, 0), (150, 450)])
def test_segments_fly_the_marked_steps_in_order(start, count):
    grid = StepGrid.around(200, 8, 0.04, [0.0, 0.5])
    flown = [refined for refined, n in grid.segments(start, count) for _ in range(n)]
    assert flown == list(grid.refined[(start + np.arange(count)) % 200])
    runs = grid.segments(start, count)
    assert all(a[0] != b[0] for a, b in itertools.pairwise(runs))   # runs joined
    assert grid.segments(start, count) is runs   # worked out once


def test_segments_kept_are_bounded():
    grid = StepGrid.around(200, 8, 0.04, [0.0, 0.5])
    for count in range(RUNS_KEPT + 10):
        grid.segments(count % 200, count)
    assert 0 < len(grid._runs) <= RUNS_KEPT
    assert grid.segments(5, 3) == ((True, 3),)


def test_one_substep_or_no_window_is_the_uniform_grid():
    assert StepGrid.around(200, 1, 0.04, [0.0]).uniform
    assert StepGrid.around(200, 8, 0.0, [0.0]).uniform
    assert StepGrid.around(200, 8, 0.0, [0.0]).segments(7, 50) == ((False, 50),)


def test_the_windows_follow_the_rotation_timing(specs):
    spec = specs["hawkmoth"].with_values({**REFINED, "kinematics.rotation_timing": 0.1})
    grid = StepGrid.of(spec)
    assert np.array_equal(np.flatnonzero(grid.refined),
                          np.flatnonzero(StepGrid.around(200, 8, 0.04, [0.1, 0.6]).refined))


@pytest.mark.parametrize("key, value", [("simulation.flip_substeps", 0),
                                        ("simulation.flip_substeps", 65),
                                        ("simulation.flip_window_wingbeats", -0.01),
                                        ("simulation.flip_window_wingbeats", 0.3)])
def test_a_grid_outside_its_range_is_refused_by_name(specs, key, value):
    with pytest.raises(SpecError, match=key.replace(".", r"\.")):
        specs["hawkmoth"].with_values({key: value})


def test_a_refined_step_is_its_substeps_on_the_fine_model(refined_spec):
    sim = Simulator(refined_spec, "planar")
    assert sim.table_slots == 2
    assert sim.fine_model.opt.timestep == pytest.approx(sim.timestep / 8, rel=1e-15)
    sim.reset({"u": 0.02}, time=sim.timestep * 190)
    by_hand = mujoco.MjData(sim.model)
    mujoco.mj_copyData(by_hand, sim.model, sim.data)
    sim.step(20)   # outer steps 190 .. 209: 192 .. 199 and 0 .. 7 refined, four coarse
    with REGISTRY.installed():
        for k in range(190, 210):
            if sim.grid.refined[k % 200]:
                mujoco.mj_step(sim.fine_model, by_hand, nstep=8)
            else:
                mujoco.mj_step(sim.model, by_hand)
    assert np.array_equal(by_hand.qpos, sim.data.qpos)
    assert np.array_equal(by_hand.qvel, sim.data.qvel)
    assert sim.data.time == pytest.approx(210 * sim.timestep, abs=1e-12)
    sim.close()
    assert not sim.fine_handler.attached


def test_threaded_period_runs_fly_the_grid_as_a_serial_run_does(refined_spec):
    sim = Simulator(refined_spec, "planar")
    kinematics = sim.kinematics()["left"]
    starts = [{"u": 0.01}, {"w": -0.02, "q": 1e-3}]
    serial = [run_period(sim, start, kinematics) for start in starts]
    threaded = run_periods(sim, starts, [kinematics] * 2)
    for one, other in zip(serial, threaded, strict=True):
        assert one.end == other.end
        assert one.mean_theta == pytest.approx(other.mean_theta, rel=1e-12, abs=1e-15)


def test_the_two_monodromy_routes_agree_on_a_refined_grid(refined_spec):
    """The period map's differences and the product of the timesteps' Jacobians (each
    refined step's K substeps together) are independent routes to one matrix."""
    sim = Simulator(refined_spec, "planar")
    orbit = find_orbit(sim, body_fixed_trim(sim))
    n = len(REDUCED["planar"])
    by_period = exponents(finite_difference_monodromy(orbit, EPS)[:n, :n]).exponents
    by_steps = exponents(product_monodromy(orbit)[:n, :n]).exponents
    assert np.allclose(np.sort_complex(by_period), np.sort_complex(by_steps), atol=2e-6)


def growth_rate(spec, offset: float) -> float:
    """Re rho_1,2 (per wingbeat) of the hawkmoth's orbit at wing-root offset ``offset``."""
    record = analyse_point(spec, {"body.wing_root_offset_body_lengths": offset})
    assert record["converged"], record["message"]
    return float(record["floquet"]["modes"]["rho_1"]["exponent"].real)


@pytest.mark.parametrize("offset", [0.2, 0.0, -0.03])
def test_a_refined_grid_converges_near_the_boundary_in_absolute_terms(refined_spec, offset):
    """Near the Neimark-Sacker boundary (l1 = -0.0268), where Re rho_1,2 is near 0: 200 steps
    with the flips' steps in 8 substeps (424 MuJoCo steps a wingbeat) put it within 1e-4 of a
    uniform 3200-step grid, which 400 uniform steps miss by up to 7.9e-4
    (docs/checks.md#27-converged-at-200-steps-what-the-switches-cost)."""
    uniform = refined_spec.with_values({"simulation.steps_per_wingbeat": 3200,
                                        "simulation.flip_substeps": 1})
    assert abs(growth_rate(refined_spec, offset) - growth_rate(uniform, offset)) < 1e-4



def test_the_averaged_model_on_a_refined_grid_is_converged(refined_spec):
    """Sun's averaged model takes cycle means of the held body's loads, a quadrature whose
    integrand has the rotational switch in it: on a refined grid they sample the wingbeat at
    its finest spacing, T / 1600, and the eigenvalues agree with a uniform 3200-phase rule
    within 1e-4 (at 200 uniform phases they are 1.7e-3 off, at 400 5e-4)."""
    uniform = refined_spec.with_values({"simulation.steps_per_wingbeat": 3200,
                                        "simulation.flip_substeps": 1})
    eigenvalues = {"averaged": [], "averaged_along_orbit": []}
    for spec in (refined_spec, uniform):
        report = analyse(spec, Options(checks=False, lateral=False))
        report.orbit.sim.close()
        for key, found in eigenvalues.items():
            found.append(np.sort_complex(np.asarray(getattr(report, key)["eigenvalues"])))
    for key, (refined, reference) in eigenvalues.items():
        assert np.max(np.abs(refined - reference)) < 1e-4, key


def test_the_mean_of_a_sectioned_grid_is_exact_for_smooth_periodic_functions():
    """The refined grid's nodes (uniform sections of T/200 and T/1600) weighted by
    sectioned_trapezoid_weights integrate a smooth periodic function as a uniform rule
    does; the plain trapezoidal rule on the same nodes errs at each section's edge."""
    grid = StepGrid.around(200, 8, 0.04, [0.0, 0.5])
    times = [0.0]
    for refined, count in grid.segments(0, 200):
        step = 1.0 / (200 * (8 if refined else 1))
        times += [times[-1] + step * (i + 1) for i in range(count * (8 if refined else 1))]
    times = np.array(times[:-1])
    f = np.exp(np.sin(2 * np.pi * times)) * np.cos(6 * np.pi * times + 0.3)
    exact = np.mean(np.exp(np.sin(2 * np.pi * (t := np.arange(4096) / 4096)))
                    * np.cos(6 * np.pi * t + 0.3))
    weights = sectioned_trapezoid_weights(times, 1.0)
    assert weights.sum() == pytest.approx(1.0, abs=1e-15)
    spans = np.diff(np.append(times, 1.0))
    plain = 0.5 * (spans + np.roll(spans, 1))
    # measured: 1.4e-8 against 1.9e-5 for the plain rule
    assert 1e3 * abs(weights @ f - exact) < abs(plain @ f - exact)
    assert abs(weights @ f - exact) < 1e-7
    uniform = np.arange(200) / 200
    assert np.allclose(sectioned_trapezoid_weights(uniform, 1.0), 1 / 200, rtol=0, atol=1e-15)
