"""Insect spec files: loading and validation.

A spec is a TOML file with the sections ``[insect]``, ``[body]``, ``[wing]``,
``[kinematics]``, ``[aero]`` and ``[simulation]``. Units are part of every key name
(``mass_mg``, ``length_mm``, ``frequency_hz``, ``..._deg``). A value is either a bare
number/string/bool, or an inline table that also carries its provenance::

    mass_mg = { value = 1648.0, tag = "V", source = "Willmott & Ellington 1997" }

Tags (docs/insects.md#1-provenance-tags): ``V`` read in a published source, ``D`` derived, ``R`` a
recollection no source confirmed, ``A`` an assumption (with the reason in ``source``),
``calibrated`` a value chosen to match a result, ``U`` a user's value with no published source.
A value that differs from the built-in insect's while it still carries the built-in's tag and
source (a copied spec file, edited) loses that provenance on loading: it is tagged ``U``, and
the source says what the built-in had (docs/insects.md#1-provenance-tags). Built-in insects: see
:data:`BUILTIN_INSECTS`; wherever a built-in name is accepted, a path to a spec file is
accepted too.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from mjhover.core.errors import SpecError

BUILTIN_INSECTS = ("dronefly", "hawkmoth", "bumblebee", "fruitfly")
TAGS = ("V", "D", "R", "A", "calibrated", "U")
#: Tags that claim the literature for a value: they stop applying when the value is edited.
LITERATURE_TAGS = ("V", "D", "R")
#: Tags whose values are choices rather than measurements (``InsectSpec.assumptions``).
ASSUMPTION_TAGS = ("A", "R", "calibrated", "U")
COEFFICIENT_SETS = (
    "dickinson1999",
    "berman_wang_hawkmoth",
    "berman_wang_bumblebee",
    "berman_wang_fruitfly",
)
ADDED_MASS_MODELS = ("body_fixed", "none")
#: Named sets of quasi-steady corrections (``assets/corrections_<name>.toml``), fitted by
#: ``mjhover calibrate`` (docs/checks.md#4-calibration-against-cfd); never applied by default.
CORRECTION_SETS = ("sun_xiong2005_rotational",)
#: The spec values a correction set may change.
CORRECTION_KEYS = ("aero.lift_scale", "aero.drag_scale", "aero.rotational_scale",
                   "aero.centre_of_pressure_chord")


# MuJoCo's compiler (user_objects.cc) refuses a <inertial fullinertia> whose smallest
# eigenvalue is below mjEPS = 1e-14 and a moving body whose mass or principal inertia is below
# mjMINVAL = 1e-15, in the model's units: mg and mg mm^2 here.
MUJOCO_MIN_FULLINERTIA = 1e-14
#: The smallest wing inertia a spec may give, with a factor 2 margin on MuJoCo's limit.
MIN_WING_INERTIA_MG_MM2 = 2 * MUJOCO_MIN_FULLINERTIA
#: The wing is a plate of this thickness (fraction of R); its inertia about the chord and the
#: span is at least m_wing (WING_THICKNESS_OVER_R R)^2 / 12 (docs/reference-model.md#62-wing-mass).
WING_THICKNESS_OVER_R = 0.005
#: Beta planform shape parameters (p, q) a spec may give (docs/reference-model.md#61-planform):
#: measured wings lie within about 0.6 to 5 (Ellington's r1-r2 relation over r2/R 0.3 to 0.7);
#: beyond q = 5 the tip strips' chords, differences of the beta CDF near 1, lose their digits
#: (at q = 8 and 200 strips they round to zero).
BETA_SHAPE_RANGE = (0.5, 5.0)
#: Mean chord over wing length a spec may give.
CHORD_OVER_LENGTH_RANGE = (0.02, 1.5)
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
MAX_PATH_CHARS = 4096
MAX_SPEC_BYTES = 1 << 20


def _field(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    kind: type = float,
    choices: tuple[str, ...] | None = None,
    default: Any = MISSING,
    unit: str = "",
    doc: str = "",
    why: str = "",
    max_len: int = 200,
    pattern: re.Pattern[str] | None = None,
    multiline: bool = False,
) -> Any:
    """Dataclass field carrying its validation range (``lo``/``hi``; open or closed ends),
    its unit, what it is (``doc``) and why the range is what it is (``why``)."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "kind": kind,
            "choices": choices, "unit": unit, "doc": doc, "why": why, "max_len": max_len,
            "pattern": pattern, "multiline": multiline}
    return field(default=default, metadata=meta)


@dataclass(frozen=True, kw_only=True)
class InsectInfo:
    name: str = _field(kind=str, max_len=64, pattern=NAME_PATTERN, doc="short name",
                       why="used in file names (plots, models): letters, digits, _ and -, "
                           "starting with a letter or digit, 1 to 64 characters")
    species: str = _field(kind=str, default="", doc="Latin name",
                          why="free text without control characters, at most 200 characters")
    description: str = _field(kind=str, default="", max_len=2000, multiline=True,
                              doc="free text",
                              why="no control characters but tab and newline, at most 2000 "
                                  "characters")


@dataclass(frozen=True, kw_only=True)
class BodySpec:
    """Body (thorax + abdomen) as one solid ellipsoid, in mg and mm."""

    mass_mg: float = _field(
        1e-4, 1e5, unit="mg", doc="total mass of the insect, wings included",
        why="the smallest flyers (fairyflies, about 1e-3 mg) to the heaviest (goliath "
            "beetles, tens of grams), with margins")
    length_mm: float = _field(
        0.05, 500, unit="mm", doc="body length (ellipsoid major axis)",
        why="fairyflies (about 0.15 mm) to the longest flying insects (under about 200 mm), "
            "with margins")
    diameter_mm: float = _field(
        0.01, 200, unit="mm", doc="body diameter (ellipsoid minor axes)",
        why="a slender abdomen of the smallest insects to a broad beetle; at most "
            "body.length_mm (checked)")
    wing_root_offset_body_lengths: float = _field(
        -0.5, 0.5, lo_open=True, hi_open=True, unit="body lengths",
        doc="distance l1 from the body CoM to the wing roots along the body axis "
            "(positive forward)",
        why="the roots sit on the body, ahead of or behind the centre of mass: -L/2 < l1 < L/2")
    wing_root_separation_mm: float = _field(
        0, 500, unit="mm", doc="lateral distance between the two wing roots",
        why="0 (roots on the axis) up to the longest body; no effect on longitudinal motion")


@dataclass(frozen=True, kw_only=True)
class WingSpec:
    """One wing: planform (Ellington beta distribution) and mass distribution."""

    length_mm: float = _field(
        0.05, 300, unit="mm", doc="wing length R",
        why="fairyflies (a few tenths of a mm) to the largest wingspans (about 300 mm: R about "
            "150 mm), with margins")
    mean_chord_mm: float = _field(
        0.001, 450, unit="mm", doc="mean chord c; area of one wing S = R c",
        why="bristled fairyfly blades to broad butterfly wings; c/R in [0.02, 1.5] (checked)")
    mass_mg: float = _field(
        1e-8, 3.3e4, unit="mg", doc="mass of one wing",
        why="fairyfly wings (about 1e-6 mg) to a third of the heaviest insect; less than the "
            "body without wings and above MuJoCo's inertia floor (checked)")
    r2_over_R: float = _field(
        0.3, 0.78, unit="R", doc="radius of the 2nd moment of area",
        why="real wings lie near 0.5 to 0.6; every value here has a beta planform with p, q "
            "in [0.5, 5] for some r1/R (checked for the r1/R given)")
    r1_over_R: float = _field(
        0.25, 0.75, default=None, unit="R",
        doc="radius of the 1st moment of area; default r2/R = 0.929 (r1/R)^0.732",
        why="real wings lie near 0.4 to 0.55; every value here has a beta planform with p, q "
            "in [0.5, 5] for some r2/R (checked)")
    mass_centre_over_R: float = _field(
        1 / 3, 2 / 3, unit="R", doc="spanwise wing mass centre (linear density)",
        why="a linear density that stays non-negative puts its centre within [R/3, 2R/3]")
    pitch_axis_chord: float = _field(
        0, 1, lo_open=True, hi_open=True, unit="chord",
        doc="pitch axis behind the leading edge, fraction of chord",
        why="the axis lies inside the chord")
    n_strips: int = _field(1, 200, kind=int, unit="", doc="blade-element strips",
                           why="at least one strip; beyond 200 the sums no longer change "
                               "and the model grows")


@dataclass(frozen=True, kw_only=True)
class KinematicsSpec:
    """Wing kinematics (docs/reference-model.md#1-wing-kinematics); alpha and phi_bar are
    trim initial guesses."""

    frequency_hz: float = _field(
        0.5, 5000, unit="Hz", doc="wingbeat frequency n",
        why="large butterflies and moths (about 5 Hz) to midges (about 1000 Hz), with margins")
    stroke_amplitude_deg: float = _field(
        10, 180, unit="deg", doc="peak-to-peak stroke amplitude Phi",
        why="mosquitoes (about 40 deg) to wings clapping at both reversals (180 deg)")
    stroke_plane_angle_deg: float = _field(
        -90, 90, unit="deg", doc="stroke plane tilt from horizontal at the reference attitude",
        why="a tilt beyond 90 deg is the same plane flipped")
    body_angle_deg: float = _field(-90, 90, unit="deg", doc="body axis angle chi",
                                   why="nose up or down, at most vertical")
    rotation_fraction: float = _field(
        0.05, 0.5, unit="period", doc="wing flip duration, fraction of a period",
        why="insects flip over 10 to 40 % of a period; two flips fill the period at 0.5")
    rotation_timing: float = _field(
        -0.25, 0.25, hi_open=True, default=0.0, unit="period",
        doc="flip centre after the reversal, fraction of a period (0: symmetric)",
        why="a quarter period either way puts the flip at mid-stroke")
    alpha_down_deg: float = _field(0, 90, lo_open=True, hi_open=True, unit="deg",
                                   doc="initial mid-downstroke alpha",
                                   why="trim's initial guess: a positive angle of attack")
    alpha_up_deg: float = _field(0, 90, lo_open=True, hi_open=True, unit="deg",
                                 doc="initial mid-upstroke alpha",
                                 why="trim's initial guess: a positive angle of attack")
    mean_stroke_angle_deg: float = _field(-90, 90, lo_open=True, hi_open=True, unit="deg",
                                          doc="initial phi_bar",
                                          why="trim's initial guess: the stroke stays beside "
                                              "the body")


@dataclass(frozen=True, kw_only=True)
class AeroSpec:
    """Quasi-steady blade-element aerodynamics
    (docs/reference-model.md#2-quasi-steady-aerodynamics)."""

    coefficients: str = _field(kind=str, choices=COEFFICIENT_SETS, doc="C_L, C_D set",
                               why="the measured sets mjhover implements")
    air_density_kg_m3: float = _field(
        0.01, 20, unit="kg/m^3", doc="air density rho",
        why="air at 30 km altitude (0.018) to dense gases such as SF6 (6) with margins; sea "
            "level 1.225")
    centre_of_pressure_chord: float = _field(
        0, 1, lo_open=True, hi_open=True, unit="chord",
        doc="point of action of translational and rotational forces",
        why="the point lies inside the chord")
    rotational_force: bool = _field(kind=bool, doc="include the Sane & Dickinson term",
                                    why="true or false")
    lift_scale: float = _field(
        0, 10, default=1.0, unit="", doc="factor on the translational lift coefficient C_L",
        why="1: the measured set; 0 switches lift off (the derivative budget); a correction "
            "beyond 10 is no longer the measured set")
    drag_scale: float = _field(
        0, 10, default=1.0, unit="", doc="factor on the translational drag coefficient C_D",
        why="as aero.lift_scale")
    rotational_scale: float = _field(
        0, 10, default=1.0, unit="", doc="factor on the rotational force coefficient C_rot",
        why="as aero.lift_scale")
    added_mass: str = _field(kind=str, choices=ADDED_MASS_MODELS, doc="added-mass model",
                             why="the models mjhover implements")
    lift_sign_eps: float = _field(
        1e-6, 1, unit="", doc="tanh width on cos/sin of the angle of attack",
        why="below 1e-6 a regularised sign is a step (and 1/eps overflows near 1e-308)")
    rotation_sign_eps_over_U: float = _field(
        1e-6, 1, unit="U", doc="tanh width on the chordwise velocity, in units of U = 2 Phi n r2",
        why="below 1e-6 a regularised sign is a step (and 1/eps overflows near 1e-308)")


@dataclass(frozen=True, kw_only=True)
class SimulationSpec:
    steps_per_wingbeat: int = _field(
        20, 100000, kind=int, doc="MuJoCo timesteps per wingbeat",
        why="RK4 needs about 20 steps to follow a flip; beyond 1e5 one wingbeat takes seconds")
    gravity_m_s2: float = _field(0, 50, unit="m/s^2", doc="gravitational acceleration",
                                 why="weightless (0) to about 5 g")


SECTIONS: dict[str, type] = {
    "insect": InsectInfo,
    "body": BodySpec,
    "wing": WingSpec,
    "kinematics": KinematicsSpec,
    "aero": AeroSpec,
    "simulation": SimulationSpec,
}


@dataclass(frozen=True, kw_only=True)
class Source:
    """Provenance of one spec value."""

    tag: str
    source: str


@dataclass(frozen=True, kw_only=True)
class InsectSpec:
    """A validated insect spec. Build it with :func:`load_spec` or :func:`spec_from_dict`."""

    insect: InsectInfo
    body: BodySpec
    wing: WingSpec
    kinematics: KinematicsSpec
    aero: AeroSpec
    simulation: SimulationSpec
    sources: dict[str, Source] = field(default_factory=dict, compare=False)
    path: Path | None = field(default=None, compare=False)

    @property
    def name(self) -> str:
        return self.insect.name

    @property
    def r1_over_R(self) -> float:
        """r1/R, from the spec or from Ellington's relation r2/R = 0.929 (r1/R)^0.732."""
        if self.wing.r1_over_R is not None:
            return self.wing.r1_over_R
        return (self.wing.r2_over_R / 0.929) ** (1 / 0.732)

    @property
    def body_mass_mg(self) -> float:
        """Mass of the body without its wings."""
        return self.body.mass_mg - 2 * self.wing.mass_mg

    def with_values(self, overrides: dict[str, Any]) -> InsectSpec:
        """Copy with some dotted keys replaced (``{"kinematics.stroke_amplitude_deg": 110}``),
        validated like a spec file."""
        raw = self.to_dict()
        if not isinstance(overrides, dict):
            raise SpecError(f"overrides: must be a dict of dotted keys, got {_show(overrides)}")
        for key, value in overrides.items():
            if not isinstance(key, str):
                raise SpecError(f"{_show(key)}: a key must be a string like 'wing.mass_mg'")
            section, _, name = key.partition(".")
            if section not in raw or not name:
                raise SpecError(f"{_show_key(key)}: unknown key; sections are "
                                f"{', '.join(SECTIONS)}")
            raw[section][name] = value
        sources = dict(self.sources)
        for key, value in overrides.items():
            section, _, name = key.partition(".")
            if getattr(getattr(self, section), name, value) != value:
                sources[key] = _user_source(key, getattr(getattr(self, section), name),
                                            self.sources.get(key), "set by the user")
        return spec_from_dict(raw, origin=str(self.path or self.name), sources=sources)

    def with_corrections(self, name: str) -> InsectSpec:
        """Copy with a named correction set (:data:`CORRECTION_SETS`) applied; its values are
        tagged ``calibrated``."""
        values, sources = correction_set(name)
        corrected = self.with_values(values)
        return dataclasses.replace(corrected, sources={**corrected.sources, **sources})

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain values by section (no provenance)."""
        out: dict[str, dict[str, Any]] = {}
        for section in SECTIONS:
            obj = getattr(self, section)
            out[section] = {f.name: getattr(obj, f.name) for f in fields(obj)
                            if getattr(obj, f.name) is not None}
        return out

    def assumptions(self) -> dict[str, Source]:
        """The values tagged as assumptions, unconfirmed recollections or calibrations."""
        return {k: s for k, s in self.sources.items() if s.tag in ASSUMPTION_TAGS}


def _user_source(key: str, old: Any, had: Source | None, how: str) -> Source:
    """The provenance of a value that replaced ``old`` (which had ``had``): tag U."""
    was = f"; was {old!r}" + (f" [{had.tag}: {had.source}]" if had else "")
    return Source(tag="U", source=f"{how}{was}"[:2000])


def _number_text(x: float) -> str:
    """Short where that is exact (1e-08, 0.05), all digits otherwise (1/3)."""
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


def _range_text(meta: dict[str, Any]) -> str:
    lo, hi = meta["lo"], meta["hi"]
    left = "(" if meta["lo_open"] or lo is None else "["
    right = ")" if meta["hi_open"] or hi is None else "]"
    lo_s = "-inf" if lo is None else _number_text(lo)
    hi_s = "inf" if hi is None else _number_text(hi)
    if lo is None and hi is None:
        return "any finite number"
    return f"{left}{lo_s}, {hi_s}{right}"


def _show(value: Any, limit: int = 40) -> str:
    """A short one-line text of a user value for an error message: never recurses into a
    container (a deeply nested array has no repr) and never prints a 400-digit number."""
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, int):
        digits = len(str(abs(value))) if abs(value) < 10 ** limit else None
        if digits is None:
            return f"{'-' if value < 0 else ''}<an integer of more than {limit} digits>"
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        text = repr(value[:limit])
        return text if len(value) <= limit else f"{text[:-1]}...' ({len(value)} characters)"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)} items"
    if isinstance(value, dict):
        return f"a table of {len(value)} entries"
    return f"a {type(value).__name__}"


def _show_key(key: Any) -> str:
    """A key as the message names it: as is when it is a short printable name."""
    if isinstance(key, str) and key.isprintable() and 0 < len(key) <= 80:
        return key
    return _show(key, 80)


def _show_path(text: str) -> str:
    if text.isprintable() and len(text) <= 200:
        return text
    return _show(text, 200)


def _to_float(key: str, value: Any, meta: dict[str, Any]) -> float:
    try:
        return float(value)
    except OverflowError:   # an integer beyond the doubles
        raise SpecError(f"{key}: {_show(value)} is outside the allowed range "
                        f"{_range_text(meta)}") from None


def _check_string(key: str, value: Any, meta: dict[str, Any]) -> str:
    if not isinstance(value, str):
        raise SpecError(f"{key}: must be a string, got {_show(value)}")
    choices = meta["choices"]
    if choices is not None:
        if value not in choices:
            raise SpecError(f"{key}: {_show(value)} is not one of {', '.join(choices)}")
        return value
    if len(value) > meta["max_len"]:
        raise SpecError(f"{key}: {len(value)} characters; allowed at most {meta['max_len']}")
    allowed = "\t\n" if meta["multiline"] else ""
    bad = next((ch for ch in value if not ch.isprintable() and ch not in allowed), None)
    if bad is not None:
        what = "a NUL character" if bad == "\0" else f"the control character {bad!r}"
        raise SpecError(f"{key}: contains {what}; allowed printable text"
                        + (", tab and newline" if allowed else ""))
    pattern = meta["pattern"]
    if pattern is not None and not pattern.fullmatch(value):
        raise SpecError(f"{key}: {_show(value)} is not a name of 1 to 64 letters, digits, "
                        "'_' or '-' starting with a letter or digit")
    return value


def _check_value(key: str, value: Any, meta: dict[str, Any]) -> Any:
    kind = meta["kind"]
    if kind is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{key}: must be true or false, got {_show(value)}")
        return value
    if kind is str:
        return _check_string(key, value, meta)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(f"{key}: must be a number, got {_show(value)}; allowed "
                        f"{_range_text(meta)}")
    number = _to_float(key, value, meta)
    if not math.isfinite(number):
        raise SpecError(f"{key}: must be finite, got {_show(value)}; allowed {_range_text(meta)}")
    if kind is int and not number.is_integer():
        raise SpecError(f"{key}: must be an integer, got {_show(value)}; allowed "
                        f"{_range_text(meta)}")
    lo, hi = meta["lo"], meta["hi"]
    bad_lo = lo is not None and (number <= lo if meta["lo_open"] else number < lo)
    bad_hi = hi is not None and (number >= hi if meta["hi_open"] else number > hi)
    if bad_lo or bad_hi:
        raise SpecError(f"{key}: {_show(value)} is outside the allowed range {_range_text(meta)}")
    return int(number) if kind is int else number


def _unwrap(key: str, raw: Any, sources: dict[str, Source]) -> Any:
    """Split ``{value, tag, source}`` inline tables into the value and its provenance."""
    if not isinstance(raw, dict):
        return raw
    unknown = set(raw) - {"value", "tag", "source"}
    if unknown:
        shown = ", ".join(_show_key(k) for k in sorted(unknown, key=repr)[:5])
        raise SpecError(f"{key}: unknown entries {shown}; allowed value, tag, source")
    if "value" not in raw:
        raise SpecError(f"{key}: an inline table needs a 'value'")
    tag = raw.get("tag", "")
    if not isinstance(tag, str) or (tag and tag not in TAGS):
        raise SpecError(f"{key}.tag: {_show(tag)} is not one of {', '.join(TAGS)}")
    source = raw.get("source", "")
    _check_string(f"{key}.source", source, _SOURCE_META)
    if tag:
        sources[key] = Source(tag=tag, source=source)
    return raw["value"]


_SOURCE_META = {"choices": None, "max_len": 2000, "multiline": False, "pattern": None}


def spec_from_dict(
    data: dict[str, Any], origin: str = "<dict>", sources: dict[str, Source] | None = None
) -> InsectSpec:
    """Validate a parsed spec (sections of key/value pairs) and build an InsectSpec.

    All missing sections and keys are reported at once, in one line; any other problem is
    reported for the first field that has it.
    """
    sources = dict(sources or {})
    path = Path(origin) if isinstance(origin, str) and origin.endswith(".toml") else None
    origin = _show_path(str(origin))
    if not isinstance(data, dict):
        raise SpecError(f"{origin}: a spec must be a table of sections")
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise SpecError(f"{_show_key(sorted(unknown, key=repr)[0])}: unknown section; "
                        f"allowed {', '.join(SECTIONS)}")
    missing: list[str] = []
    for section, cls in SECTIONS.items():
        table = data.get(section)
        if table is None:
            missing.append(f"[{section}]")
            continue
        if not isinstance(table, dict):
            raise SpecError(f"[{section}]: must be a table, got {_show(table)}")
        allowed = {f.name: f for f in fields(cls)}
        extra = set(table) - set(allowed)
        if extra:
            key = f"{section}.{_show_key(sorted(extra, key=repr)[0])}"
            raise SpecError(f"{key}: unknown key; allowed keys are {', '.join(allowed)}")
        missing += [f"{section}.{name}" for name, f in allowed.items()
                    if name not in table and f.default is MISSING]
    if len(missing) == 1 and missing[0].startswith("["):
        raise SpecError(f"{missing[0]}: missing section in {origin}")
    if len(missing) == 1:
        section, name = missing[0].split(".")
        doc = {f.name: f for f in fields(SECTIONS[section])}[name].metadata["doc"]
        raise SpecError(f"{missing[0]}: missing key ({doc}) in {origin}")
    if missing:
        raise SpecError(f"{len(missing)} missing sections and keys in {origin}: "
                        f"{', '.join(missing)}")
    built: dict[str, Any] = {}
    for section, cls in SECTIONS.items():
        table = data[section]
        kwargs = {}
        for f in fields(cls):
            key = f"{section}.{f.name}"
            if f.name not in table:
                kwargs[f.name] = f.default
                continue
            value = _unwrap(key, table[f.name], sources)
            kwargs[f.name] = _check_value(key, value, f.metadata)
        built[section] = cls(**kwargs)
    spec = InsectSpec(**built, sources=sources, path=path)
    _check_consistency(spec)
    return spec


def beta_shape(r1_over_R: float, r2_over_R: float) -> tuple[float, float]:
    """Shape parameters (p, q) of Ellington's beta planform from r1/R and r2/R
    (docs/reference-model.md#61-planform)."""
    k = r1_over_R * (1 - r1_over_R) / (r2_over_R**2 - r1_over_R**2) - 1
    return r1_over_R * k, (1 - r1_over_R) * k


def _r2_range(r1: float, p_lo: float, p_hi: float) -> tuple[float, float]:
    """The r2/R that give shape parameters p, q in [p_lo, p_hi] for this r1/R."""
    k_lo = p_lo / min(r1, 1 - r1)
    k_hi = p_hi / max(r1, 1 - r1)
    if k_hi < k_lo:
        return math.nan, math.nan
    r2 = lambda k: math.sqrt(r1 * r1 + r1 * (1 - r1) / (k + 1))  # noqa: E731  (decreasing)
    return r2(k_hi), r2(k_lo)


def _check_consistency(spec: InsectSpec) -> None:
    """Cross-field checks that single-field ranges cannot express (README, "Spec files")."""
    body, wing = spec.body, spec.wing
    if wing.mass_mg >= spec.body_mass_mg:
        raise SpecError(
            f"wing.mass_mg: {wing.mass_mg:g} mg makes a wing heavier than the body "
            f"({spec.body_mass_mg:g} mg without wings); allowed (0, {body.mass_mg / 3:g})")
    if body.diameter_mm > body.length_mm:
        raise SpecError(
            f"body.diameter_mm: {body.diameter_mm:g} exceeds body.length_mm; "
            f"allowed [0.01, {body.length_mm:g}]")
    lo, hi = CHORD_OVER_LENGTH_RANGE
    ratio = wing.mean_chord_mm / wing.length_mm
    if not lo * (1 - 1e-12) <= ratio <= hi * (1 + 1e-12):   # c = 1.5 R itself may round up
        raise SpecError(
            f"wing.mean_chord_mm: {wing.mean_chord_mm:g} mm is {ratio:.4g} wing lengths; "
            f"allowed mean chord / wing length in [{lo:g}, {hi:g}], i.e. "
            f"[{lo * wing.length_mm:.4g}, {hi * wing.length_mm:.4g}] mm for wing.length_mm = "
            f"{wing.length_mm:g}")
    r1, r2 = spec.r1_over_R, wing.r2_over_R
    p_lo, p_hi = BETA_SHAPE_RANGE
    p, q = beta_shape(r1, r2) if r1 < r2 < math.sqrt(r1) else (math.nan, math.nan)
    lo_tol, hi_tol = p_lo * (1 - 1e-9), p_hi * (1 + 1e-9)   # the ends themselves may round
    if not (lo_tol <= p <= hi_tol and lo_tol <= q <= hi_tol):
        r2_lo, r2_hi = _r2_range(r1, p_lo, p_hi)
        allowed = (f"[{r2_lo:.4g}, {r2_hi:.4g}]" if r2_lo <= r2_hi
                   else f"none (r1/R = {r1:.4g} cannot give both)")
        raise SpecError(
            f"wing.r2_over_R: {r2:g} with r1/R = {r1:.4g} has no beta planform with shape "
            f"parameters p, q in [{p_lo:g}, {p_hi:g}]; allowed r2/R {allowed}")
    # the wing's smallest principal inertia is at least that of its thickness about the
    # chord or the span (docs/reference-model.md#62-wing-mass)
    floor = wing.mass_mg * (WING_THICKNESS_OVER_R * wing.length_mm) ** 2 / 12
    if floor < MIN_WING_INERTIA_MG_MM2:
        need = 12 * MIN_WING_INERTIA_MG_MM2 / (WING_THICKNESS_OVER_R * wing.length_mm) ** 2
        raise SpecError(
            f"wing.mass_mg: {wing.mass_mg:g} mg is too light for a wing of "
            f"{wing.length_mm:g} mm: MuJoCo refuses inertias below "
            f"{MUJOCO_MIN_FULLINERTIA:g} mg mm^2; allowed [{need:.3g}, "
            f"{body.mass_mg / 3:.3g}) mg for this wing length")
    derived = {"period": 1000 / spec.kinematics.frequency_hz,
               "timestep": 1000 / spec.kinematics.frequency_hz / spec.simulation.steps_per_wingbeat,
               "U": 2 * math.radians(spec.kinematics.stroke_amplitude_deg)
               * spec.kinematics.frequency_hz * r2 * wing.length_mm}
    for name, value in derived.items():   # cannot fail inside the ranges; guards their edits
        if not (math.isfinite(value) and value > 0):
            raise SpecError(f"kinematics.frequency_hz: the derived {name} is {value!r}; "
                            "the spec's ranges must give a positive finite value")


def numeric_keys(section: str | None = None,
                 kinds: tuple[type, ...] = (int, float)) -> list[str]:
    """The dotted keys of every spec field of one of ``kinds`` (int and float: the numeric
    fields; float: the real-valued ones), of one section if given."""
    return [f"{name}.{f.name}" for name, cls in SECTIONS.items()
            if section in (None, name) for f in fields(cls) if f.metadata["kind"] in kinds]


def check_numeric_key(key: str, kinds: tuple[type, ...] = (int, float)) -> str:
    """``key`` if it names a spec field of one of ``kinds`` (see :func:`numeric_keys`), else
    a SpecError naming it and the keys allowed."""
    section, _, name = key.partition(".")
    if section not in SECTIONS or not name:
        raise SpecError(f"{_show_key(key)}: unknown key; a key is SECTION.FIELD with SECTION "
                        f"one of {', '.join(SECTIONS)}")
    noun = "numeric" if int in kinds else "real-valued"
    metas = {f.name: f.metadata for f in fields(SECTIONS[section])}
    allowed = ", ".join(numeric_keys(section, kinds)) or "none"
    if name not in metas:
        raise SpecError(f"{_show_key(key)}: unknown key; the {noun} keys of [{section}] are "
                        f"{allowed}")
    meta = metas[name]
    if meta["kind"] not in kinds:
        what = ("true or false" if meta["kind"] is bool else
                "an integer" if meta["kind"] is int else
                f"one of {', '.join(meta['choices'])}" if meta["choices"] else "text")
        raise SpecError(f"{key}: not a {noun} field ({what}); the {noun} keys of "
                        f"[{section}] are {allowed}")
    return key


def resolve_insect(name_or_path: str | Path) -> Path:
    """Path of a built-in insect's spec, or of a user spec file."""
    if not isinstance(name_or_path, str | os.PathLike):
        raise SpecError(f"insect: expected a built-in name or a path, got {_show(name_or_path)}")
    text = os.fspath(name_or_path)
    if not isinstance(text, str):
        raise SpecError(f"insect: expected a text path, got {_show(text)}")
    if text in BUILTIN_INSECTS:
        return _builtin_path(text)
    if not text:
        raise SpecError(f"insect: empty name; built-in insects are {', '.join(BUILTIN_INSECTS)}, "
                        "or give a path to a .toml spec file")
    if "\0" in text:
        raise SpecError(f"spec path {_show_path(text)}: contains a NUL character")
    if len(text) > MAX_PATH_CHARS:
        raise SpecError(f"spec path {_show_path(text)}: allowed at most {MAX_PATH_CHARS} "
                        "characters")
    shown = _show_path(text)
    path = Path(text)
    try:
        exists, is_file, is_dir = path.exists(), path.is_file(), path.is_dir()
    except OSError as exc:  # a name longer than the file system allows, a loop of links
        raise SpecError(f"spec path {shown}: {exc.strerror or exc}") from None
    if path.suffix == ".toml" or exists or "/" in text:
        if is_dir:
            raise SpecError(f"spec path {shown}: is a directory, not a spec file")
        if not exists:
            raise SpecError(f"spec file not found: {shown}")
        if not is_file:
            raise SpecError(f"spec path {shown}: not a regular file")
        return path
    raise SpecError(
        f"unknown insect {_show(text, 80)}; built-in insects are {', '.join(BUILTIN_INSECTS)}, "
        "or give a path to a .toml spec file")


def load_spec(name_or_path: str | Path) -> InsectSpec:
    """Load and validate a built-in insect by name, or a spec file by path."""
    path = resolve_insect(name_or_path)
    shown = _show_path(str(path))
    try:
        size = path.stat().st_size
        if size > MAX_SPEC_BYTES:
            raise SpecError(f"{shown}: {size} bytes; a spec file may hold at most "
                            f"{MAX_SPEC_BYTES} bytes")
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise SpecError(f"{shown}: cannot read spec file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SpecError(f"{shown}: cannot read spec file: not UTF-8 ({exc.reason} at byte "
                        f"{exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{shown}: malformed TOML: {exc}") from None
    except ValueError as exc:   # an integer of more than 4300 digits
        raise SpecError(f"{shown}: malformed TOML: {exc}") from None
    except RecursionError:
        raise SpecError(f"{shown}: malformed TOML: arrays or tables nested too deeply") from None
    spec = spec_from_dict(data, origin=str(path))
    return spec if path == _builtin_path(spec.name) else _without_stale_provenance(spec)


def _builtin_path(name: str) -> Path | None:
    if name not in BUILTIN_INSECTS:
        return None
    return Path(str(resources.files("mjhover.assets").joinpath(f"{name}.toml")))


@functools.lru_cache(maxsize=len(BUILTIN_INSECTS))
def builtin_spec(name: str) -> InsectSpec:
    """A built-in insect's spec, as its file holds it (cached)."""
    path = _builtin_path(name)
    if path is None:
        raise SpecError(f"unknown insect {_show(name, 80)}; built-in insects are "
                        f"{', '.join(BUILTIN_INSECTS)}")
    return spec_from_dict(tomllib.loads(path.read_text(encoding="utf-8")), origin=str(path))


def flat_values(spec: InsectSpec) -> dict[str, Any]:
    """Every value by its dotted key (``"wing.mass_mg"``)."""
    return {f"{section}.{name}": value for section, table in spec.to_dict().items()
            for name, value in table.items()}


def _without_stale_provenance(spec: InsectSpec) -> InsectSpec:
    """Re-tag U every value that carries a built-in's literature provenance (same tag and
    source as the built-in has for that key) while its value differs from the built-in's:
    the source vouches for the built-in's value, not for the edited one."""
    values = flat_values(spec)
    builtins = {name: (builtin_spec(name), flat_values(builtin_spec(name)))
                for name in BUILTIN_INSECTS}
    sources = dict(spec.sources)
    for key, had in spec.sources.items():
        if had.tag not in LITERATURE_TAGS:
            continue
        for name, (builtin, builtin_values) in builtins.items():
            theirs = builtin_values.get(key)
            if builtin.sources.get(key) == had and theirs != values.get(key):
                sources[key] = _user_source(key, theirs, had,
                                            f"edited from the built-in {name}")
                break
    if sources == spec.sources:
        return spec
    return dataclasses.replace(spec, sources=sources)


def correction_path(name: str) -> Path:
    """The file of a named correction set."""
    if name not in CORRECTION_SETS:
        raise SpecError(f"corrections: {_show(name, 80)} is not one of "
                        f"{', '.join(CORRECTION_SETS)}")
    return Path(str(resources.files("mjhover.assets").joinpath(f"corrections_{name}.toml")))


@functools.lru_cache(maxsize=len(CORRECTION_SETS))
def correction_set(name: str) -> tuple[dict[str, Any], dict[str, Source]]:
    """The values (dotted keys) and provenance of a named correction set."""
    path = correction_path(name)
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    values: dict[str, Any] = {}
    sources: dict[str, Source] = {}
    for section, table in data.items():
        for key, raw in table.items():
            dotted = f"{section}.{key}"
            if dotted not in CORRECTION_KEYS:
                raise SpecError(f"{path}: {_show_key(dotted)}: a correction set may change only "
                                f"{', '.join(CORRECTION_KEYS)}")
            values[dotted] = _unwrap(dotted, raw, sources)
    return values, sources


def field_table() -> str:
    """The README's table of every spec field: key, unit, allowed values, meaning, reason."""
    rows = ["| key | unit | allowed | default | meaning | why this range |",
            "|---|---|---|---|---|---|"]
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            meta = f.metadata
            if meta["kind"] is bool:
                allowed = "true, false"
            elif meta["choices"]:
                allowed = ", ".join(f"`{c}`" for c in meta["choices"])
            elif meta["pattern"] is not None:
                allowed = f"`{meta['pattern'].pattern}`"
            elif meta["kind"] is str:
                allowed = f"text, at most {meta['max_len']} characters"
            else:
                allowed = _range_text(meta) + (", integer" if meta["kind"] is int else "")
            default = "required" if f.default is MISSING else (
                "r2 relation" if f.default is None else f"{f.default!r}")
            rows.append(f"| `{section}.{f.name}` | {meta['unit'] or '-'} | {allowed} | "
                        f"{default} | {meta['doc']} | {meta['why']} |")
    return "\n".join(rows)


__all__ = [
    "BUILTIN_INSECTS",
    "CORRECTION_SETS",
    "InsectSpec",
    "Source",
    "builtin_spec",
    "check_numeric_key",
    "correction_set",
    "field_table",
    "flat_values",
    "load_spec",
    "numeric_keys",
    "resolve_insect",
    "spec_from_dict",
]
