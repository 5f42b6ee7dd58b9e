"""Parameter sweeps: many independent points, each a full analysis (:func:`analyse_point`).

The points come from a grid in one or two dotted spec keys (:func:`grid`, from
``KEY=START:STOP:NUM`` texts: ``numpy.linspace``, the first key outer) or from the rows of a
CSV file whose header names the keys (:func:`read_points`; joint changes, such as the
frequency with the stroke amplitude at constant reference speed). Every key must be a
numeric spec field, and every point a valid spec: both are checked before any work, and a
bad one is a :class:`~mjhover.core.errors.SpecError` naming the key and its allowed range.

:func:`run_sweep` runs the points on a local ``concurrent.futures.ProcessPoolExecutor``
(``jobs`` workers, default the cores of the process) or on Ray (``ray=True``; the optional
``ray`` extra). The cores are shared out, so that no worker oversubscribes the machine:
``mjhover.analysis.periods.threads()`` counts the cores a process may use, and a worker's batched
rollouts use that many threads, so each local worker is pinned (``os.sched_setaffinity``) to
its own share of the cores (workers x threads = cores), and each Ray task, which asks Ray for
one CPU, to one core that no other mjhover task on its machine holds (a lock file per core).
Threads never change mjhover's numbers, so every way of running a sweep gives bitwise the
same records. (Where ``os.sched_setaffinity`` does not exist, macOS and Windows, nothing is
pinned, and every worker's rollouts use every core.)

The folder (``out``) receives:

* ``sweep.json``: the manifest (insect, the spec's values, body, keys, points), written
  before the work starts;
* ``points.jsonl``: one record per completed point, with its ``index``, in point order,
  rewritten atomically after each point (for sweeps of many thousands of points, less
  often, so that rewriting takes at most about a tenth of the time), and when the sweep is
  interrupted: an interrupted sweep leaves a valid file;
* ``points.csv``: the records flattened (:func:`~mjhover.studies.point.flat_record`), at the end.

A sweep is resumable: the points already in the folder's ``points.jsonl`` are skipped (failed
ones too), when its manifest is the same; a folder holding another sweep is refused. The
records travel as JSON, so a resumed sweep writes byte-identical files to an uninterrupted
one. A point whose trim or orbit fails, or whose worker raises any exception, is recorded
(``converged: false`` and the message) and the sweep goes on, and so is a point whose worker
process is killed (a crash in C, the out-of-memory killer; a fresh worker takes its place).
A worker terminated by SIGTERM, SIGINT or SIGHUP, or one that exits (it could not start),
stops the sweep (:class:`SweepStopped`) without recording its point, so that a rerun
resumes it; the local workers ignore SIGINT (Ctrl-C is the parent's: it stops the sweep once
the points in flight are done).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import multiprocessing
import os
import signal
import tempfile
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mjhover.analysis.periods import threads
from mjhover.core.errors import MjhoverError, SpecError
from mjhover.core.io import check_output_folder, dumps, to_jsonable, write_text_atomic
from mjhover.spec import InsectSpec, check_numeric_key
from mjhover.studies.point import BODIES, analyse_point, csv_text, failed_record, jsonl_text

MANIFEST = "sweep.json"
RECORDS = "points.jsonl"
TABLE = "points.csv"
#: keys of a grid (one or two ``--param``)
MAX_GRID_KEYS = 2
#: points of one sweep (a grid's product, or a CSV's rows)
MAX_POINTS = 100_000
#: bytes of a ``--points`` file
MAX_POINTS_FILE_BYTES = 16 << 20
RANGE_FORM = "KEY=START:STOP:NUM (e.g. kinematics.frequency_hz=150:180:4)"
RAY_INSTALL = 'pip install -e ".[ray]"'


class SweepStopped(MjhoverError, RuntimeError):
    """A worker process was terminated (SIGTERM, say) or could not start: the sweep
    stopped, its completed points kept; a rerun resumes it."""

    exit_code = 1


@dataclass
class SweepResult:
    """The outcome of :func:`run_sweep`, in scipy's shape.

    ``records`` are the points' records as JSON gives them back (complex values as
    ``{"re", "im"}``, non-finite numbers as None), each with its ``index``, in point order;
    ``success`` is True when every point converged; ``nskipped`` counts the points found
    already done in the folder.
    """

    records: list[dict]
    keys: tuple[str, ...]
    success: bool
    nfailed: int
    nskipped: int
    message: str
    folder: Path

    @property
    def failed(self) -> list[int]:
        """The indices of the points that did not converge."""
        return [r["index"] for r in self.records if not r["converged"]]


def plural(n: int, word: str = "point") -> str:
    """``"1 point"``, ``"3 points"``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


# -- keys and points ----------------------------------------------------------------------

def _shown(text: str) -> str:
    return text if text.isprintable() and len(text) <= 80 else repr(text[:80])


def _quoted(text: str) -> str:
    """A user's value as a message shows it: quoted, at most 40 characters."""
    return repr(text[:40]) + ("..." if len(text) > 40 else "")


def _number(text: str) -> float | None:
    """A finite float, or None."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


def parse_range(text: str) -> tuple[str, list[float]]:
    """``"KEY=START:STOP:NUM"`` -> ``(KEY, NUM values from START to STOP)`` (``linspace``;
    NUM = 1 gives START). The key is checked (:func:`~mjhover.spec.check_numeric_key`), the
    values are not."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    parts = rest.split(":")
    if not sep or not key or len(parts) != 3:
        raise SpecError(f"--param: {_shown(text)} is not of the form {RANGE_FORM}")
    check_numeric_key(key)
    start, stop = _number(parts[0]), _number(parts[1])
    for name, given, value in (("START", parts[0], start), ("STOP", parts[1], stop)):
        if value is None:
            raise SpecError(f"--param {key}: {name} {_quoted(given.strip())} is not a finite "
                            f"number; allowed {RANGE_FORM}")
    try:
        num = int(parts[2])
    except ValueError:
        num = 0
    if not 1 <= num <= MAX_POINTS:
        raise SpecError(f"--param {key}: NUM {_quoted(parts[2].strip())} is not an integer; "
                        f"allowed 1 to {MAX_POINTS}")
    return key, [float(v) for v in np.linspace(start, stop, num)]


def grid(spec: InsectSpec, ranges: Sequence[str]) -> tuple[tuple[str, ...], list[dict]]:
    """The keys and points of a grid in one or two ``KEY=START:STOP:NUM`` ranges (the full
    product, the first key outer), every point checked against the spec's ranges."""
    if not 1 <= len(ranges) <= MAX_GRID_KEYS:
        raise SpecError(f"--param: {len(ranges)} given; allowed 1 or {MAX_GRID_KEYS}")
    axes = [parse_range(text) for text in ranges]
    keys = tuple(key for key, _ in axes)
    if len(set(keys)) < len(keys):
        raise SpecError(f"--param: {keys[0]} is given twice")
    count = int(np.prod([len(values) for _, values in axes]))
    if count > MAX_POINTS:
        raise SpecError(f"--param: {count} points; allowed at most {MAX_POINTS}")
    points = [{keys[0]: a} for a in axes[0][1]]
    if len(axes) == 2:
        points = [{keys[0]: p[keys[0]], keys[1]: b} for p in points for b in axes[1][1]]
    check_points(spec, points)
    return keys, points


def read_points(spec: InsectSpec, path: str | Path) -> tuple[tuple[str, ...], list[dict]]:
    """The keys (header) and points (rows) of a CSV file, every one checked; errors name the
    file and the line."""
    where = f"--points: {_shown(str(path))}"
    try:
        size = Path(path).stat().st_size
        if size > MAX_POINTS_FILE_BYTES:
            raise SpecError(f"{where}: {size} bytes; allowed at most {MAX_POINTS_FILE_BYTES}")
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise SpecError(f"{where}: cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise SpecError(f"{where}: is not UTF-8 text") from None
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
                raise SpecError(f"{line}: {len(cells)} values for the {len(keys)} keys of the "
                                "header")
            point = {}
            for key, cell in zip(keys, cells, strict=True):
                value = _number(cell)
                if value is None:
                    raise SpecError(f"{line}: {key}: {_quoted(cell)} is not a finite number")
                point[key] = value
            _check_point(spec, point, line)
            points.append(point)
            if len(points) > MAX_POINTS:
                raise SpecError(f"{line}: more than {MAX_POINTS} points")
    except csv.Error as exc:
        raise SpecError(f"{where}, line {reader.line_num}: not CSV: {exc}") from None
    if not keys:
        raise SpecError(f"{where}: empty; the first line names the keys, e.g. "
                        "kinematics.frequency_hz,kinematics.stroke_amplitude_deg")
    if not points:
        raise SpecError(f"{where}: a header and no points; one row per point")
    return keys, points


def _header(cells: list[str], line: str) -> tuple[str, ...]:
    for j, key in enumerate(cells):
        if not key:
            raise SpecError(f"{line}: column {j + 1} of the header has no key")
        try:
            check_numeric_key(key)
        except SpecError as exc:
            raise SpecError(f"{line}: {exc}") from None
        if key in cells[:j]:
            raise SpecError(f"{line}: {key} is given twice")
    return tuple(cells)


def _check_point(spec: InsectSpec, point: dict[str, float], where: str | None = None) -> None:
    try:
        spec.with_values(point)
    except SpecError as exc:
        raise SpecError(f"{where}: {exc}" if where else str(exc)) from None


def check_points(spec: InsectSpec, points: Iterable[dict[str, float]]) -> None:
    """Each point (dotted keys to numbers) gives a valid spec, else the spec's SpecError."""
    for point in points:
        for key in point:
            check_numeric_key(key)
        _check_point(spec, point)


# -- the folder ---------------------------------------------------------------------------

def manifest(spec: InsectSpec, body: str, keys: Sequence[str],
             points: Sequence[dict[str, float]]) -> dict:
    """What ``sweep.json`` holds, as JSON gives it back."""
    return json.loads(dumps({"insect": spec.name, "spec": spec.to_dict(), "body": body,
                             "keys": list(keys), "points": list(points)}))


def _differences(old: Any, new: dict) -> list[str]:
    if not isinstance(old, dict):
        return ["everything"]
    names = {"insect": "the insect", "spec": "the spec's values", "body": "the body",
             "keys": "the keys", "points": "the points"}
    if old == new:
        return []
    return [text for key, text in names.items() if old.get(key) != new[key]] or ["its entries"]


def existing_records(folder: Path, expected: dict) -> dict[int, dict]:
    """The records already in ``folder`` for this manifest (index -> record); a folder that
    holds another sweep, or a records file that is not this sweep's, is a SpecError."""
    where = f"--out: {_shown(str(folder))}"
    path, records_path = folder / MANIFEST, folder / RECORDS
    if not path.exists():
        if records_path.exists():
            raise SpecError(f"{where} has a {RECORDS} but no {MANIFEST}; choose another folder")
        return {}
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SpecError(f"{where}: its {MANIFEST} cannot be read ({exc}); choose another "
                        "folder") from None
    diff = _differences(old, expected)
    if diff:
        raise SpecError(f"{where} holds another sweep (its {MANIFEST} differs in "
                        f"{', '.join(diff)}); choose another folder, or delete it")
    if not records_path.exists():
        return {}
    done: dict[int, dict] = {}
    points = expected["points"]
    try:
        lines = records_path.read_text(encoding="utf-8").splitlines()
    except (OSError, ValueError) as exc:
        raise SpecError(f"{where}: its {RECORDS} cannot be read ({exc})") from None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError:
            record = None
        index = record.get("index") if isinstance(record, dict) else None
        ok = (isinstance(index, int) and not isinstance(index, bool)
              and 0 <= index < len(points) and index not in done
              and record.get("params") == points[index]
              and isinstance(record.get("converged"), bool)
              and isinstance(record.get("message"), str))
        if not ok:
            raise SpecError(f"{where}: {RECORDS} line {number} is not a record of this "
                            "sweep's points; choose another folder, or delete it")
        done[index] = record
    return done


def _write_records(folder: Path, records: dict[int, dict]) -> Path:
    return write_text_atomic(folder / RECORDS, jsonl_text([records[i] for i in sorted(records)]))


class _RecordsFile:
    """``points.jsonl``, rewritten (atomically, sorted by index) after each completed point,
    unless rewriting would cost more than a tenth of the sweep's time (many thousands of
    points on many cores): then at the first point done after ten times the last rewrite's
    duration. :meth:`flush` writes what is left (the sweep's end, or an interruption)."""

    def __init__(self, folder: Path, records: dict[int, dict]):
        self.folder, self.records = folder, records
        self.last_end, self.last_duration, self.dirty = 0.0, 0.0, True

    def update(self) -> None:
        self.dirty = True
        if time.perf_counter() - self.last_end >= 10 * self.last_duration:
            self.flush()

    def flush(self) -> None:
        if self.dirty:
            start = time.perf_counter()
            _write_records(self.folder, self.records)
            self.last_end = time.perf_counter()
            self.last_duration, self.dirty = self.last_end - start, False


def _write_table(folder: Path, records: list[dict]) -> Path:
    return write_text_atomic(folder / TABLE, csv_text(records))


# -- one point, in a worker ---------------------------------------------------------------

def point_task(spec: InsectSpec, params: dict[str, float], body: str) -> dict:
    """One point's record as JSON gives it back; never raises an Exception: a failed trim or
    orbit, and any other exception (its type and text), is a record with ``converged:
    false``."""
    try:
        record = analyse_point(spec, params, body)
    except MjhoverError as exc:
        record = failed_record(params, str(exc))
    except Exception as exc:
        record = failed_record(params, f"crashed: {type(exc).__name__}: {exc}")
    return json.loads(json.dumps(to_jsonable(record), allow_nan=False))


def _shares(cores: Sequence[int], jobs: int) -> list[set[int]]:
    """``jobs`` sets of cores: disjoint shares differing by at most one core, or, with more
    jobs than cores, one core each, round the cores."""
    cores = sorted(cores)
    if jobs > len(cores):
        return [{cores[i % len(cores)]} for i in range(jobs)]
    return [set(cores[i * len(cores) // jobs:(i + 1) * len(cores) // jobs])
            for i in range(jobs)]


def _pin(cores: set[int]) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, cores)


def _init_local_worker(cores: set[int]) -> None:
    """A local worker: pinned to its share of the cores; Ctrl-C is the parent's to handle
    (the worker finishes its point, which is then not recorded)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _pin(cores)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored for the block, so that a worker spawned in it starts with SIGINT
    ignored (an ignored signal stays ignored across exec, and Python keeps it so): a Ctrl-C
    while a worker imports mjhover then prints no traceback. Main thread only."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _one_core() -> Iterator[None]:
    """Pin this process, for the block, to one core of its affinity that no other mjhover
    point on this machine holds (a lock file per core, in the temporary folder); when every
    core is held (Ray was told of more CPUs than there are), to one by the process id."""
    if not hasattr(os, "sched_setaffinity"):
        yield
        return
    import fcntl

    before = os.sched_getaffinity(0)
    cores = sorted(before)
    held = None
    chosen = cores[os.getpid() % len(cores)]
    for core in cores:
        fh = open(Path(tempfile.gettempdir()) / f"mjhover-core-{os.getuid()}-{core}.lock", "a")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        held, chosen = fh, core
        break
    os.sched_setaffinity(0, {chosen})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)
        if held is not None:
            held.close()


def _ray_point_task(spec: InsectSpec, params: dict[str, float], body: str) -> dict:
    with _one_core():
        return point_task(spec, params, body)


# -- executors ----------------------------------------------------------------------------

Tasks = Sequence[tuple[int, dict[str, float]]]


class _LocalPool:
    """Points on ``jobs`` worker processes, each its own single-process executor pinned to
    its share of the cores (so that a worker that dies takes only its own point with it)."""

    def __init__(self, jobs: int):
        self.jobs = jobs

    @staticmethod
    def _executor(cores: set[int]) -> ProcessPoolExecutor:
        context = multiprocessing.get_context("spawn")   # no fork of a threaded parent
        return ProcessPoolExecutor(1, mp_context=context, initializer=_init_local_worker,
                                   initargs=(cores,))

    def run(self, spec: InsectSpec, tasks: Tasks, body: str) -> Iterator[tuple[int, dict]]:
        pending = deque(tasks)
        shares = _shares(_affinity(), min(self.jobs, len(pending)))
        executors = [self._executor(cores) for cores in shares]
        processes: list[list] = [[] for _ in shares]   # each worker's, for its exit code
        flying: dict[Future, tuple[int, tuple[int, dict]]] = {}   # -> (worker, task)
        try:
            while pending or flying:
                busy = {worker for worker, _ in flying.values()}
                for worker in range(len(executors)):
                    if pending and worker not in busy:
                        index, params = pending[0]
                        with _sigint_ignored():
                            future = executors[worker].submit(point_task, spec, params, body)
                        flying[future] = (worker, pending.popleft())
                        # CPython's private map of the executor's processes, kept because a
                        # broken executor forgets them
                        processes[worker] = list(
                            (getattr(executors[worker], "_processes", None) or {}).values())
                done, _ = wait(flying, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=lambda f: flying[f][1][0]):
                    worker, (index, params) = flying.pop(future)
                    try:
                        record = future.result()
                    except BrokenProcessPool:
                        executors[worker].shutdown(wait=True)
                        record = _died(processes[worker], params)
                        executors[worker] = self._executor(shares[worker])
                    yield index, record
        finally:
            for executor in executors:
                executor.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


#: a worker ended by one of these was asked to stop: the sweep stops, the point is not failed
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP")
                     if hasattr(signal, name))


def _died(processes: Sequence[Any], params: dict[str, float]) -> dict:
    """The record of a point whose worker process was killed by a signal (a crash in C, the
    out-of-memory killer). A worker terminated by a stop signal stops the sweep instead, and
    so does one that exited (it could not start: its Python exceptions are records); either
    way the point is not recorded, so that a rerun resumes it."""
    codes = [p.exitcode for p in processes if p.exitcode is not None]
    code = codes[0] if codes else None
    if code is not None and code < 0 and -code in STOP_SIGNALS:
        raise SweepStopped(f"a worker process was terminated by {signal.Signals(-code).name}")
    if code is None or code >= 0:
        status = "" if code is None else f" with status {code}"
        raise SweepStopped(f"a worker process exited{status} before its point was done (it "
                           "could not start? its error is above)")
    return to_jsonable(failed_record(
        params, f"crashed: the worker process was killed by {signal.Signals(-code).name}"))


def _affinity() -> set[int]:
    try:
        return set(os.sched_getaffinity(0))
    except AttributeError:
        return set(range(threads()))


class _RayCluster:
    """Points as Ray tasks of one CPU each, on a cluster at ``address`` or a local one."""

    def __init__(self, address: str | None):
        try:
            import ray
        except ImportError:
            raise SpecError(f"--ray: Ray is not installed; install it with {RAY_INSTALL}"
                            ) from None
        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            try:
                ray.init(address=address or None)
            except Exception as exc:
                at = f" at {_shown(address)}" if address else ""
                raise SpecError(f"--ray: cannot start or reach a Ray cluster{at}: "
                                f"{str(exc).splitlines()[0] if str(exc) else exc!r}") from None

    def run(self, spec: InsectSpec, tasks: Tasks, body: str) -> Iterator[tuple[int, dict]]:
        ray = self.ray
        remote = ray.remote(num_cpus=1)(_ray_point_task)
        spec_ref = ray.put(spec)
        flying = {remote.remote(spec_ref, params, body): (index, params)
                  for index, params in tasks}
        try:
            while flying:
                done, _ = ray.wait(list(flying), num_returns=1)
                for ref in done:
                    index, params = flying.pop(ref)
                    try:
                        record = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        text = str(exc).strip().splitlines()
                        record = to_jsonable(failed_record(
                            params, f"crashed: {type(exc).__name__}: "
                                    f"{text[0] if text else ''}"))
                    yield index, record
        finally:
            for ref in flying:
                ray.cancel(ref)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


# -- the sweep ----------------------------------------------------------------------------

def run_sweep(spec: InsectSpec, keys: Sequence[str], points: Sequence[dict[str, float]],
              out: str | Path, body: str = "planar", jobs: int | None = None,
              ray: bool = False, ray_address: str | None = None,
              progress: bool | None = False, inputs: Sequence[Path] = ()) -> SweepResult:
    """Analyse every point (dotted keys to values) into the folder ``out`` (see the module
    docstring); returns the :class:`SweepResult`.

    Every check comes before any work: the body, the points, the folder and its manifest
    (a folder holding another sweep is refused), Ray (``ray=True``: installed, and the
    cluster at ``ray_address`` or a local one reachable; a Ray already initialised in this
    process is used as it is). ``jobs`` is the local pool's size (default: the cores of
    this process). ``progress`` shows a bar on stderr (None: only on a terminal).
    ``inputs`` are the files the sweep read (a spec, a points file), which it must not
    overwrite.
    """
    if body not in BODIES:
        raise SpecError(f"--body: {body!r} is not one of {', '.join(BODIES)}")
    keys = tuple(keys)
    points = [dict(p) for p in points]
    if not points:
        raise SpecError("points: none given")
    if len(points) > MAX_POINTS:
        raise SpecError(f"points: {len(points)}; allowed at most {MAX_POINTS}")
    for p in points:
        if tuple(p) != keys:
            raise SpecError(f"points: a point has the keys {', '.join(p)}, not "
                            f"{', '.join(keys)}")
    check_points(spec, points)
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise SpecError(f"--jobs: {jobs!r} is not an integer >= 1")
    if ray and jobs is not None:
        raise SpecError("--jobs: the local pool's size; Ray runs one point per CPU of its "
                        "cluster, so give one of --jobs and --ray")
    folder = check_output_folder("--out", out)
    for source in inputs:
        for name in (MANIFEST, RECORDS, TABLE):
            if Path(source).resolve() == (folder / name).resolve():
                raise SpecError(f"--out: the sweep would overwrite its input {_shown(str(source))}"
                                "; choose another folder")
    expected = manifest(spec, body, keys, points)
    done = existing_records(folder, expected)
    executor = _RayCluster(ray_address) if ray else _LocalPool(jobs or threads())
    records_file = _RecordsFile(folder, done)
    try:
        write_text_atomic(folder / MANIFEST, dumps(expected))
        records_file.flush()
        tasks = [(i, expected["points"][i]) for i in range(len(points)) if i not in done]
        nskipped = len(done)
        nfailed = sum(not r["converged"] for r in done.values())
        with tqdm(total=len(points), initial=nskipped, desc=f"sweep {spec.name}",
                  unit="point", disable=None if progress is None else not progress) as bar:
            bar.set_postfix(failed=nfailed)
            for index, record in (executor.run(spec, tasks, body) if tasks else ()):
                done[index] = {"index": index, **record}
                nfailed += not record["converged"]
                records_file.update()
                bar.set_postfix(failed=nfailed, refresh=False)
                bar.update()
    except SweepStopped as exc:
        raise SweepStopped(f"{exc}; {plural(len(done))} done, in {folder / RECORDS}: rerun "
                           "the same sweep to resume it") from None
    finally:
        executor.close()
        records_file.flush()
    records = [done[i] for i in range(len(points))]
    _write_table(folder, records)
    failed = [r["index"] for r in records if not r["converged"]]
    if failed:
        shown = ", ".join(map(str, failed[:10])) + (", ..." if len(failed) > 10 else "")
        message = f"{len(failed)} of {plural(len(points))} failed (index {shown})"
    else:
        message = ("the point converged" if len(points) == 1 else
                   f"all {len(points)} points converged")
    return SweepResult(records=records, keys=keys, success=not failed, nfailed=len(failed),
                       nskipped=nskipped, message=message, folder=folder)


__all__ = [
    "SweepResult",
    "SweepStopped",
    "check_points",
    "grid",
    "manifest",
    "parse_range",
    "point_task",
    "read_points",
    "run_sweep",
]
