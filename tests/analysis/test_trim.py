"""Body-fixed hover trim: convergence, physical ranges, the dronefly amplitude rule."""

from __future__ import annotations

import numpy as np
import pytest

from mjhover.analysis.trim import body_fixed_trim, cycle_mean
from mjhover.core.errors import ConvergenceError
from mjhover.physics.simulator import Simulator
from mjhover.spec import BUILTIN_INSECTS


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_trim_converges_to_physical_angles(trims, name):
    result = trims[name]
    assert result.success
    assert result.max_residual < 1e-10
    k = result.kinematics
    for alpha in (k.alpha_down, k.alpha_up):
        assert 10 < np.degrees(alpha) < 60
    # the wing lift acts behind the hinge to balance the CoM below and behind it
    assert np.degrees(k.mean_stroke) < 0


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_trimmed_force_balance_holds_per_wing(specs, trims, name):
    """Each wing carries half the weight; the balance does not hinge on the quadrature."""
    spec = specs[name]
    fine = Simulator(spec.with_values({"simulation.steps_per_wingbeat": 1600}))
    mean = cycle_mean(fine, trims[name].kinematics)
    for force in mean.per_wing_force.values():
        assert force[2] / (fine.weight / 2) == pytest.approx(1.0, abs=2e-3)
        assert abs(force[0]) / fine.weight < 2e-3


def test_dronefly_stroke_amplitude_follows_the_rule(specs):
    """Smallest Phi >= 107 deg whose trim has max(alpha) <= 40 deg
    (docs/reference-model.md#8-dronefly-stroke-amplitude)."""
    spec = specs["dronefly"]
    amplitude = spec.kinematics.stroke_amplitude_deg
    assert amplitude >= 107
    at = body_fixed_trim(spec).kinematics
    assert 39.99 <= np.degrees(max(at.alpha_down, at.alpha_up)) <= 40.0
    below = body_fixed_trim(spec.with_values({"kinematics.stroke_amplitude_deg": amplitude - 0.01}))
    assert np.degrees(max(below.kinematics.alpha_down, below.kinematics.alpha_up)) > 40.0
    with pytest.raises(ConvergenceError) as err:   # 107 deg cannot lift the dronefly
        body_fixed_trim(spec.with_values({"kinematics.stroke_amplitude_deg": 107.0}))
    assert err.value.residual > 1e-3


def test_trim_failure_reports_its_residual(specs):
    heavy = specs["hawkmoth"].with_values({"body.mass_mg": 6000.0})
    with pytest.raises(ConvergenceError, match="residual"):
        body_fixed_trim(heavy)
    result = body_fixed_trim(heavy, raise_on_failure=False)
    assert not result.success and result.max_residual > 1e-3
