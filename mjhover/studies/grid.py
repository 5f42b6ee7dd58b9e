"""The points of a study, from texts: ranges of dotted spec keys and CSV files.

* :func:`parse_interval`: ``KEY=START:STOP``, a continuation's range;
* :func:`parse_range`: ``KEY=START:STOP:NUM``, NUM values from START to STOP
  (``numpy.linspace``), and :func:`grid`, the product of one or two such ranges, the first
  key outer;
* :func:`read_points`: the rows of a CSV file whose header names the keys (joint changes,
  such as the frequency with the stroke amplitude at constant reference speed).

Every key of a grid or a CSV file must be a numeric spec field, and every point a valid
spec: both are checked before any work (:func:`check_points`). A malformed text is a
:class:`~mjhover.core.errors.ParameterError` naming the parameter (``ranges``, ``path``) and
the form allowed; a bad key or value, a :class:`~mjhover.core.errors.SpecError` naming the
key and its allowed range.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from mjhover.core.errors import ParameterError, SpecError
from mjhover.spec import InsectSpec, check_numeric_key

#: keys of a grid (one or two ranges)
MAX_GRID_KEYS = 2
#: points of one study (a grid's product, or a CSV's rows)
MAX_POINTS = 100_000
#: bytes of a CSV points file
MAX_POINTS_FILE_BYTES = 16 << 20
#: characters of a user's text that a message shows
SHOWN_CHARS = 80
#: characters of a user's value that a message quotes
QUOTED_CHARS = 40
RANGE_FORM = "KEY=START:STOP:NUM (e.g. kinematics.frequency_hz=150:180:4)"
INTERVAL_FORM = "KEY=START:STOP (e.g. body.mass_mg=1500:1800)"


def shown(text: str) -> str:
    """A user's text as a message shows it: as it is, or quoted and shortened."""
    return text if text.isprintable() and len(text) <= SHOWN_CHARS else repr(text[:SHOWN_CHARS])


def _quoted(text: str) -> str:
    """A user's value as a message shows it: quoted, at most 40 characters."""
    return repr(text[:QUOTED_CHARS]) + ("..." if len(text) > QUOTED_CHARS else "")


def _parse_finite(text: str) -> float | None:
    """A finite float, or None."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


def _split(text: str, parts: int, form: str, name: str) -> tuple[str, list[str]]:
    """``KEY=A:B[:C]`` -> (KEY, its ``parts`` values as texts); ParameterError naming
    ``name`` unless of that form."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    values = rest.split(":")
    if not sep or not key or len(values) != parts:
        raise ParameterError(f"{name}: {shown(text)} is not of the form {form}")
    return key, values


def _start_stop(key: str, texts: Sequence[str], form: str, name: str) -> tuple[float, float]:
    """START and STOP as finite floats, else ParameterError naming ``name`` and the key."""
    numbers = []
    for which, given in zip(("START", "STOP"), texts, strict=True):
        value = _parse_finite(given)
        if value is None:
            raise ParameterError(f"{name} {key}: {which} {_quoted(given.strip())} is not a "
                                 f"finite number; allowed {form}")
        numbers.append(value)
    return numbers[0], numbers[1]


def parse_interval(text: str) -> tuple[str, float, float]:
    """``"body.mass_mg=1500:1800"`` -> ``("body.mass_mg", 1500.0, 1800.0)``; the key is not
    checked (the study that uses it does), the numbers must be finite."""
    key, parts = _split(text, 2, INTERVAL_FORM, "interval")
    start, stop = _start_stop(key, parts, INTERVAL_FORM, "interval")
    return key, start, stop


def parse_range(text: str) -> tuple[str, list[float]]:
    """``"KEY=START:STOP:NUM"`` -> ``(KEY, NUM values from START to STOP)`` (``linspace``;
    NUM = 1 gives START). The key is checked (:func:`~mjhover.spec.check_numeric_key`), the
    values are not."""
    key, parts = _split(text, 3, RANGE_FORM, "ranges")
    check_numeric_key(key)
    start, stop = _start_stop(key, parts[:2], RANGE_FORM, "ranges")
    try:
        num = int(parts[2])
    except ValueError:
        num = 0
    if not 1 <= num <= MAX_POINTS:
        raise ParameterError(f"ranges {key}: NUM {_quoted(parts[2].strip())} is not an "
                             f"integer; allowed 1 to {MAX_POINTS}")
    return key, [float(v) for v in np.linspace(start, stop, num)]


def grid(spec: InsectSpec, ranges: Sequence[str]) -> tuple[tuple[str, ...], list[dict]]:
    """The keys and points of a grid in one or two ``KEY=START:STOP:NUM`` ranges (the full
    product, the first key outer), every point checked against the spec's ranges."""
    if not 1 <= len(ranges) <= MAX_GRID_KEYS:
        raise ParameterError(f"ranges: {len(ranges)} given; allowed 1 or {MAX_GRID_KEYS}")
    axes = [parse_range(text) for text in ranges]
    keys = tuple(key for key, _ in axes)
    if len(set(keys)) < len(keys):
        raise ParameterError(f"ranges: {keys[0]} is given twice")
    count = int(np.prod([len(values) for _, values in axes]))
    if count > MAX_POINTS:
        raise ParameterError(f"ranges: {count} points; allowed at most {MAX_POINTS}")
    points = [{keys[0]: a} for a in axes[0][1]]
    if len(axes) == 2:
        points = [{keys[0]: p[keys[0]], keys[1]: b} for p in points for b in axes[1][1]]
    check_points(spec, points)
    return keys, points


def read_points(spec: InsectSpec, path: str | Path) -> tuple[tuple[str, ...], list[dict]]:
    """The keys (header) and points (rows) of a CSV file, every one checked; errors name the
    file and the line."""
    where = f"path: {shown(str(path))}"
    try:
        size = Path(path).stat().st_size
        if size > MAX_POINTS_FILE_BYTES:
            raise ParameterError(f"{where}: {size} bytes; allowed at most "
                                 f"{MAX_POINTS_FILE_BYTES}")
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ParameterError(f"{where}: cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ParameterError(f"{where}: is not UTF-8 text") from None
    reader = csv.reader(io.StringIO(text))
    keys: tuple[str, ...] = ()
    points: list[dict] = []
    try:
        for row in reader:
            line = f"{where}, line {reader.line_num}"
            if not row:
                continue
            cells = [cell.strip() for cell in row]
            if not keys:
                keys = _header(cells, line)
                continue
            if len(cells) != len(keys):
                raise ParameterError(f"{line}: {len(cells)} values for the {len(keys)} keys "
                                     "of the header")
            point = {}
            for key, cell in zip(keys, cells, strict=True):
                value = _parse_finite(cell)
                if value is None:
                    raise ParameterError(f"{line}: {key}: {_quoted(cell)} is not a finite "
                                         "number")
                point[key] = value
            _check_point(spec, point, line)
            points.append(point)
            if len(points) > MAX_POINTS:
                raise ParameterError(f"{line}: more than {MAX_POINTS} points")
    except csv.Error as exc:
        raise ParameterError(f"{where}, line {reader.line_num}: not CSV: {exc}") from None
    if not keys:
        raise ParameterError(f"{where}: empty; the first line names the keys, e.g. "
                             "kinematics.frequency_hz,kinematics.stroke_amplitude_deg")
    if not points:
        raise ParameterError(f"{where}: a header and no points; one row per point")
    return keys, points


def _header(cells: list[str], line: str) -> tuple[str, ...]:
    for j, key in enumerate(cells):
        if not key:
            raise ParameterError(f"{line}: column {j + 1} of the header has no key")
        try:
            check_numeric_key(key)
        except SpecError as exc:   # a bad header of the points file: the argument ``path``
            raise ParameterError(f"{line}: {exc}") from None
        if key in cells[:j]:
            raise ParameterError(f"{line}: {key} is given twice")
    return tuple(cells)


def _check_point(spec: InsectSpec, point: dict[str, float], where: str | None = None) -> None:
    try:
        spec.with_values(point)
    except SpecError as exc:
        if where is None:
            raise
        raise ParameterError(f"{where}: {exc}") from None   # a row of the file ``path``


def check_points(spec: InsectSpec, points: Iterable[dict[str, float]]) -> None:
    """Each point (dotted keys to numbers) gives a valid spec, else the spec's SpecError."""
    for point in points:
        for key in point:
            check_numeric_key(key)
        _check_point(spec, point)


__all__ = [
    "INTERVAL_FORM",
    "MAX_GRID_KEYS",
    "MAX_POINTS",
    "RANGE_FORM",
    "check_points",
    "grid",
    "parse_interval",
    "parse_range",
    "read_points",
]
