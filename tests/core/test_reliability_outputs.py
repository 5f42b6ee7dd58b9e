"""Reliability, class 6: outputs are checked before the work starts, and nothing is lost.

Every bad output is one line on stderr and exit 2 before any computation; a run terminated
mid-write leaves no temporary file; an output with nothing in it is refused; a failed write to
stdout is one line; a MUJOCO_GL MuJoCo refuses is one line.
"""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import mjhover.cli as cli
from mjhover.core.errors import OutputPathError
from mjhover.core.io import check_output_file, check_output_folder, safe_file_stem
from mjhover.spec import resolve_insect

MJHOVER = shutil.which("mjhover") or str(Path(sys.executable).with_name("mjhover"))


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a command starts computing."""
    def forbidden(*args, **kwargs):
        raise AssertionError("the work started before the output was checked")

    for module, name in (("analysis.flight", "simulate"), ("analysis.stability", "analyse"),
                         ("viz.render", "render_flight"), ("physics.simulator", "Simulator")):
        monkeypatch.setattr(importlib.import_module(f"mjhover.{module}"), name, forbidden)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("mjhover: error: ")
    return err[0]


BAD_OUTPUTS = ("an existing directory", "a parent that is a file", "a grandparent that is a file",
               "a name too long", "a path too long", "the wrong suffix", "no suffix",
               "an empty name")


def bad_outputs(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file.txt"
    a_file.write_text("x")
    (tmp_path / "folder.csv").mkdir()
    (tmp_path / "folder.gif").mkdir()
    return {
        "an existing directory": str(tmp_path / "folder.csv"),
        "a parent that is a file": str(a_file / "out.csv"),
        "a grandparent that is a file": str(a_file / "sub" / "out.csv"),
        "a name too long": str(tmp_path / ("x" * 300 + ".csv")),
        "a path too long": str(tmp_path / "/".join(["d" * 200] * 25) / "out.csv"),
        "the wrong suffix": str(tmp_path / "out.txt"),
        "no suffix": str(tmp_path / "out"),
        "an empty name": "",
    }


@pytest.mark.parametrize("case", BAD_OUTPUTS)
@pytest.mark.parametrize("command", ["simulate", "render"])
def test_a_bad_output_is_one_line_and_exit_2_before_any_work(case, command, tmp_path, capsys,
                                                            no_work):
    outputs = bad_outputs(tmp_path)
    assert set(outputs) == set(BAD_OUTPUTS)
    out = outputs[case]
    if command == "render":
        out = out.replace(".csv", ".gif")
    assert cli.main([command, "dronefly", "--cycles", "1", "--out", out]) == 2
    assert "--out" in one_error_line(capsys)


@pytest.mark.parametrize("case", ["a file", "a file's child"])
def test_plot_folder_on_a_file_is_refused_before_any_work(case, tmp_path, capsys, no_work):
    a_file = tmp_path / "plots"
    a_file.write_text("x")
    target = a_file if case == "a file" else a_file / "inner"
    assert cli.main(["stability", "dronefly", "--plot", str(target)]) == 2
    assert "--plot" in one_error_line(capsys)


def test_an_unwritable_folder_is_refused(tmp_path, monkeypatch):
    folder = tmp_path / "locked"
    folder.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: (Path(p) != folder)
                        and real_access(p, mode))
    with pytest.raises(OutputPathError, match=r"^out: .*not writable"):
        check_output_file("out", folder / "out.csv", (".csv",))
    with pytest.raises(OutputPathError, match=r"^plot: .*not writable"):
        check_output_folder("plot", folder / "plots")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_folder_is_refused_for_real(tmp_path, capsys):
    folder = tmp_path / "locked"
    folder.mkdir(mode=0o555)
    assert cli.main(["simulate", "dronefly", "--cycles", "1", "--out",
                     str(folder / "x.csv")]) == 2
    line = one_error_line(capsys)   # the library's "out: ..." in the CLI's words
    assert line.startswith("mjhover: error: --out: ") and "not writable" in line


def test_the_input_spec_is_never_an_output(tmp_path):
    spec = tmp_path / "my.toml"
    spec.write_text(resolve_insect("dronefly").read_text())
    for same in (spec, tmp_path / "." / "my.toml", tmp_path / "sub" / ".." / "my.toml"):
        with pytest.raises(OutputPathError, match=r"^out: .*would overwrite its input "):
            check_output_file("out", same, inputs=(spec,))
    assert check_output_file("out", tmp_path / "other.toml", inputs=(spec,)).name == \
        "other.toml"


@pytest.mark.parametrize(("name", "stem"), [
    ("hawkmoth", "hawkmoth"), ("../x", "_x"), ("a/b\\c", "a_b_c"), ("..hidden", "hidden"),
    ("", "insect"), ("é", "_"), ("x" * 500, "x" * 100),
])
def test_a_spec_name_becomes_a_safe_file_stem(name, stem):
    assert safe_file_stem(name) == stem
    assert "/" not in safe_file_stem(name) and not safe_file_stem(name).startswith(".")


def test_plots_of_a_spec_named_like_a_path_stay_in_their_folder(tmp_path, capsys):
    spec = tmp_path / "evil.toml"
    spec.write_text(resolve_insect("dronefly").read_text().replace(
        'name = "dronefly"', 'name = "../escaped"'))
    plots = tmp_path / "plots"
    code = cli.main(["stability", str(spec), "--plot", str(plots), "--skip-checks",
                     "--no-lateral"])
    outside = [p for p in tmp_path.rglob("*.png") if plots not in p.parents]
    assert not outside
    assert code == 2 or sorted(p.name for p in plots.iterdir()) == [
        "_escaped_exponents.png", "_escaped_orbit.png"]


@pytest.mark.parametrize("command", [
    ["simulate", "dronefly", "--cycles", "1e-9"],
    ["render", "dronefly", "--cycles", "1e-9", "--out", "{tmp}/x.gif"],
])
def test_an_output_with_nothing_in_it_is_refused(command, tmp_path, capsys):
    argv = [part.replace("{tmp}", str(tmp_path)) for part in command]
    assert cli.main(argv) == 2
    assert "mjhover: error: --cycles: " in one_error_line(capsys)   # the library says wingbeats
    assert not list(tmp_path.iterdir())


def test_a_perturbation_named_twice_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["simulate", "dronefly", "--cycles", "1", "--perturb", "u=0.01,u=0.02"])
    assert exit_.value.code == 2
    assert "given twice" in capsys.readouterr().err


def run_mjhover(*args: str, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, **kwargs.pop("env", {})}
    return subprocess.run([MJHOVER, *args], capture_output=True, text=True, timeout=300,
                          env=env, **kwargs)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_on_stdout_is_one_line_and_exit_1():
    with open("/dev/full", "w") as full:
        proc = subprocess.run([MJHOVER, "trim", "dronefly", "--json"], stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=300)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot write the output" in lines[0], proc.stderr


def test_a_closed_pipe_on_stdout_is_one_line_and_exit_1():
    proc = subprocess.Popen([MJHOVER, "trim", "dronefly", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "cannot write the output" in lines[0], err


@pytest.mark.parametrize("value", ["bogus", "EGL!", "vulkan"])
def test_a_bogus_mujoco_gl_is_one_line_and_exit_2(value):
    proc = run_mjhover("info", env={"MUJOCO_GL": value})
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "MUJOCO_GL" in lines[0] and "Traceback" not in proc.stderr


SLOW_WRITE = """
import signal, sys, time, numpy as np
import mjhover.cli as cli
# the signals as a foreground job of a terminal has them, however pytest was started (a
# background job inherits SIGINT ignored, nohup SIGHUP, and mjhover keeps such choices)
signal.signal(signal.SIGINT, signal.default_int_handler)
signal.signal(signal.SIGHUP, signal.SIG_DFL)
signal.signal(signal.SIGTERM, signal.SIG_DFL)
for name in sys.argv[3:]:
    signal.signal(getattr(signal, name), signal.SIG_IGN)
real_savez = np.savez
def slow_savez(fh, **arrays):
    fh.write(b"partial")
    fh.flush()
    print("writing", flush=True)
    time.sleep(float(sys.argv[2]))
    fh.seek(0)
    fh.truncate()
    real_savez(fh, **arrays)
np.savez = slow_savez
sys.exit(cli.main(["simulate", "dronefly", "--cycles", "1", "--out", sys.argv[1]]))
"""


def start_slow_write(out, seconds: float, ignored: tuple[str, ...] = ()):
    """A ``mjhover simulate`` whose output write stalls ``seconds`` after its first bytes;
    returns the process once it is mid-write, with the ``ignored`` signals ignored."""
    proc = subprocess.Popen([sys.executable, "-c", SLOW_WRITE, str(out), str(seconds),
                             *ignored],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    line = ""
    while "writing" not in line and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
    assert "writing" in line, proc.stderr.read()
    return proc


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_mid_write_leaves_no_temporary_file(sig, tmp_path):
    out = tmp_path / "flight.npz"
    proc = start_slow_write(out, 60)
    assert any(p.name.startswith(".flight.npz.") for p in tmp_path.iterdir())  # mid-write
    proc.send_signal(sig)
    code = proc.wait(timeout=60)
    assert code == (130 if sig == signal.SIGINT else 128 + sig)
    assert list(tmp_path.iterdir()) == []       # neither the output nor a temporary file
    assert proc.stderr.read().strip().splitlines()[-1].startswith("mjhover: ")


def test_nohup_keeps_a_run_alive_when_its_terminal_hangs_up(tmp_path):
    """A SIGHUP the process was started ignoring (``nohup mjhover ...``) stays ignored: the
    run finishes and writes its output (mjhover's own handler, which unwinds on SIGHUP,
    once overrode nohup's choice and killed such a run at logout)."""
    out = tmp_path / "flight.npz"
    proc = start_slow_write(out, 3, ignored=("SIGHUP",))
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=120) == 0, proc.stderr.read()
    assert [p.name for p in tmp_path.iterdir()] == ["flight.npz"]
    assert set(np.load(out).files)   # the whole output, written after the hang-up
