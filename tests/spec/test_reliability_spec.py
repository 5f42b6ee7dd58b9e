"""Every value the spec accepts builds a model; everything else is one SpecError line.

Property: specs drawn inside the documented ranges (mjhover.spec field metadata, extremes
included) compile in MuJoCo with finite, positive masses and inertias. Each range's
neighbours outside are refused with the field and the range in the message; odd types,
strings and paths are refused too, and the CLI reports them as one line, exit code 2.
"""

from __future__ import annotations

import copy
import datetime
import math
import os
import subprocess
import sys
import tomllib
from dataclasses import fields
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from mjhover.cli import main
from mjhover.core.errors import SpecError
from mjhover.insect.model import model_xml
from mjhover.spec import (
    SECTIONS,
    WING_THICKNESS_OVER_R,
    field_table,
    load_spec,
    resolve_insect,
    spec_from_dict,
)
from mjhover.spec.fields import (
    BETA_SHAPE_RANGE,
    CHORD_OVER_LENGTH_RANGE,
    MIN_WING_INERTIA_MG_MM2,
    NAME_PATTERN,
)
from mjhover.spec.sections import _r2_range

FIELDS = {f"{section}.{f.name}": f for section, cls in SECTIONS.items() for f in fields(cls)}
NUMERIC = {key: f.metadata for key, f in FIELDS.items() if f.metadata["kind"] in (int, float)}


def base() -> dict:
    """The hawkmoth as plain values."""
    return load_spec("hawkmoth").to_dict()


def ends(meta) -> tuple[float, float]:
    """The extreme values inside a range (the neighbour of an open end)."""
    lo, hi = meta["lo"], meta["hi"]
    lo_in = math.nextafter(lo, math.inf) if meta["lo_open"] else lo
    hi_in = math.nextafter(hi, -math.inf) if meta["hi_open"] else hi
    if meta["kind"] is int:
        lo_in, hi_in = math.ceil(lo_in), math.floor(hi_in)
    return lo_in, hi_in


def outside(meta) -> tuple[float, float]:
    """The nearest values outside a range, below and above."""
    lo, hi = meta["lo"], meta["hi"]
    if meta["kind"] is int:
        return lo - 1, hi + 1
    below = lo if meta["lo_open"] else math.nextafter(lo, -math.inf)
    above = hi if meta["hi_open"] else math.nextafter(hi, math.inf)
    return below, above


def range_text(meta) -> str:
    left = "(" if meta["lo_open"] else "["
    right = ")" if meta["hi_open"] else "]"
    def text(x):
        return f"{x:g}" if float(f"{x:g}") == x else repr(x)
    return f"{left}{text(meta['lo'])}, {text(meta['hi'])}{right}"


def inside(meta, lo=None, hi=None):
    """Values inside [lo, hi] (default: the field's range): its ends, or any between,
    log-uniform over wide positive ranges."""
    f_lo, f_hi = ends(meta)
    lo = f_lo if lo is None else max(lo, f_lo)
    hi = f_hi if hi is None else min(hi, f_hi)
    if meta["kind"] is int:
        return st.one_of(st.sampled_from([int(lo), int(hi)]), st.integers(int(lo), int(hi)))
    if lo > 0 and hi / lo > 100:
        between = st.floats(math.log(lo), math.log(hi)).map(
            lambda e: min(max(math.exp(e), lo), hi))
    else:
        between = st.floats(lo, hi)
    return st.one_of(st.sampled_from([lo, hi]), between)


def repair(d: dict, keep: str | None = None) -> dict:
    """Make the fields that depend on others consistent (the spec's cross-field checks),
    leaving ``keep`` alone where it is the field a test sets."""
    body, wing = d["body"], d["wing"]
    if keep == "body.diameter_mm":
        body["length_mm"] = max(body["length_mm"], body["diameter_mm"])
    body["diameter_mm"] = min(body["diameter_mm"], body["length_mm"])
    lo, hi = CHORD_OVER_LENGTH_RANGE
    if keep == "wing.mean_chord_mm":
        wing["length_mm"] = min(max(wing["length_mm"], wing["mean_chord_mm"] / hi),
                                wing["mean_chord_mm"] / lo, 300.0)
    else:
        wing["mean_chord_mm"] = min(max(wing["mean_chord_mm"], lo * wing["length_mm"]),
                                    hi * wing["length_mm"], 450.0)
    need = 12 * MIN_WING_INERTIA_MG_MM2 / (WING_THICKNESS_OVER_R * wing["length_mm"]) ** 2
    if keep == "wing.mass_mg":
        body["mass_mg"] = min(max(body["mass_mg"], 3.001 * wing["mass_mg"]), 1e5)
    else:
        top = math.nextafter(body["mass_mg"] / 3, 0)
        wing["mass_mg"] = min(max(wing["mass_mg"], need * (1 + 1e-12)), top)
    r2 = wing["r2_over_R"]
    r1 = wing.get("r1_over_R")
    if keep == "wing.r1_over_R":
        r2_lo, r2_hi = _r2_range(r1, *BETA_SHAPE_RANGE)
        wing["r2_over_R"] = min(max(0.5 * (r2_lo + r2_hi), 0.3), 0.78)
    elif not _beta_ok(r1, r2):
        wing.pop("r1_over_R", None)
        if not _beta_ok(None, r2):
            wing["r1_over_R"] = next(r for r in np.linspace(0.25, 0.75, 501)
                                     if _beta_ok(float(r), r2))
    return d


def _beta_ok(r1, r2) -> bool:
    if r1 is None:
        r1 = (r2 / 0.929) ** (1 / 0.732)
    if not r1 < r2 < math.sqrt(r1):
        return False
    k = r1 * (1 - r1) / (r2**2 - r1**2) - 1
    lo, hi = BETA_SHAPE_RANGE
    return lo <= r1 * k <= hi and lo <= (1 - r1) * k <= hi


@st.composite
def raw_specs(draw):
    d = base()
    for key, meta in NUMERIC.items():
        section, name = key.split(".")
        if key == "wing.r1_over_R" and draw(st.booleans()):
            d[section].pop(name, None)
            continue
        d[section][name] = draw(inside(meta))
    d["insect"]["name"] = draw(st.from_regex(NAME_PATTERN, fullmatch=True))
    for key in ("aero.coefficients", "aero.added_mass"):
        d["aero"][key.split(".")[1]] = draw(st.sampled_from(FIELDS[key].metadata["choices"]))
    d["aero"]["rotational_force"] = draw(st.booleans())
    # the dependent fields, drawn inside what the others allow (ends included)
    body, wing = d["body"], d["wing"]
    body["diameter_mm"] = draw(inside(NUMERIC["body.diameter_mm"], hi=body["length_mm"]))
    lo, hi = CHORD_OVER_LENGTH_RANGE
    wing["mean_chord_mm"] = draw(inside(NUMERIC["wing.mean_chord_mm"], lo * wing["length_mm"],
                                        hi * wing["length_mm"]))
    need = 12 * MIN_WING_INERTIA_MG_MM2 / (WING_THICKNESS_OVER_R * wing["length_mm"]) ** 2
    top = math.nextafter(body["mass_mg"] / 3, 0)
    if need * (1 + 1e-12) <= top:
        wing["mass_mg"] = draw(inside(NUMERIC["wing.mass_mg"], need * (1 + 1e-12), top))
    if "r1_over_R" in wing:
        r2_lo, r2_hi = _r2_range(wing["r1_over_R"], *BETA_SHAPE_RANGE)
        if max(r2_lo, 0.3) <= min(r2_hi, 0.78):
            wing["r2_over_R"] = draw(inside(NUMERIC["wing.r2_over_R"], r2_lo, r2_hi))
    joints = draw(st.sampled_from(["free", "planar"]))
    return d, joints


def compiled(spec, joints="free") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(model_xml(spec, joints))


def assert_physical(model: mujoco.MjModel, spec) -> None:
    """Finite, positive masses and inertias on every moving body, the spec's masses."""
    masses, inertias = model.body_mass[1:], model.body_inertia[1:]
    assert np.all(np.isfinite(masses)) and np.all(masses > 0), masses
    assert np.all(np.isfinite(inertias)) and np.all(inertias > 0), inertias
    assert math.isclose(masses.sum(), spec.body.mass_mg, rel_tol=1e-9)
    assert np.allclose(masses[1:], spec.wing.mass_mg, rtol=1e-9)
    assert np.all(np.isfinite(model.geom_size)) and model.opt.timestep > 0


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw_specs())
def test_every_spec_the_validator_accepts_compiles(drawn):
    raw, joints = drawn
    try:
        spec = spec_from_dict(copy.deepcopy(raw))
    except SpecError:
        reject()   # a cross-field check the strategy did not foresee; rare
    assert_physical(compiled(spec, joints), spec)


@pytest.mark.parametrize("end", ["lo", "hi"])
@pytest.mark.parametrize("key", sorted(NUMERIC))
def test_each_range_end_builds(key, end):
    """Each field at each extreme of its range (its neighbour for an open end), the fields
    that depend on it made consistent, compiles."""
    meta = NUMERIC[key]
    section, name = key.split(".")
    d = base()
    d[section][name] = ends(meta)[0 if end == "lo" else 1]
    spec = spec_from_dict(repair(d, keep=key))
    assert_physical(compiled(spec), spec)


@pytest.mark.parametrize("corner", ["smallest", "largest"])
def test_smallest_and_largest_insects_build(corner):
    """All sizes at their lower (upper) ends at once: a fairyfly below any real one, a flyer
    beyond the largest."""
    d = base()
    small = corner == "smallest"
    for key in ("body.mass_mg", "body.length_mm", "body.diameter_mm", "wing.length_mm",
                "wing.mean_chord_mm", "kinematics.frequency_hz",
                "simulation.steps_per_wingbeat", "wing.n_strips"):
        section, name = key.split(".")
        d[section][name] = ends(NUMERIC[key])[0 if small else 1]
    d["wing"]["mass_mg"] = 1e-8 if small else 3.3e4
    d = repair(d, keep=None if small else "wing.mass_mg")
    spec = spec_from_dict(d)
    model = compiled(spec)
    assert_physical(model, spec)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)   # MuJoCo's mass matrix of it is positive definite
    mass_matrix = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass_matrix)
    assert np.all(np.isfinite(mass_matrix))
    np.linalg.cholesky(mass_matrix)


@pytest.mark.parametrize("side", ["below", "above"])
@pytest.mark.parametrize("key", sorted(NUMERIC))
def test_just_outside_each_range_is_refused(key, side):
    meta = NUMERIC[key]
    section, name = key.split(".")
    d = base()
    d[section][name] = outside(meta)[0 if side == "below" else 1]
    with pytest.raises(SpecError) as err:
        spec_from_dict(d)
    message = str(err.value)
    assert message.startswith(f"{key}:") and range_text(meta) in message, message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("change", "key", "hint"),
    [
        # the crashes of the issue
        ({"wing.mass_mg": 1e-30}, "wing.mass_mg", "[1e-08, 33000]"),
        ({"body.length_mm": 1e-9}, "body.length_mm", "[0.05, 500]"),
        ({"wing.mean_chord_mm": 1e6}, "wing.mean_chord_mm", "[0.001, 450]"),
        ({"wing.length_mm": 1e200}, "wing.length_mm", "[0.05, 300]"),
        # cross-field
        ({"wing.mean_chord_mm": 100.0}, "wing.mean_chord_mm", "[0.02, 1.5]"),
        ({"wing.mean_chord_mm": 0.5}, "wing.mean_chord_mm", "[0.02, 1.5]"),
        ({"wing.length_mm": 0.5, "wing.mean_chord_mm": 0.2, "wing.mass_mg": 1e-8},
         "wing.mass_mg", "MuJoCo refuses inertias below 1e-14"),
        ({"wing.r1_over_R": 0.3, "wing.r2_over_R": 0.5}, "wing.r2_over_R", "[0.3403, 0.4108]"),
        ({"wing.r2_over_R": 0.76}, "wing.r2_over_R", "p, q in [0.5, 5]"),
        ({"body.diameter_mm": 50.0}, "body.diameter_mm", "allowed [0.01, 45]"),
        ({"wing.mass_mg": 600.0}, "wing.mass_mg", "heavier than the body"),
        # numbers of the wrong kind
        ({"body.mass_mg": 10**400}, "body.mass_mg", "more than 40 digits"),
        ({"wing.n_strips": -(10**400)}, "wing.n_strips", "outside the allowed range [1, 200]"),
        ({"simulation.steps_per_wingbeat": 200.5}, "simulation.steps_per_wingbeat", "integer"),
        ({"body.mass_mg": True}, "body.mass_mg", "must be a number"),
        ({"body.mass_mg": [[[[1.0]]]]}, "body.mass_mg", "must be a number, got an array"),
        ({"body.mass_mg": {"value": {"value": 1.0}}}, "body.mass_mg", "got a table"),
        ({"body.mass_mg": None}, "body.mass_mg", "must be a number, got None"),
        ({"body.mass_mg": complex(1, 1)}, "body.mass_mg", "got a complex"),
        ({"body.mass_mg": datetime.date(1979, 5, 27)}, "body.mass_mg", "got a date"),
        ({"kinematics.frequency_hz": "26"}, "kinematics.frequency_hz", "must be a number"),
        ({"aero.rotational_force": 1}, "aero.rotational_force", "true or false"),
        # strings
        ({"insect.name": "hawk\0moth"}, "insect.name", "NUL"),
        ({"insect.name": "../etc/passwd"}, "insect.name", "letters, digits"),
        ({"insect.name": "a" * 65}, "insect.name", "at most 64"),
        ({"insect.name": ""}, "insect.name", "1 to 64"),
        ({"insect.name": "-rf"}, "insect.name", "starting with a letter or digit"),
        ({"insect.name": 7}, "insect.name", "must be a string"),
        ({"insect.species": "Manduca\nsexta"}, "insect.species", "control character"),
        ({"insect.description": "x" * 2001}, "insect.description", "at most 2000"),
        ({"insect.description": "bell\a"}, "insect.description", "control character"),
        ({"aero.coefficients": ["dickinson1999"]}, "aero.coefficients", "must be a string"),
        ({"body.mass_mg": {"value": 1648.0, "tag": "V", "source": 3}}, "body.mass_mg.source",
         "must be a string"),
        ({"body.mass_mg": {"value": 1648.0, "tag": ["V"]}}, "body.mass_mg.tag", "one of"),
    ],
)
def test_bad_values_name_the_field(change, key, hint):
    d = base()
    for dotted, value in change.items():
        section, name = dotted.split(".")
        d[section][name] = value
    with pytest.raises(SpecError) as err:
        spec_from_dict(d)
    message = str(err.value)
    assert message.startswith(f"{key}:"), message
    assert hint in message, message
    assert "\n" not in message and len(message) < 400


def test_text_with_tab_and_newline_is_a_description():
    spec = load_spec("hawkmoth").with_values({"insect.description": "line one\n\tline two"})
    assert spec.insect.description == "line one\n\tline two"


def test_mass_centre_at_two_thirds_builds_with_the_limit_density():
    """The density proportional to r: centre at 2R/3, computed without dividing by zero."""
    from mjhover.insect.planform import wing_inertia, wing_planform

    spec = load_spec("hawkmoth").with_values({"wing.mass_centre_over_R": 2 / 3,
                                              "wing.n_strips": 200})
    inertia = wing_inertia(spec, wing_planform(spec), +1)
    assert math.isclose(inertia.centre_mm[1], 2 / 3 * spec.wing.length_mm, rel_tol=1e-4)
    assert_physical(compiled(spec), spec)


def test_all_missing_keys_in_one_line():
    d = base()
    del d["body"]["mass_mg"], d["wing"]["length_mm"], d["simulation"]
    with pytest.raises(SpecError) as err:
        spec_from_dict(d)
    message = str(err.value)
    assert "\n" not in message
    for key in ("body.mass_mg", "wing.length_mm", "[simulation]"):
        assert key in message
    assert message.startswith("3 missing")


def test_odd_keys_and_tables():
    d = base()
    d["body"][("a", 1)] = 1.0
    d["body"]["z" * 5000] = 1.0
    with pytest.raises(SpecError, match="unknown key") as err:
        spec_from_dict(d)
    assert len(str(err.value)) < 400
    with pytest.raises(SpecError, match=r"\[wing\]: must be a table, got an array"):
        spec_from_dict({**base(), "wing": [1, 2]})
    with pytest.raises(SpecError, match="a spec must be a table"):
        spec_from_dict([base()])
    with pytest.raises(SpecError, match="a key must be a string"):
        load_spec("hawkmoth").with_values({3: 1.0})


def write(tmp_path, text, name="moth.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def hawkmoth_text() -> str:
    return resolve_insect("hawkmoth").read_text()


@pytest.mark.parametrize(
    ("make", "hint"),
    [
        (lambda tmp: "x" * 5000 + ".toml", "at most 4096 characters"),
        (lambda tmp: str(tmp / ("y" * 300 + ".toml")), "File name too long"),
        (lambda tmp: str(tmp / "a\0b.toml"), "NUL"),
        (lambda tmp: str(tmp), "is a directory"),
        (lambda tmp: str(tmp / "nope.toml"), "spec file not found"),
        (lambda tmp: "/dev/null", "not a regular file"),
        (lambda tmp: "", "empty name"),
        (lambda tmp: b"hawkmoth", "expected a built-in name or a path"),
        (lambda tmp: None, "expected a built-in name or a path"),
        (lambda tmp: write(tmp, "x = " + "[" * 5000 + "1" + "]" * 5000), "nested too deeply"),
        (lambda tmp: write(tmp, "[body]\nmass_mg = " + "9" * 5000), "malformed TOML"),
        (lambda tmp: write(tmp, "[body\n"), "malformed TOML"),
        (lambda tmp: write(tmp, "# " + "x" * (1 << 20)), "at most 1048576 bytes"),
        (lambda tmp: (tmp / "latin1.toml").write_bytes(b"# \xff\n") and tmp / "latin1.toml",
         "not UTF-8"),
    ],
)
def test_odd_paths_and_files_are_spec_errors(tmp_path, make, hint):
    with pytest.raises(SpecError) as err:
        load_spec(make(tmp_path))
    message = str(err.value)
    assert hint in message, message
    assert "\n" not in message and len(message) < 600


def test_unreadable_file_is_a_spec_error(tmp_path, monkeypatch):
    path = write(tmp_path, hawkmoth_text())
    if os.geteuid() != 0:   # root reads anything: fake the refusal there
        path.chmod(0)
    else:
        def refuse(self):
            raise PermissionError(13, "Permission denied", str(self))
        monkeypatch.setattr(Path, "read_bytes", refuse)
    with pytest.raises(SpecError, match="cannot read spec file: Permission denied"):
        load_spec(path)


def test_big_integer_in_a_file(tmp_path):
    text = hawkmoth_text().replace("n_strips = { value = 20,", "n_strips = { value = " +
                                   "7" * 400 + ",")
    with pytest.raises(SpecError, match=r"wing\.n_strips: <an integer of more than 40 digits>"):
        load_spec(write(tmp_path, text))


@pytest.fixture
def bad_chord_spec(tmp_path):
    return write(tmp_path, hawkmoth_text().replace("mean_chord_mm = { value = 18.26",
                                                   "mean_chord_mm = { value = 1e6"))


def test_cli_bad_value_is_one_line_exit_2(capsys, bad_chord_spec):
    with pytest.raises(SystemExit) as exc:
        sys.exit(main(["trim", str(bad_chord_spec)]))
    assert exc.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "" and len(lines) == 1, captured.err
    assert lines[0].startswith("mjhover: error: wing.mean_chord_mm:")
    assert "[0.001, 450]" in lines[0]


def test_cli_missing_keys_and_bad_path_in_a_subprocess(tmp_path):
    text = hawkmoth_text().replace("mass_mg = { value = 1648.0", "# ").replace(
        "frequency_hz = { value = 26.3", "# ")
    assert "body" in tomllib.loads(text)
    path = write(tmp_path, text)
    for arg, needles in ((str(path), ("body.mass_mg", "kinematics.frequency_hz")),
                         ("q" * 5000 + ".toml", ("4096",))):
        proc = subprocess.run([sys.executable, "-m", "mjhover.cli", "trim", arg],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and proc.stdout == ""
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert proc.stderr.startswith("mjhover: error: ")
        for needle in needles:
            assert needle in proc.stderr


def test_readme_table_matches_the_field_metadata():
    readme = resolve_insect("hawkmoth").parents[1] / "README.md"
    if not readme.exists():
        pytest.skip("README.md is not beside an installed package")
    text = readme.read_text()
    start, end = "<!-- spec-table:start -->\n", "\n<!-- spec-table:end -->"
    assert start in text and end in text, "README lacks the generated spec table"
    table = text.split(start, 1)[1].split(end, 1)[0]
    assert table == field_table(), ("README spec table is stale: regenerate it with "
                                    "python -c 'from mjhover.spec import field_table; "
                                    "print(field_table())'")
    for key in FIELDS:
        assert f"`{key}`" in table
    assert all(line.count("|") == 7 for line in table.splitlines()), "a stray | in a cell"


def test_every_field_documents_its_range():
    for key, f in FIELDS.items():
        meta = f.metadata
        assert meta["doc"] and meta["why"], key
        if meta["kind"] in (int, float):
            assert meta["lo"] is not None and meta["hi"] is not None, f"{key} is unbounded"


def test_builtins_sit_inside_the_ranges():
    for name in ("dronefly", "hawkmoth"):
        spec = load_spec(name)
        assert spec_from_dict(spec.to_dict()) == spec
