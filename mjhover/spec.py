"""Insect spec files: loading and validation.

A spec is a TOML file with the sections ``[insect]``, ``[body]``, ``[wing]``,
``[kinematics]``, ``[aero]`` and ``[simulation]``. Units are part of every key name
(``mass_mg``, ``length_mm``, ``frequency_hz``, ``..._deg``). A value is either a bare
number/string/bool, or an inline table that also carries its provenance::

    mass_mg = { value = 1648.0, tag = "V", source = "Willmott & Ellington 1997" }

Tags (docs/insects.md#1-provenance-tags): ``V`` read in a published source, ``D`` derived, ``R`` a
recollection no source confirmed, ``A`` an assumption (with the reason in ``source``),
``calibrated`` a value chosen to match a result. Built-in insects: see :data:`BUILTIN_INSECTS`;
wherever a built-in name is accepted, a path to a spec file is accepted too.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from mjhover.errors import SpecError

BUILTIN_INSECTS = ("dronefly", "hawkmoth")
TAGS = ("V", "D", "R", "A", "calibrated")
COEFFICIENT_SETS = (
    "dickinson1999",
    "berman_wang_hawkmoth",
    "berman_wang_bumblebee",
    "berman_wang_fruitfly",
)
ADDED_MASS_MODELS = ("body_fixed", "none")


def _field(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = True,
    hi_open: bool = False,
    kind: type = float,
    choices: tuple[str, ...] | None = None,
    default: Any = MISSING,
    doc: str = "",
) -> Any:
    """Dataclass field carrying its validation range (``lo``/``hi``; open or closed ends)."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "kind": kind,
            "choices": choices, "doc": doc}
    return field(default=default, metadata=meta)


@dataclass(frozen=True, kw_only=True)
class InsectInfo:
    name: str = _field(kind=str, doc="short name")
    species: str = _field(kind=str, default="", doc="Latin name")
    description: str = _field(kind=str, default="", doc="free text")


@dataclass(frozen=True, kw_only=True)
class BodySpec:
    """Body (thorax + abdomen) as one solid ellipsoid, in mg and mm."""

    mass_mg: float = _field(0, None, doc="total mass of the insect, wings included")
    length_mm: float = _field(0, None, doc="body length (ellipsoid major axis)")
    diameter_mm: float = _field(0, None, doc="body diameter (ellipsoid minor axes)")
    wing_root_offset_body_lengths: float = _field(
        0, 1, lo_open=False, hi_open=True,
        doc="distance l1 from the body CoM to the wing roots along the body axis")
    wing_root_separation_mm: float = _field(
        0, None, lo_open=False, doc="lateral distance between the two wing roots")


@dataclass(frozen=True, kw_only=True)
class WingSpec:
    """One wing: planform (Ellington beta distribution) and mass distribution."""

    length_mm: float = _field(0, None, doc="wing length R")
    mean_chord_mm: float = _field(0, None, doc="mean chord c; area of one wing S = R c")
    mass_mg: float = _field(0, None, doc="mass of one wing")
    r2_over_R: float = _field(0, 1, hi_open=True, doc="radius of the 2nd moment of area")
    r1_over_R: float = _field(
        0, 1, hi_open=True, default=None,
        doc="radius of the 1st moment of area; default r2/R = 0.929 (r1/R)^0.732")
    mass_centre_over_R: float = _field(
        1 / 3, 2 / 3, lo_open=False, doc="spanwise wing mass centre (linear density)")
    pitch_axis_chord: float = _field(
        0, 1, hi_open=True, doc="pitch axis behind the leading edge, fraction of chord")
    n_strips: int = _field(1, 200, lo_open=False, kind=int, doc="blade-element strips")


@dataclass(frozen=True, kw_only=True)
class KinematicsSpec:
    """Wing kinematics (docs/reference-model.md#1-wing-kinematics); alpha and phi_bar are
    trim initial guesses."""

    frequency_hz: float = _field(0, None, doc="wingbeat frequency n")
    stroke_amplitude_deg: float = _field(0, 180, doc="peak-to-peak stroke amplitude Phi")
    stroke_plane_angle_deg: float = _field(
        -90, 90, lo_open=False, doc="stroke plane tilt from horizontal at the reference attitude")
    body_angle_deg: float = _field(-90, 90, lo_open=False, doc="body axis angle chi")
    rotation_fraction: float = _field(0, 0.5, doc="wing flip duration, fraction of a period")
    rotation_timing: float = _field(
        -0.25, 0.25, hi_open=True, default=0.0,
        doc="flip centre after the reversal, fraction of a period (0: symmetric)")
    alpha_down_deg: float = _field(0, 90, hi_open=True, doc="initial mid-downstroke alpha")
    alpha_up_deg: float = _field(0, 90, hi_open=True, doc="initial mid-upstroke alpha")
    mean_stroke_angle_deg: float = _field(-90, 90, hi_open=True, doc="initial phi_bar")


@dataclass(frozen=True, kw_only=True)
class AeroSpec:
    """Quasi-steady blade-element aerodynamics
    (docs/reference-model.md#2-quasi-steady-aerodynamics)."""

    coefficients: str = _field(kind=str, choices=COEFFICIENT_SETS, doc="C_L, C_D set")
    air_density_kg_m3: float = _field(0, None, doc="air density rho")
    centre_of_pressure_chord: float = _field(
        0, 1, hi_open=True, doc="point of action of translational and rotational forces")
    rotational_force: bool = _field(kind=bool, doc="include the Sane & Dickinson term")
    added_mass: str = _field(kind=str, choices=ADDED_MASS_MODELS, doc="added-mass model")
    # below 1e-6 a regularised sign is a step, and 1/eps overflows near 1e-308
    lift_sign_eps: float = _field(1e-6, 1, lo_open=False,
                                  doc="tanh width on cos/sin of the angle of attack")
    rotation_sign_eps_over_U: float = _field(
        1e-6, 1, lo_open=False,
        doc="tanh width on the chordwise velocity, in units of U = 2 Phi n r2")


@dataclass(frozen=True, kw_only=True)
class SimulationSpec:
    steps_per_wingbeat: int = _field(20, 100000, lo_open=False, kind=int,
                                     doc="MuJoCo timesteps per wingbeat")
    gravity_m_s2: float = _field(0, None, lo_open=False, doc="gravitational acceleration")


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
        for key, value in overrides.items():
            section, _, name = key.partition(".")
            if section not in raw or not name:
                raise SpecError(f"{key}: unknown key; sections are {', '.join(SECTIONS)}")
            raw[section][name] = value
        return spec_from_dict(raw, origin=str(self.path or self.name), sources=self.sources)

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
        return {k: s for k, s in self.sources.items() if s.tag in ("A", "R", "calibrated")}


def _range_text(meta: dict[str, Any]) -> str:
    lo, hi = meta["lo"], meta["hi"]
    left = "(" if meta["lo_open"] or lo is None else "["
    right = ")" if meta["hi_open"] or hi is None else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    if lo is None and hi is None:
        return "any finite number"
    return f"{left}{lo_s}, {hi_s}{right}"


def _check_value(key: str, value: Any, meta: dict[str, Any]) -> Any:
    kind = meta["kind"]
    if kind is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{key}: must be true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise SpecError(f"{key}: must be a string, got {value!r}")
        choices = meta["choices"]
        if choices is not None and value not in choices:
            raise SpecError(f"{key}: {value!r} is not one of {', '.join(choices)}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(f"{key}: must be a number, got {value!r}")
    if kind is int and not float(value).is_integer():
        raise SpecError(f"{key}: must be an integer, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise SpecError(f"{key}: must be finite, got {value!r}; allowed {_range_text(meta)}")
    lo, hi = meta["lo"], meta["hi"]
    bad_lo = lo is not None and (number <= lo if meta["lo_open"] else number < lo)
    bad_hi = hi is not None and (number >= hi if meta["hi_open"] else number > hi)
    if bad_lo or bad_hi:
        raise SpecError(f"{key}: {value!r} is outside the allowed range {_range_text(meta)}")
    return int(number) if kind is int else number


def _unwrap(key: str, raw: Any, sources: dict[str, Source]) -> Any:
    """Split ``{value, tag, source}`` inline tables into the value and its provenance."""
    if not isinstance(raw, dict):
        return raw
    unknown = set(raw) - {"value", "tag", "source"}
    if unknown:
        raise SpecError(f"{key}: unknown entries {sorted(unknown)}; allowed value, tag, source")
    if "value" not in raw:
        raise SpecError(f"{key}: an inline table needs a 'value'")
    tag = raw.get("tag", "")
    if tag and tag not in TAGS:
        raise SpecError(f"{key}.tag: {tag!r} is not one of {', '.join(TAGS)}")
    if tag:
        sources[key] = Source(tag=tag, source=str(raw.get("source", "")))
    return raw["value"]


def spec_from_dict(
    data: dict[str, Any], origin: str = "<dict>", sources: dict[str, Source] | None = None
) -> InsectSpec:
    """Validate a parsed spec (sections of key/value pairs) and build an InsectSpec."""
    sources = dict(sources or {})
    if not isinstance(data, dict):
        raise SpecError(f"{origin}: a spec must be a table of sections")
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise SpecError(f"{sorted(unknown)[0]}: unknown section; allowed {', '.join(SECTIONS)}")
    built: dict[str, Any] = {}
    for section, cls in SECTIONS.items():
        table = data.get(section)
        if table is None:
            raise SpecError(f"[{section}]: missing section in {origin}")
        if not isinstance(table, dict):
            raise SpecError(f"[{section}]: must be a table")
        allowed = {f.name: f for f in fields(cls)}
        extra = set(table) - set(allowed)
        if extra:
            key = f"{section}.{sorted(extra)[0]}"
            raise SpecError(f"{key}: unknown key; allowed keys are {', '.join(allowed)}")
        kwargs = {}
        for name, f in allowed.items():
            key = f"{section}.{name}"
            if name not in table:
                if f.default is MISSING:
                    raise SpecError(f"{key}: missing key ({f.metadata['doc']})")
                kwargs[name] = f.default
                continue
            value = _unwrap(key, table[name], sources)
            kwargs[name] = _check_value(key, value, f.metadata)
        built[section] = cls(**kwargs)
    spec = InsectSpec(**built, sources=sources,
                      path=Path(origin) if origin.endswith(".toml") else None)
    _check_consistency(spec)
    return spec


def _check_consistency(spec: InsectSpec) -> None:
    """Cross-field checks that single-field ranges cannot express."""
    if spec.wing.mass_mg >= spec.body_mass_mg:
        raise SpecError(
            f"wing.mass_mg: {spec.wing.mass_mg:g} mg makes a wing heavier than the body "
            f"({spec.body_mass_mg:g} mg without wings); allowed (0, {spec.body.mass_mg / 3:g})")
    if spec.body.diameter_mm > spec.body.length_mm:
        raise SpecError(
            f"body.diameter_mm: {spec.body.diameter_mm:g} exceeds body.length_mm; "
            f"allowed (0, {spec.body.length_mm:g}]")
    r1, r2 = spec.r1_over_R, spec.wing.r2_over_R
    # A beta planform needs r1 < r2 < sqrt(r1) (positive shape parameters).
    if not (r1 < r2 < math.sqrt(r1)):
        raise SpecError(
            f"wing.r2_over_R: {r2:g} with r1/R = {r1:.4g} has no beta planform; "
            f"allowed ({r1:.4g}, {math.sqrt(r1):.4g})")


def resolve_insect(name_or_path: str | Path) -> Path:
    """Path of a built-in insect's spec, or of a user spec file."""
    text = str(name_or_path)
    if text in BUILTIN_INSECTS:
        return Path(str(resources.files("mjhover.assets").joinpath(f"{text}.toml")))
    path = Path(text)
    if path.suffix == ".toml" or path.exists() or "/" in text:
        if not path.is_file():
            raise SpecError(f"spec file not found: {text}")
        return path
    raise SpecError(
        f"unknown insect {text!r}; built-in insects are {', '.join(BUILTIN_INSECTS)}, "
        "or give a path to a .toml spec file")


def load_spec(name_or_path: str | Path) -> InsectSpec:
    """Load and validate a built-in insect by name, or a spec file by path."""
    path = resolve_insect(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: malformed TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read spec file: {exc}") from None
    return spec_from_dict(data, origin=str(path))


__all__ = [
    "BUILTIN_INSECTS",
    "InsectSpec",
    "Source",
    "load_spec",
    "resolve_insect",
    "spec_from_dict",
]
