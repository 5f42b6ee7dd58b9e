"""Build step for the optional compiled aerodynamics (mjhover/physics/_qsaero.c).

Everything else is declared in pyproject.toml. The extension is optional: without a C
compiler (or MuJoCo's headers) the build skips it and mjhover runs on its numpy backend.
It is a plain shared library loaded with ctypes, compiled against the headers that ship in
the mujoco-core wheel; its MuJoCo symbols resolve against the libmujoco that the mujoco Python
package has already loaded.
"""

from __future__ import annotations

import os
import sys

from setuptools import Extension, setup


def mujoco_include() -> list[str]:
    """The include folder of the mujoco-core wheel (a build requirement), if present."""
    for entry in sys.path:
        folder = os.path.join(entry, "mujoco", "include")
        if os.path.isfile(os.path.join(folder, "mujoco", "mujoco.h")):
            return [folder]
    return []   # no headers: the optional build fails and is skipped


setup(
    ext_modules=[
        Extension(
            "mjhover.physics._qsaero",
            sources=["mjhover/physics/_qsaero.c"],
            depends=["mjhover/physics/_qsaero.h", "mjhover/physics/_qsaero_kernels.h"],
            include_dirs=mujoco_include(),
            extra_compile_args=["-O3", "-std=c99", "-D_GNU_SOURCE", "-fno-fast-math",
                                "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=fast"],
            optional=True,
        )
    ]
)
