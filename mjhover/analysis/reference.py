"""Published reference results, and the rule that decides when one applies.

A published result belongs to the insect it was computed for. :func:`identify` compares a spec
with the built-in insects value by value, and :func:`reference_for` returns a built-in's
published result only while the spec *is* that insect (docs/insects.md#7-references-by-identity):

* the insect's physical values (body, wing, kinematics, air density and gravity) must all
  equal the built-in's; one edited value (a copied ``hawkmoth.toml`` at 30 Hz) makes a
  different insect, and no published value or ratio is shown for it;
* the modelling choices (:data:`MODEL_KEYS`: the quasi-steady model's options, strips,
  timestep, the trim's initial guesses, names) may differ: the insect is the same and the
  comparison then measures the model (``model_changes`` says which differ).

References:

* Wu & Sun 2012, J. R. Soc. Interface 9:2033, Table 1: longitudinal characteristic exponents
  per wingbeat (t+ = t/T) of a model dronefly and a model hawkmoth, CFD aerodynamics, by
  Floquet and by the averaged model.
* Sun & Xiong 2005, J. Exp. Biol. 208:447: the model bumblebee's averaged-model hover
  stability with CFD derivatives: the nine non-dimensional derivatives (read from a table
  page whose attribution to this paper is inferred, tag P), the non-dimensional mass, inertia
  and gravity that make them reproduce the published eigenvalues, and the mode times.

mjhover's aerodynamics are quasi-steady, so its numbers are not expected to equal these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mjhover.spec import BUILTIN_INSECTS, InsectSpec, builtin_spec, flat_values

WU_SUN_SOURCE = "Wu & Sun 2012, J. R. Soc. Interface 9:2033, Table 1 (CFD aerodynamics)"
SUN_XIONG_SOURCE = "Sun & Xiong 2005, J. Exp. Biol. 208:447 (CFD aerodynamics, averaged model)"

WU_SUN_2012 = {
    "dronefly": {
        "floquet": [complex(0.0476, 0.0961), complex(0.0476, -0.0961), -0.0144, -0.115],
        "averaged": [complex(0.0473, 0.0940), complex(0.0473, -0.0940), -0.0147, -0.114],
    },
    "hawkmoth": {
        "floquet": [complex(0.199, 0.562), complex(0.199, -0.562), -0.103, -0.747],
        "averaged": [complex(0.253, 0.588), complex(0.253, -0.588), -0.0941, -0.715],
    },
}

#: Sun & Xiong 2005's bumblebee. Derivatives in Sun's convention (x forward, z down, pitch
#: nose-up; X+ = X / (0.5 rho U^2 S_t), M+ = M / (0.5 rho U^2 S_t c), u+ = u / U, q+ = q T).
SUN_XIONG_2005 = {
    "derivatives": {"Xu": -0.785, "Xw": 0.050, "Xq": -0.090,
                    "Zu": -0.031, "Zw": -1.033, "Zq": -0.031,
                    "Mu": 2.389, "Mw": -0.190, "Mq": -0.883},
    "derivatives_tag": "P",
    "derivatives_note": "from a J. Exp. Biol. table page whose attribution to this paper is "
                        "inferred from an exact reproduction of the published eigenvalues",
    # the non-dimensional parameters with which the derivatives reproduce the eigenvalues
    "m_plus": 84.4, "Iy_plus": 10.19, "g_plus": 0.01428,
    "mode_times_s": {"oscillatory_doubling_time_s": 0.1, "oscillatory_period_s": 0.32,
                     "fast_subsidence_half_life_s": 0.024,
                     "slow_subsidence_half_life_s": 0.37},
}

REFERENCES = {"dronefly": "wu_sun_2012", "hawkmoth": "wu_sun_2012",
              "bumblebee": "sun_xiong_2005"}

#: Keys that choose the model rather than the insect: they may differ from a built-in's
#: while its published result still applies.
MODEL_KEYS = frozenset({
    "insect.name", "insect.species", "insect.description",
    "wing.n_strips",
    "kinematics.alpha_down_deg", "kinematics.alpha_up_deg", "kinematics.mean_stroke_angle_deg",
    "aero.coefficients", "aero.centre_of_pressure_chord", "aero.rotational_force",
    "aero.lift_scale", "aero.drag_scale", "aero.rotational_scale", "aero.added_mass",
    "aero.lift_sign_eps", "aero.rotation_sign_eps_over_U", "aero.inflow",
    "aero.circulation",
    "simulation.steps_per_wingbeat", "simulation.flip_substeps",
    "simulation.flip_window_wingbeats",
})


@dataclass(frozen=True)
class Identity:
    """What a spec is, next to the built-in insects.

    ``builtin``: the built-in it was compared with (the one of the same name, else one whose
    physical values it shares), or None; ``modified``: the physical keys whose values differ
    from that built-in's; ``model_changes``: the modelling keys that differ.
    """

    builtin: str | None
    modified: tuple[str, ...] = ()
    model_changes: tuple[str, ...] = ()

    @property
    def is_builtin_insect(self) -> bool:
        """Whether the spec is the built-in insect (modelling choices aside)."""
        return self.builtin is not None and not self.modified

    def note(self) -> str | None:
        """One sentence on how the spec relates to its built-in (None for another insect)."""
        if self.builtin is None:
            return None
        if self.modified:
            shown = ", ".join(self.modified[:6]) + (", ..." if len(self.modified) > 6 else "")
            return (f"modified from the built-in {self.builtin} (changed: {shown}): a "
                    "published result applies only to the insect it was computed for, so "
                    "none is shown")
        if self.model_changes:
            return (f"the built-in {self.builtin} insect with a different model "
                    f"({', '.join(self.model_changes)}): published results are shown, and "
                    "the ratios measure the model")
        return None

    def to_dict(self) -> dict:
        return {"builtin": self.builtin, "modified": list(self.modified),
                "model_changes": list(self.model_changes),
                "is_builtin_insect": self.is_builtin_insect, "note": self.note()}


def _differences(spec: InsectSpec, builtin: InsectSpec) -> tuple[list[str], list[str]]:
    ours, theirs = flat_values(spec), flat_values(builtin)
    differ = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
    return ([k for k in differ if k not in MODEL_KEYS],
            [k for k in differ if k in MODEL_KEYS and not k.startswith("insect.")])


def identify(spec: InsectSpec) -> Identity:
    """Compare ``spec`` with the built-in insects (see the module docstring)."""
    if spec.name in BUILTIN_INSECTS:
        modified, model = _differences(spec, builtin_spec(spec.name))
        return Identity(spec.name, tuple(modified), tuple(model))
    for name in BUILTIN_INSECTS:
        modified, model = _differences(spec, builtin_spec(name))
        if not modified:
            return Identity(name, (), tuple(model))
    return Identity(None)


def _per_second(mode_times: dict[str, float]) -> list[complex]:
    """Exponents per second (pair, pair, fast, slow) from doubling times, periods and
    half-lives."""
    growth = math.log(2) / mode_times["oscillatory_doubling_time_s"]
    omega = 2 * math.pi / mode_times["oscillatory_period_s"]
    return [complex(growth, omega), complex(growth, -omega),
            -math.log(2) / mode_times["fast_subsidence_half_life_s"],
            -math.log(2) / mode_times["slow_subsidence_half_life_s"]]


def reference_for(spec: InsectSpec) -> dict | None:
    """The published result for ``spec``'s insect, or None (none published, or the spec is
    not the built-in insect: :func:`identify`)."""
    identity = identify(spec)
    if not identity.is_builtin_insect:
        return None
    kind = REFERENCES.get(identity.builtin)
    if kind == "wu_sun_2012":
        ref = WU_SUN_2012[identity.builtin]
        return {"source": WU_SUN_SOURCE, "kind": kind,
                "floquet": [complex(x) for x in ref["floquet"]],
                "averaged": [complex(x) for x in ref["averaged"]]}
    if kind == "sun_xiong_2005":
        ref = SUN_XIONG_2005
        return {"source": SUN_XIONG_SOURCE, "kind": kind,
                "derivatives": dict(ref["derivatives"]),
                "derivatives_tag": ref["derivatives_tag"],
                "derivatives_note": ref["derivatives_note"],
                "m_plus": ref["m_plus"], "Iy_plus": ref["Iy_plus"], "g_plus": ref["g_plus"],
                "mode_times_s": dict(ref["mode_times_s"]),
                "averaged_exponents_per_s": _per_second(ref["mode_times_s"])}
    return None
