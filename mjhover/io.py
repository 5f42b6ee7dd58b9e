"""Files and JSON: atomic writes and the JSON encoding of results (the core layer).

Every file mjhover writes goes through :func:`atomic_write`: the content is written to a
temporary file in the target's folder and renamed over the target, so a reader never sees a
half-written file and an interrupted write leaves the old file (or none) in place.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Write through a temporary file in the same folder, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary keeps the suffix: writers such as imageio pick the format from it
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}",
                               dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)   # mkstemp's 0600 would leak into the result
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: Path, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write named arrays as an ``.npz`` file atomically."""
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    return atomic_write(path, write)


def write_csv_atomic(path: Path, columns: dict[str, np.ndarray]) -> Path:
    """Write equal-length columns as CSV (header row of names) atomically."""
    names = list(columns)
    table = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])

    def write(tmp: Path) -> None:
        np.savetxt(tmp, table, delimiter=",", header=",".join(names), comments="", fmt="%.10g")

    return atomic_write(path, write)


def to_jsonable(value: Any) -> Any:
    """Numpy scalars/arrays and complex numbers to plain JSON types."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, complex | np.complexfloating):
        return {"re": float(value.real), "im": float(value.imag)}
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def dumps(value: Any) -> str:
    """Indented JSON of a result (NaN and infinity refused)."""
    return json.dumps(to_jsonable(value), indent=2, allow_nan=False) + "\n"


def write_json_atomic(path: Path, value: Any) -> Path:
    """Write :func:`dumps` of a value atomically."""
    return write_text_atomic(path, dumps(value))
