"""Published reference exponents, always shown beside mjhover's own and labelled.

Wu & Sun 2012, J. R. Soc. Interface 9:2033, Table 1: longitudinal characteristic exponents per
wingbeat (t+ = t/T) of a model dronefly and a model hawkmoth, with CFD aerodynamics. mjhover's
aerodynamics are quasi-steady, so its numbers are not expected to equal these.
"""

from __future__ import annotations

SOURCE = "Wu & Sun 2012, J. R. Soc. Interface 9:2033, Table 1 (CFD aerodynamics)"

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


def reference_for(name: str) -> dict | None:
    """Wu & Sun's exponents for a built-in insect, or None."""
    ref = WU_SUN_2012.get(name)
    if ref is None:
        return None
    return {"source": SOURCE, "floquet": [complex(x) for x in ref["floquet"]],
            "averaged": [complex(x) for x in ref["averaged"]]}
