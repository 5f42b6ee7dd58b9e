"""Every figure mjhover makes has a caption-worthy title and axes labelled with units."""

from __future__ import annotations

import re

import pytest

from mjhover.analysis.stability import Options, analyse
from mjhover.viz import plots

UNIT = re.compile(r"\(.+\)")


@pytest.fixture(scope="module")
def result(specs):
    return analyse(specs["dronefly"], Options(validate=True, checks=False, lateral=False))


def figures(result):
    report = result.to_dict()
    run = result.orbit.period_run
    return {"exponents": plots.exponent_plane_figure(report),
            "orbit": plots.orbit_figure(report, run.samples, run.names),
            "validation": plots.validation_figure(report)}


@pytest.mark.parametrize("name", ["exponents", "orbit", "validation"])
def test_every_axis_has_a_quantity_and_a_unit(result, name):
    fig = figures(result)[name]
    axes = fig.get_axes()
    assert axes
    for ax in axes:
        if ax.get_xlabel() or not ax.get_shared_x_axes().get_siblings(ax)[1:]:
            assert UNIT.search(ax.get_xlabel()), (name, ax.get_xlabel())
        assert UNIT.search(ax.get_ylabel()), (name, ax.get_ylabel())
    bottom = axes[-1]
    assert UNIT.search(bottom.get_xlabel())
    title = (fig.get_suptitle() if hasattr(fig, "get_suptitle") else "") or axes[0].get_title()
    assert len(title) > 20 and result.to_dict()["insect"] in title


def test_the_plot_command_writes_every_figure(tmp_path, capsys):
    from mjhover.cli import main

    assert main(["stability", "dronefly", "--skip-checks", "--no-lateral", "--validate",
                 "--plot", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "dronefly_exponents.png", "dronefly_orbit.png", "dronefly_validation.png"]
