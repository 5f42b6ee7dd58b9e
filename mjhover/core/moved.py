"""Where the flat modules of mjhover 0.1 went: ``import mjhover.stability`` names the new path.

mjhover 0.1 kept its 44 modules in one folder; since 0.2 they live in subpackages that show
the layers (README, "Architecture"). An import of an old path raises ``ModuleNotFoundError``
saying where the module is now, rather than a bare "No module named". The finder answers only
for the names in ``MOVED`` and returns ``None`` (Python's "not mine") for everything else.
"""

from __future__ import annotations

import importlib.abc
import sys

#: old module -> its subpackage since 0.2 (``mjhover.<old>`` is now ``mjhover.<package>.<old>``)
MOVED: dict[str, str] = {
    **dict.fromkeys(("units", "errors", "io", "gl"), "core"),
    **dict.fromkeys(("floquet", "shooting", "events"), "numerics"),
    **dict.fromkeys(("kinematics", "planform", "model", "bodystate"), "insect"),
    **dict.fromkeys(("aero", "drive", "native", "callbacks", "handler", "guard", "simulator"),
                    "physics"),
    **dict.fromkeys(("periods", "trim", "orbit", "monodromy", "averaged", "validation",
                     "stability", "reference", "flight"), "analysis"),
    **dict.fromkeys(("point", "sweep", "continuation", "calibration"), "studies"),
    **dict.fromkeys(("task", "hover_env", "dmc", "vector_env", "control", "registration"),
                    "rl"),
    **dict.fromkeys(("render", "plots", "text", "viewer"), "viz"),
}


def new_path(old: str) -> str | None:
    """The module's path since 0.2 for an old ``mjhover.<name>``, else None."""
    package, _, name = old.partition(".")
    if package != "mjhover" or name not in MOVED:
        return None
    return f"mjhover.{MOVED[name]}.{name}"


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Raises ModuleNotFoundError naming the new path for an old mjhover module."""

    def find_spec(self, fullname, path=None, target=None):
        new = new_path(fullname)
        if new is None:
            return None
        raise ModuleNotFoundError(
            f"{fullname} moved to {new} in mjhover 0.2 (the package has subpackages now; "
            f"see the README's Architecture section): import {new}", name=fullname)


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (idempotent)."""
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
