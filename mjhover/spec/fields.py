"""Spec fields: provenance tags, value ranges, and the checks of one value.

Every field of a spec section is a dataclass field made by :func:`spec_field`, whose metadata
hold its allowed range (open or closed ends), kind, unit, meaning and why the range is what it
is. :func:`check_value` validates one value against them; :func:`unwrap_provenance` splits a
``{value, tag, source}`` inline table into the value and its :class:`Source`. The ``show_*``
helpers write a user's value into an error message safely (never a 400-digit number, never a
recursive repr). The package's docstring (:mod:`mjhover.spec`) describes the file format.
"""

from __future__ import annotations

import math
import re
from dataclasses import MISSING, dataclass, field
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


#: Induced-inflow models (docs/stateful-aero.md): none (quasi-steady), or one momentum-theory
#: inflow state over the stroke-plane disc.
INFLOW_MODELS = ("none", "momentum")


#: Circulation models (docs/stateful-aero.md, section 7):
#: quasi_steady, or Jones' two-state Wagner lag on the change of each wing's circulation.
CIRCULATION_MODELS = ("quasi_steady", "wagner")


def air_load_label(inflow: str = "none", circulation: str = "quasi_steady") -> str:
    """The air-load model's short name in tables and plots: "QS", "QS + momentum inflow",
    "QS + Wagner lag" or "QS + momentum inflow + Wagner lag"."""
    parts = ["QS"] + (["momentum inflow"] if inflow != "none" else []) + (
        ["Wagner lag"] if circulation != "quasi_steady" else [])
    return " + ".join(parts)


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


def spec_field(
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
class Source:
    """Provenance of one spec value."""

    tag: str
    source: str


def user_source(key: str, old: Any, had: Source | None, how: str) -> Source:
    """The provenance of a value that replaced ``old`` (which had ``had``): tag U."""
    was = f"; was {old!r}" + (f" [{had.tag}: {had.source}]" if had else "")
    return Source(tag="U", source=f"{how}{was}"[:2000])


def number_text(x: float) -> str:
    """Short where that is exact (1e-08, 0.05), all digits otherwise (1/3)."""
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


def range_text(meta: dict[str, Any]) -> str:
    lo, hi = meta["lo"], meta["hi"]
    left = "(" if meta["lo_open"] or lo is None else "["
    right = ")" if meta["hi_open"] or hi is None else "]"
    lo_s = "-inf" if lo is None else number_text(lo)
    hi_s = "inf" if hi is None else number_text(hi)
    if lo is None and hi is None:
        return "any finite number"
    return f"{left}{lo_s}, {hi_s}{right}"


def show(value: Any, limit: int = 40) -> str:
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


def show_key(key: Any) -> str:
    """A key as the message names it: as is when it is a short printable name."""
    if isinstance(key, str) and key.isprintable() and 0 < len(key) <= 80:
        return key
    return show(key, 80)


def show_path(text: str) -> str:
    if text.isprintable() and len(text) <= 200:
        return text
    return show(text, 200)


def to_float(key: str, value: Any, meta: dict[str, Any]) -> float:
    try:
        return float(value)
    except OverflowError:   # an integer beyond the doubles
        raise SpecError(f"{key}: {show(value)} is outside the allowed range "
                        f"{range_text(meta)}") from None


def check_string(key: str, value: Any, meta: dict[str, Any]) -> str:
    if not isinstance(value, str):
        raise SpecError(f"{key}: must be a string, got {show(value)}")
    choices = meta["choices"]
    if choices is not None:
        if value not in choices:
            raise SpecError(f"{key}: {show(value)} is not one of {', '.join(choices)}")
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
        raise SpecError(f"{key}: {show(value)} is not a name of 1 to 64 letters, digits, "
                        "'_' or '-' starting with a letter or digit")
    return value


def check_value(key: str, value: Any, meta: dict[str, Any]) -> Any:
    kind = meta["kind"]
    if kind is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{key}: must be true or false, got {show(value)}")
        return value
    if kind is str:
        return check_string(key, value, meta)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(f"{key}: must be a number, got {show(value)}; allowed "
                        f"{range_text(meta)}")
    number = to_float(key, value, meta)
    if not math.isfinite(number):
        raise SpecError(f"{key}: must be finite, got {show(value)}; allowed {range_text(meta)}")
    if kind is int and not number.is_integer():
        raise SpecError(f"{key}: must be an integer, got {show(value)}; allowed "
                        f"{range_text(meta)}")
    lo, hi = meta["lo"], meta["hi"]
    bad_lo = lo is not None and (number <= lo if meta["lo_open"] else number < lo)
    bad_hi = hi is not None and (number >= hi if meta["hi_open"] else number > hi)
    if bad_lo or bad_hi:
        raise SpecError(f"{key}: {show(value)} is outside the allowed range {range_text(meta)}")
    return int(number) if kind is int else number


def unwrap_provenance(key: str, raw: Any, sources: dict[str, Source]) -> Any:
    """Split ``{value, tag, source}`` inline tables into the value and its provenance."""
    if not isinstance(raw, dict):
        return raw
    unknown = set(raw) - {"value", "tag", "source"}
    if unknown:
        shown = ", ".join(show_key(k) for k in sorted(unknown, key=repr)[:5])
        raise SpecError(f"{key}: unknown entries {shown}; allowed value, tag, source")
    if "value" not in raw:
        raise SpecError(f"{key}: an inline table needs a 'value'")
    tag = raw.get("tag", "")
    if not isinstance(tag, str) or (tag and tag not in TAGS):
        raise SpecError(f"{key}.tag: {show(tag)} is not one of {', '.join(TAGS)}")
    source = raw.get("source", "")
    check_string(f"{key}.source", source, SOURCE_META)
    if tag:
        sources[key] = Source(tag=tag, source=source)
    return raw["value"]


SOURCE_META = {"choices": None, "max_len": 2000, "multiline": False, "pattern": None}
