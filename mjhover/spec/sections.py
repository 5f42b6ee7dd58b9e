"""The insect spec as validated dataclasses: one per section, and :class:`InsectSpec`.

:func:`spec_from_dict` validates a parsed spec (every missing key at once, then each value
against its field's range, then the cross-field checks) and builds the
:class:`InsectSpec`; :meth:`InsectSpec.with_values` makes a changed copy, validated the same
way. Units are part of every key name (mm, mg, Hz, deg).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

from mjhover.core.errors import SpecError
from mjhover.spec.corrections import correction_set
from mjhover.spec.fields import (
    ADDED_MASS_MODELS,
    ASSUMPTION_TAGS,
    BETA_SHAPE_RANGE,
    CHORD_OVER_LENGTH_RANGE,
    CIRCULATION_MODELS,
    COEFFICIENT_SETS,
    INFLOW_MODELS,
    MIN_WING_INERTIA_MG_MM2,
    MUJOCO_MIN_FULLINERTIA,
    NAME_PATTERN,
    WING_THICKNESS_OVER_R,
    Source,
    check_value,
    range_text,
    show,
    show_key,
    show_path,
    spec_field,
    unwrap_provenance,
    user_source,
)


@dataclass(frozen=True, kw_only=True)
class InsectInfo:
    name: str = spec_field(kind=str, max_len=64, pattern=NAME_PATTERN, doc="short name",
                       why="used in file names (plots, models): letters, digits, _ and -, "
                           "starting with a letter or digit, 1 to 64 characters")
    species: str = spec_field(kind=str, default="", doc="Latin name",
                          why="free text without control characters, at most 200 characters")
    description: str = spec_field(kind=str, default="", max_len=2000, multiline=True,
                              doc="free text",
                              why="no control characters but tab and newline, at most 2000 "
                                  "characters")


@dataclass(frozen=True, kw_only=True)
class BodySpec:
    """Body (thorax + abdomen) as one solid ellipsoid, in mg and mm."""

    mass_mg: float = spec_field(
        1e-4, 1e5, unit="mg", doc="total mass of the insect, wings included",
        why="the smallest flyers (fairyflies, about 1e-3 mg) to the heaviest (goliath "
            "beetles, tens of grams), with margins")
    length_mm: float = spec_field(
        0.05, 500, unit="mm", doc="body length (ellipsoid major axis)",
        why="fairyflies (about 0.15 mm) to the longest flying insects (under about 200 mm), "
            "with margins")
    diameter_mm: float = spec_field(
        0.01, 200, unit="mm", doc="body diameter (ellipsoid minor axes)",
        why="a slender abdomen of the smallest insects to a broad beetle; at most "
            "body.length_mm (checked)")
    wing_root_offset_body_lengths: float = spec_field(
        -0.5, 0.5, lo_open=True, hi_open=True, unit="body lengths",
        doc="distance l1 from the body CoM to the wing roots along the body axis "
            "(positive forward)",
        why="the roots sit on the body, ahead of or behind the centre of mass: -L/2 < l1 < L/2")
    wing_root_separation_mm: float = spec_field(
        0, 500, unit="mm", doc="lateral distance between the two wing roots",
        why="0 (roots on the axis) up to the longest body; no effect on longitudinal motion")


@dataclass(frozen=True, kw_only=True)
class WingSpec:
    """One wing: planform (Ellington beta distribution) and mass distribution."""

    length_mm: float = spec_field(
        0.05, 300, unit="mm", doc="wing length R",
        why="fairyflies (a few tenths of a mm) to the largest wingspans (about 300 mm: R about "
            "150 mm), with margins")
    mean_chord_mm: float = spec_field(
        0.001, 450, unit="mm", doc="mean chord c; area of one wing S = R c",
        why="bristled fairyfly blades to broad butterfly wings; c/R in [0.02, 1.5] (checked)")
    mass_mg: float = spec_field(
        1e-8, 3.3e4, unit="mg", doc="mass of one wing",
        why="fairyfly wings (about 1e-6 mg) to a third of the heaviest insect; less than the "
            "body without wings and above MuJoCo's inertia floor (checked)")
    r2_over_R: float = spec_field(
        0.3, 0.78, unit="R", doc="radius of the 2nd moment of area",
        why="real wings lie near 0.5 to 0.6; every value here has a beta planform with p, q "
            "in [0.5, 5] for some r1/R (checked for the r1/R given)")
    r1_over_R: float = spec_field(
        0.25, 0.75, default=None, unit="R",
        doc="radius of the 1st moment of area; default r2/R = 0.929 (r1/R)^0.732",
        why="real wings lie near 0.4 to 0.55; every value here has a beta planform with p, q "
            "in [0.5, 5] for some r2/R (checked)")
    mass_centre_over_R: float = spec_field(
        1 / 3, 2 / 3, unit="R", doc="spanwise wing mass centre (linear density)",
        why="a linear density that stays non-negative puts its centre within [R/3, 2R/3]")
    pitch_axis_chord: float = spec_field(
        0, 1, lo_open=True, hi_open=True, unit="chord",
        doc="pitch axis behind the leading edge, fraction of chord",
        why="the axis lies inside the chord")
    n_strips: int = spec_field(1, 200, kind=int, unit="", doc="blade-element strips",
                           why="at least one strip; beyond 200 the sums no longer change "
                               "and the model grows")


@dataclass(frozen=True, kw_only=True)
class KinematicsSpec:
    """Wing kinematics (docs/reference-model.md#1-wing-kinematics); alpha and phi_bar are
    trim initial guesses."""

    frequency_hz: float = spec_field(
        0.5, 5000, unit="Hz", doc="wingbeat frequency n",
        why="large butterflies and moths (about 5 Hz) to midges (about 1000 Hz), with margins")
    stroke_amplitude_deg: float = spec_field(
        10, 180, unit="deg", doc="peak-to-peak stroke amplitude Phi",
        why="mosquitoes (about 40 deg) to wings clapping at both reversals (180 deg)")
    stroke_plane_angle_deg: float = spec_field(
        -90, 90, unit="deg", doc="stroke plane tilt from horizontal at the reference attitude",
        why="a tilt beyond 90 deg is the same plane flipped")
    body_angle_deg: float = spec_field(-90, 90, unit="deg", doc="body axis angle chi",
                                   why="nose up or down, at most vertical")
    rotation_fraction: float = spec_field(
        0.05, 0.5, unit="period", doc="wing flip duration, fraction of a period",
        why="insects flip over 10 to 40 % of a period; two flips fill the period at 0.5")
    rotation_timing: float = spec_field(
        -0.25, 0.25, hi_open=True, default=0.0, unit="period",
        doc="flip centre after the reversal, fraction of a period (0: symmetric)",
        why="a quarter period either way puts the flip at mid-stroke")
    alpha_down_deg: float = spec_field(0, 90, lo_open=True, hi_open=True, unit="deg",
                                   doc="initial mid-downstroke alpha",
                                   why="trim's initial guess: a positive angle of attack")
    alpha_up_deg: float = spec_field(0, 90, lo_open=True, hi_open=True, unit="deg",
                                 doc="initial mid-upstroke alpha",
                                 why="trim's initial guess: a positive angle of attack")
    mean_stroke_angle_deg: float = spec_field(-90, 90, lo_open=True, hi_open=True, unit="deg",
                                          doc="initial phi_bar",
                                          why="trim's initial guess: the stroke stays beside "
                                              "the body")


@dataclass(frozen=True, kw_only=True)
class AeroSpec:
    """Quasi-steady blade-element aerodynamics
    (docs/reference-model.md#2-quasi-steady-aerodynamics)."""

    coefficients: str = spec_field(kind=str, choices=COEFFICIENT_SETS, doc="C_L, C_D set",
                               why="the measured sets mjhover implements")
    air_density_kg_m3: float = spec_field(
        0.01, 20, unit="kg/m^3", doc="air density rho",
        why="air at 30 km altitude (0.018) to dense gases such as SF6 (6) with margins; sea "
            "level 1.225")
    centre_of_pressure_chord: float = spec_field(
        0, 1, lo_open=True, hi_open=True, unit="chord",
        doc="point of action of translational and rotational forces",
        why="the point lies inside the chord")
    rotational_force: bool = spec_field(kind=bool, doc="include the Sane & Dickinson term",
                                    why="true or false")
    lift_scale: float = spec_field(
        0, 10, default=1.0, unit="", doc="factor on the translational lift coefficient C_L",
        why="1: the measured set; 0 switches lift off (the derivative budget); a correction "
            "beyond 10 is no longer the measured set")
    drag_scale: float = spec_field(
        0, 10, default=1.0, unit="", doc="factor on the translational drag coefficient C_D",
        why="as aero.lift_scale")
    rotational_scale: float = spec_field(
        0, 10, default=1.0, unit="", doc="factor on the rotational force coefficient C_rot",
        why="as aero.lift_scale")
    added_mass: str = spec_field(kind=str, choices=ADDED_MASS_MODELS, doc="added-mass model",
                             why="the models mjhover implements")
    inflow: str = spec_field(
        kind=str, choices=INFLOW_MODELS, default="none",
        doc="induced inflow: none (quasi-steady) or momentum (a momentum-theory inflow state "
            "over the stroke-plane disc whose change from hover acts on the wings, "
            "docs/stateful-aero.md)",
        why="the models mjhover implements")
    circulation: str = spec_field(
        kind=str, choices=CIRCULATION_MODELS, default="quasi_steady",
        doc="bound circulation: quasi_steady, or wagner (Jones' two-state Wagner lag on the "
            "change of each wing's circulation from its flapping's own, docs/stateful-aero.md)",
        why="the models mjhover implements")
    lift_sign_eps: float = spec_field(
        1e-6, 1, unit="", doc="tanh width on cos/sin of the angle of attack",
        why="below 1e-6 a regularised sign is a step (and 1/eps overflows near 1e-308)")
    rotation_sign_eps_over_U: float = spec_field(
        1e-6, 1, unit="U", doc="tanh width on the chordwise velocity, in units of U = 2 Phi n r2",
        why="below 1e-6 a regularised sign is a step (and 1/eps overflows near 1e-308)")


@dataclass(frozen=True, kw_only=True)
class SimulationSpec:
    steps_per_wingbeat: int = spec_field(
        20, 100000, kind=int, doc="timesteps per wingbeat (outer steps of the step grid)",
        why="RK4 needs about 20 steps to follow a flip; beyond 1e5 one wingbeat takes seconds")
    flip_substeps: int = spec_field(
        1, 64, kind=int, default=1,
        doc="MuJoCo steps each timestep within simulation.flip_window_wingbeats of a wing "
            "flip is flown as (1: a uniform grid)",
        why="1 is the uniform grid; beyond 64 a refined step costs more than a finer uniform "
            "grid would")
    flip_window_wingbeats: float = spec_field(
        0, 0.25, default=0.0, unit="T",
        doc="half-width of the refined window around each wing flip (the stroke reversals "
            "plus kinematics.rotation_timing), in wingbeats",
        why="0: no refined steps; beyond a quarter wingbeat the windows cover the whole "
            "wingbeat")
    gravity_m_s2: float = spec_field(0, 50, unit="m/s^2", doc="gravitational acceleration",
                                 why="weightless (0: no hover trim, which needs weight) to "
                                     "about 5 g")


SECTIONS: dict[str, type] = {
    "insect": InsectInfo,
    "body": BodySpec,
    "wing": WingSpec,
    "kinematics": KinematicsSpec,
    "aero": AeroSpec,
    "simulation": SimulationSpec,
}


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
            raise SpecError(f"overrides: must be a dict of dotted keys, got {show(overrides)}")
        for key, value in overrides.items():
            if not isinstance(key, str):
                raise SpecError(f"{show(key)}: a key must be a string like 'wing.mass_mg'")
            section, _, name = key.partition(".")
            if section not in raw or not name:
                raise SpecError(f"{show_key(key)}: unknown key; sections are "
                                f"{', '.join(SECTIONS)}")
            raw[section][name] = value
        sources = dict(self.sources)
        for key, value in overrides.items():
            section, _, name = key.partition(".")
            if getattr(getattr(self, section), name, value) != value:
                sources[key] = user_source(key, getattr(getattr(self, section), name),
                                            self.sources.get(key), "set by the user")
        return spec_from_dict(raw, origin=str(self.path or self.name), sources=sources,
                              path=self.path)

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


def spec_from_dict(
    data: dict[str, Any], origin: str = "<dict>", sources: dict[str, Source] | None = None,
    path: str | Path | None = None,
) -> InsectSpec:
    """Validate a parsed spec (sections of key/value pairs) and build an InsectSpec.

    ``origin`` names the data in messages; ``path`` is the file it was read from, whatever
    its suffix (the spec's :attr:`~InsectSpec.path`, an input no output may overwrite).
    All missing sections and keys are reported at once, in one line; any other problem is
    reported for the first field that has it.
    """
    sources = dict(sources or {})
    path = None if path is None else Path(path)
    origin = show_path(str(origin))
    if not isinstance(data, dict):
        raise SpecError(f"{origin}: a spec must be a table of sections")
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise SpecError(f"{show_key(sorted(unknown, key=repr)[0])}: unknown section; "
                        f"allowed {', '.join(SECTIONS)}")
    missing: list[str] = []
    for section, cls in SECTIONS.items():
        table = data.get(section)
        if table is None:
            missing.append(f"[{section}]")
            continue
        if not isinstance(table, dict):
            raise SpecError(f"[{section}]: must be a table, got {show(table)}")
        allowed = {f.name: f for f in fields(cls)}
        extra = set(table) - set(allowed)
        if extra:
            key = f"{section}.{show_key(sorted(extra, key=repr)[0])}"
            raise SpecError(f"{key}: unknown key; allowed keys are {', '.join(allowed)}")
        missing += [f"{section}.{name}" for name, f in allowed.items()
                    if name not in table and f.default is MISSING]
    if len(missing) == 1 and missing[0].startswith("["):
        raise SpecError(f"{missing[0]}: missing section in {origin}")
    if len(missing) == 1:
        doc = field_metadata(missing[0])["doc"]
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
            value = unwrap_provenance(key, table[f.name], sources)
            kwargs[f.name] = check_value(key, value, f.metadata)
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


def field_metadata(key: str) -> Mapping[str, Any]:
    """The metadata of the spec field ``key`` (``section.field``: its range ``lo``/``hi``,
    ``kind``, ``unit``, ``doc``, ...; :func:`~mjhover.spec.fields.spec_field`)."""
    section, _, name = key.partition(".")
    return {f.name: f for f in fields(SECTIONS[section])}[name].metadata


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
        raise SpecError(f"{show_key(key)}: unknown key; a key is SECTION.FIELD with SECTION "
                        f"one of {', '.join(SECTIONS)}")
    noun = "numeric" if int in kinds else "real-valued"
    metas = {f.name: f.metadata for f in fields(SECTIONS[section])}
    allowed = ", ".join(numeric_keys(section, kinds)) or "none"
    if name not in metas:
        raise SpecError(f"{show_key(key)}: unknown key; the {noun} keys of [{section}] are "
                        f"{allowed}")
    meta = metas[name]
    if meta["kind"] not in kinds:
        what = ("true or false" if meta["kind"] is bool else
                "an integer" if meta["kind"] is int else
                f"one of {', '.join(meta['choices'])}" if meta["choices"] else "text")
        raise SpecError(f"{key}: not a {noun} field ({what}); the {noun} keys of "
                        f"[{section}] are {allowed}")
    return key


def flat_values(spec: InsectSpec) -> dict[str, Any]:
    """Every value by its dotted key (``"wing.mass_mg"``)."""
    return {f"{section}.{name}": value for section, table in spec.to_dict().items()
            for name, value in table.items()}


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
                allowed = range_text(meta) + (", integer" if meta["kind"] is int else "")
            default = "required" if f.default is MISSING else (
                "r2 relation" if f.default is None else f"{f.default!r}")
            rows.append(f"| `{section}.{f.name}` | {meta['unit'] or '-'} | {allowed} | "
                        f"{default} | {meta['doc']} | {meta['why']} |")
    return "\n".join(rows)
