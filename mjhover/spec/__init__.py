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

The package: :mod:`~mjhover.spec.fields` (tags, ranges, one value's checks),
:mod:`~mjhover.spec.corrections` (named correction sets), :mod:`~mjhover.spec.sections`
(the section dataclasses, :class:`InsectSpec`, :func:`spec_from_dict`) and
:mod:`~mjhover.spec.files` (built-in names and spec files, :func:`load_spec`).
"""

from mjhover.spec.corrections import correction_path, correction_set
from mjhover.spec.fields import (
    ASSUMPTION_TAGS,
    BUILTIN_INSECTS,
    CIRCULATION_MODELS,
    CORRECTION_KEYS,
    CORRECTION_SETS,
    INFLOW_MODELS,
    LITERATURE_TAGS,
    TAGS,
    WING_THICKNESS_OVER_R,
    Source,
    air_load_label,
)
from mjhover.spec.files import builtin_spec, load_spec, resolve_insect
from mjhover.spec.sections import (
    SECTIONS,
    AeroSpec,
    BodySpec,
    InsectInfo,
    InsectSpec,
    KinematicsSpec,
    SimulationSpec,
    WingSpec,
    beta_shape,
    check_numeric_key,
    field_metadata,
    field_table,
    flat_values,
    numeric_keys,
    spec_from_dict,
)

__all__ = [
    "ASSUMPTION_TAGS",
    "BUILTIN_INSECTS",
    "CIRCULATION_MODELS",
    "CORRECTION_KEYS",
    "CORRECTION_SETS",
    "INFLOW_MODELS",
    "LITERATURE_TAGS",
    "SECTIONS",
    "TAGS",
    "WING_THICKNESS_OVER_R",
    "AeroSpec",
    "BodySpec",
    "InsectInfo",
    "InsectSpec",
    "KinematicsSpec",
    "SimulationSpec",
    "Source",
    "WingSpec",
    "air_load_label",
    "beta_shape",
    "builtin_spec",
    "check_numeric_key",
    "correction_path",
    "correction_set",
    "field_metadata",
    "field_table",
    "flat_values",
    "load_spec",
    "numeric_keys",
    "resolve_insect",
    "spec_from_dict",
]
