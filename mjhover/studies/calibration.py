"""The calibration experiment: quasi-steady corrections fitted to CFD, tested out of sample.

docs/checks.md#4-calibration-against-cfd. Each of three declared variants of at most four
corrections (factors on the force coefficients, the centre of pressure) is fitted with
``scipy.optimize.least_squares`` to the bumblebee's nine CFD derivatives (Sun & Xiong 2005,
:data:`mjhover.analysis.reference.SUN_XIONG_2005`), and only to those: the residuals are our
derivatives minus theirs, in Sun's non-dimensional units, each at the body-fixed trim of the
corrected model. The fitted corrections are then applied, unchanged, to the dronefly and the
hawkmoth, whose Floquet and averaged exponents are compared with Wu & Sun 2012's Table 1: the
held-out test. A variant whose corrections leave an insect unable to hover says so.

The shipped correction set (``spec.CORRECTION_SETS``) is the variant :data:`SHIPPED`, written
by :func:`correction_toml`; it is never applied unless asked for
(``InsectSpec.with_corrections``, ``mjhover stability INSECT --corrections NAME``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from tqdm import tqdm

from mjhover.analysis.averaged import DERIVATIVE_NAMES, reference_scales, sun_derivatives
from mjhover.analysis.reference import SUN_XIONG_2005, SUN_XIONG_SOURCE, WU_SUN_2012, WU_SUN_SOURCE
from mjhover.analysis.stability import Options, analyse, mode_components
from mjhover.analysis.trim import body_fixed_trim
from mjhover.core.errors import MjhoverError
from mjhover.numerics.floquet import display_order
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec, load_spec

FIT_INSECT = "bumblebee"
HELD_OUT = ("dronefly", "hawkmoth")
#: the held-out analyses need the exponents only
HELD_OUT_OPTIONS = Options(checks=False, lateral=False, budget=False, cross_check=False)


@dataclass(frozen=True)
class Variant:
    """A declared set of corrections: parameter names, start, bounds, and the spec values
    they set."""

    name: str
    params: tuple[str, ...]
    start: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    values: Callable[[np.ndarray], dict[str, float]]
    description: str


VARIANTS = (
    Variant("translational_rotational_cp",
            ("translational_scale", "rotational_scale", "centre_of_pressure_chord"),
            (1.0, 1.0, 0.30), (0.2, 0.0, 0.05), (5.0, 5.0, 0.95),
            lambda p: {"aero.lift_scale": p[0], "aero.drag_scale": p[0],
                       "aero.rotational_scale": p[1], "aero.centre_of_pressure_chord": p[2]},
            "one factor on C_L and C_D, one on C_rot, and the centre of pressure"),
    Variant("lift_drag_rotational",
            ("lift_scale", "drag_scale", "rotational_scale"),
            (1.0, 1.0, 1.0), (0.2, 0.2, 0.0), (5.0, 5.0, 5.0),
            lambda p: {"aero.lift_scale": p[0], "aero.drag_scale": p[1],
                       "aero.rotational_scale": p[2]},
            "factors on C_L, C_D and C_rot"),
    Variant("rotational_cp",
            ("rotational_scale", "centre_of_pressure_chord"),
            (1.0, 0.30), (0.0, 0.05), (5.0, 0.95),
            lambda p: {"aero.rotational_scale": p[0], "aero.centre_of_pressure_chord": p[1]},
            "a factor on C_rot and the centre of pressure (the translational coefficients "
            "as measured)"),
)
#: The variant shipped as the named correction set ``sun_xiong2005_rotational``.
SHIPPED = "rotational_cp"
SHIPPED_SET = "sun_xiong2005_rotational"


def _as_values(variant: Variant, x: np.ndarray) -> dict[str, float]:
    return {k: float(v) for k, v in variant.values(np.asarray(x, dtype=float)).items()}


def derivatives_of(spec: InsectSpec) -> dict[str, float]:
    """Sun's averaged derivatives of ``spec`` at its body-fixed trim."""
    sim = Simulator(spec, "planar")
    try:
        fixed = body_fixed_trim(sim)
        return sun_derivatives(sim, fixed.kinematics, reference_scales(sim, fixed.kinematics))
    finally:
        sim.close()


def residuals(spec: InsectSpec) -> np.ndarray:
    """Our derivatives minus Sun & Xiong's, in :data:`DERIVATIVE_NAMES` order."""
    ours = derivatives_of(spec)
    return np.array([ours[k] - SUN_XIONG_2005["derivatives"][k] for k in DERIVATIVE_NAMES])


def fit(variant: Variant, base: InsectSpec | None = None) -> optimize.OptimizeResult:
    """Fit ``variant`` to the bumblebee's CFD derivatives (least squares, absolute residuals).

    Returns scipy's result with ``spec_values`` (the spec values set) and ``derivatives``
    added.
    """
    base = base or load_spec(FIT_INSECT)
    result = optimize.least_squares(
        lambda x: residuals(base.with_values(_as_values(variant, x))),
        np.array(variant.start), bounds=(variant.lower, variant.upper), diff_step=1e-3)
    result.spec_values = _as_values(variant, result.x)
    result.derivatives = dict(zip(DERIVATIVE_NAMES, result.fun + np.array(
        [SUN_XIONG_2005["derivatives"][k] for k in DERIVATIVE_NAMES]), strict=True))
    return result


def _errors(ours: np.ndarray, theirs: list[complex]) -> dict[str, float]:
    """|ours - theirs| / |theirs|, mode by mode
    (:func:`~mjhover.analysis.stability.mode_components`)."""
    ref = mode_components(theirs)
    return {k: abs(v - ref[k]) / abs(ref[k]) for k, v in mode_components(ours).items()}


def held_out(values: dict[str, float], inflow: str = "none",
             circulation: str = "quasi_steady") -> dict[str, dict]:
    """The corrected dronefly and hawkmoth (with the air-load models ``aero.inflow = inflow``
    and ``aero.circulation = circulation``) beside Wu & Sun 2012: exponents and relative
    errors per theory, or why the insect no longer hovers."""
    out = {}
    models = {"aero.inflow": inflow, "aero.circulation": circulation}
    for name in HELD_OUT:
        try:
            report = analyse(load_spec(name).with_values({**values, **models}),
                             HELD_OUT_OPTIONS)
        except MjhoverError as exc:
            out[name] = {"hovers": False, "message": str(exc)}
            continue
        report.orbit.sim.close()
        entry: dict = {"hovers": True}
        for theory, ours in (("floquet", report.floquet["exponents"]),
                             ("averaged", report.averaged["eigenvalues"])):
            entry[theory] = {"exponents": display_order(ours),
                             "rel_errors": _errors(ours, WU_SUN_2012[name][theory])}
        out[name] = entry
    return out


def experiment(progress: bool | None = False, inflow: str = "none",
               circulation: str = "quasi_steady") -> dict:
    """The whole experiment, JSON-ready: the uncorrected model and every variant, fitted and
    held out, on the air-load models ``aero.inflow = inflow`` and ``aero.circulation =
    circulation`` (docs/stateful-aero.md)."""
    base = load_spec(FIT_INSECT).with_values({"aero.inflow": inflow,
                                              "aero.circulation": circulation})
    with tqdm(total=2 * len(VARIANTS) + 1, desc="calibration", unit="step", leave=False,
              disable=None if progress is None else not progress) as bar:
        raw = residuals(base)
        out = {"fitted_to": SUN_XIONG_SOURCE, "held_out_against": WU_SUN_SOURCE,
               "fit_insect": FIT_INSECT, "shipped": SHIPPED, "shipped_set": SHIPPED_SET,
               "inflow": inflow, "circulation": circulation,
               "uncorrected": {"residual_norm": float(np.linalg.norm(raw)),
                               "held_out": held_out({}, inflow, circulation)},
               "variants": {}}
        bar.update()
        for variant in VARIANTS:
            try:
                result = fit(variant, base)
            except MjhoverError as exc:   # a trim failed inside the fit: the variant fails
                out["variants"][variant.name] = {"description": variant.description,
                                                 "success": False, "message": str(exc)}
                bar.update(2)
                continue
            bar.update()
            out["variants"][variant.name] = {
                "description": variant.description,
                "params": dict(zip(variant.params, map(float, result.x), strict=True)),
                "values": result.spec_values, "derivatives": result.derivatives,
                "residual_norm": float(np.linalg.norm(result.fun)), "nfev": int(result.nfev),
                "success": bool(result.success), "message": str(result.message),
                "held_out": held_out(result.spec_values, inflow, circulation)}
            bar.update()
    return out


def correction_toml(variant_result: dict, name: str = SHIPPED_SET,
                    variant: str = SHIPPED) -> str:
    """The correction-set file (``assets/corrections_<name>.toml``) of a fitted variant."""
    lines = [f"# Correction set {name!r}: written by `mjhover calibrate`, the fit of variant",
             f"# {variant!r} to the bumblebee's CFD derivatives ({SUN_XIONG_SOURCE}).",
             "# Never applied by default: InsectSpec.with_corrections(NAME) applies it.",
             "# docs/checks.md#4-calibration-against-cfd", "", "[aero]"]
    source = (f"fitted by mjhover calibrate (variant {variant}) to Sun & Xiong 2005's "
              f"bumblebee derivatives; residual norm {variant_result['residual_norm']:.4f}")
    for key, value in variant_result["values"].items():
        lines.append(f'{key.split(".", 1)[1]} = {{ value = {value!r}, tag = "calibrated", '
                     f'source = "{source}" }}')
    return "\n".join(lines) + "\n"
