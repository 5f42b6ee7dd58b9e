"""Spec files: built-ins load with provenance; every kind of bad input names its field."""

from __future__ import annotations

import math
import tomllib

import pytest

from mjhover.core.errors import SpecError
from mjhover.spec import BUILTIN_INSECTS, load_spec, resolve_insect, spec_from_dict


def raw(name: str) -> dict:
    return tomllib.loads(resolve_insect(name).read_text())


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_builtin_specs_load_with_a_source_for_every_value(name):
    spec = load_spec(name)
    data = raw(name)
    for section, table in data.items():
        if section == "insect":
            continue
        for key in table:
            source = spec.sources.get(f"{section}.{key}")
            assert source is not None, f"{section}.{key} carries no tag"
            assert source.source, f"{section}.{key} carries no source or reason"


def test_reference_model_choices_are_pinned(specs):
    """docs/reference-model.md#7-pinned-choices-of-the-built-in-insects pins these for the
    built-in insects."""
    for spec in specs.values():
        # horizontal, except the bumblebee's, tilted as Sun & Xiong's
        assert spec.kinematics.stroke_plane_angle_deg == (6.0 if spec.name == "bumblebee"
                                                          else 0.0)
        assert spec.kinematics.rotation_fraction == 0.25
        assert spec.kinematics.rotation_timing == 0.0
        assert spec.wing.n_strips == 20
        assert spec.wing.mass_centre_over_R == 0.38
        assert spec.wing.pitch_axis_chord == 0.25
        assert spec.aero.centre_of_pressure_chord == 0.30
        assert spec.aero.added_mass == "body_fixed"
        assert spec.aero.lift_sign_eps == 0.05
        assert spec.aero.rotation_sign_eps_over_U == 0.01
    hawk, drone = specs["hawkmoth"], specs["dronefly"]
    assert hawk.aero.coefficients == "berman_wang_hawkmoth"
    assert drone.aero.coefficients == "dickinson1999"
    assert specs["bumblebee"].aero.coefficients == "berman_wang_bumblebee"
    assert specs["fruitfly"].aero.coefficients == "dickinson1999"
    assert math.isclose(drone.body.length_mm, 1.29 * drone.wing.length_mm, rel_tol=1e-9)
    assert math.isclose(drone.body.diameter_mm, 0.35 * drone.body.length_mm, rel_tol=1e-9)
    assert math.isclose(drone.body.wing_root_separation_mm, 0.33 * drone.body.length_mm,
                        rel_tol=1e-9)
    assert (hawk.body.length_mm, hawk.body.diameter_mm) == (45.0, 10.0)
    assert hawk.body.wing_root_offset_body_lengths == 0.2
    assert drone.body.wing_root_offset_body_lengths == 0.13


def test_assumed_values_are_tagged_and_listed_in_the_readme(specs):
    readme = (resolve_insect("hawkmoth").parents[1] / "README.md")
    if not readme.exists():
        pytest.skip("README.md is not beside an installed package")
    text = readme.read_text()
    for spec in specs.values():
        for key in spec.assumptions():
            assert f"`{key}`" in text, f"assumed {spec.name} {key} missing from README table"


def broken(change, name="hawkmoth"):
    data = raw(name)
    change(data)
    return data


@pytest.mark.parametrize(
    ("change", "field", "hint"),
    [
        (lambda d: d["body"].update(extra_mg=1.0), "body.extra_mg", "allowed keys"),
        (lambda d: d.update(tail={}), "tail", "unknown section"),
        (lambda d: d["wing"].pop("mass_mg"), "wing.mass_mg", "missing"),
        (lambda d: d.pop("aero"), "[aero]", "missing section"),
        (lambda d: d["body"].update(mass_mg=0.0), "body.mass_mg", "[0.0001, 100000]"),
        (lambda d: d["body"].update(mass_mg=-5.0), "body.mass_mg", "[0.0001, 100000]"),
        (lambda d: d["wing"].update(length_mm=0), "wing.length_mm", "[0.05, 300]"),
        (lambda d: d["body"].update(length_mm=-1.0), "body.length_mm", "[0.05, 500]"),
        (lambda d: d["wing"].update(mass_mg=1000.0), "wing.mass_mg", "heavier than the body"),
        (lambda d: d["kinematics"].update(stroke_amplitude_deg=0.0),
         "kinematics.stroke_amplitude_deg", "[10, 180]"),
        (lambda d: d["kinematics"].update(stroke_amplitude_deg=181.0),
         "kinematics.stroke_amplitude_deg", "[10, 180]"),
        (lambda d: d["wing"].update(r2_over_R=0.0), "wing.r2_over_R", "[0.3, 0.78]"),
        (lambda d: d["wing"].update(r2_over_R=1.0), "wing.r2_over_R", "[0.3, 0.78]"),
        (lambda d: d["kinematics"].update(frequency_hz=0.0), "kinematics.frequency_hz",
         "[0.5, 5000]"),
        (lambda d: d["kinematics"].update(frequency_hz=-26.0), "kinematics.frequency_hz",
         "[0.5"),
        (lambda d: d["body"].update(mass_mg=math.nan), "body.mass_mg", "finite"),
        (lambda d: d["wing"].update(length_mm=math.inf), "wing.length_mm", "finite"),
        (lambda d: d["aero"].update(coefficients="xfoil"), "aero.coefficients", "dickinson1999"),
        (lambda d: d["body"].update(mass_mg="heavy"), "body.mass_mg", "number"),
        (lambda d: d["wing"].update(n_strips=2.5), "wing.n_strips", "integer"),
        (lambda d: d["aero"].update(lift_sign_eps=1e-320), "aero.lift_sign_eps", "[1e-06, 1]"),
        (lambda d: d["body"].update(mass_mg={"value": 1.0, "tag": "guess"}), "body.mass_mg.tag",
         "one of"),
    ],
)
def test_invalid_specs_name_the_field_and_the_allowed_range(change, field, hint):
    with pytest.raises(SpecError) as err:
        spec_from_dict(broken(change))
    message = str(err.value)
    assert field in message
    assert hint in message


def test_impossible_planform_is_rejected():
    data = broken(lambda d: d["wing"].update(r1_over_R=0.6, r2_over_R=0.55))
    with pytest.raises(SpecError, match=r"wing\.r2_over_R"):
        spec_from_dict(data)


def test_files_and_names(tmp_path):
    with pytest.raises(SpecError, match="unknown insect 'bumblefly'"):
        load_spec("bumblefly")
    with pytest.raises(SpecError, match="spec file not found"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[body\nmass_mg = 3")
    with pytest.raises(SpecError, match="malformed TOML"):
        load_spec(bad)
    good = tmp_path / "moth.toml"
    good.write_text(resolve_insect("hawkmoth").read_text())
    assert load_spec(good) == load_spec("hawkmoth")


def test_with_values_revalidates(specs):
    spec = specs["hawkmoth"].with_values({"kinematics.stroke_amplitude_deg": 110.0})
    assert spec.kinematics.stroke_amplitude_deg == 110.0
    with pytest.raises(SpecError, match=r"kinematics.stroke_amplitude_deg.*\[10, 180\]"):
        specs["hawkmoth"].with_values({"kinematics.stroke_amplitude_deg": 200.0})
