"""The ``mjhover`` console script: the CLI, with a clear line where MuJoCo cannot even load.

MuJoCo reads ``MUJOCO_GL`` when it is imported and raises on a value it does not know, before
any of the command line runs; this entry point turns that into one line and exit 2. It
imports the CLI inside :func:`main` for that reason alone.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``mjhover``; a ``MUJOCO_GL`` that MuJoCo refuses is one line and exit 2."""
    try:
        from mjhover.cli import main as cli_main
    except RuntimeError as exc:
        if "MUJOCO_GL" not in str(exc):
            raise
        value = os.environ.get("MUJOCO_GL", "")
        print(f"mjhover: error: MUJOCO_GL: {value!r} is not an OpenGL backend MuJoCo knows; "
              "allowed egl, osmesa, glfw (Linux), cgl (macOS), wgl (Windows), or unset",
              file=sys.stderr)
        return 2
    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
