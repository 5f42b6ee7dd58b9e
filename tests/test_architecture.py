"""The package's shape: one-way imports, no import-time side effects, self-contained docs."""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import grimp
import numpy as np
import pytest

from mjhover.numerics.shooting import CONVERGED, ITERATION_LIMIT, NOT_FINITE, newton_broyden

ROOT = Path(__file__).resolve().parents[1]
DOC_REFERENCE = re.compile(r"docs/([A-Za-z0-9_.-]+\.md)(?:#([a-z0-9-]+))?")


def test_no_import_cycle_counting_imports_inside_functions():
    """grimp reads every import statement, those inside functions too."""
    graph = grimp.build_graph("mjhover")
    cycles = []
    for importer in sorted(graph.modules):
        for imported in graph.find_modules_directly_imported_by(importer):
            if graph.chain_exists(importer=imported, imported=importer):
                cycles.append(f"{importer} <-> {imported}")
    assert not cycles, cycles


def contracts() -> dict[str, list[str]]:
    """pyproject.toml's layers contracts: container -> its layers, top first."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    found = {}
    for contract in config["contracts"]:
        assert contract["type"] == "layers" and contract["exhaustive"] is True, contract["name"]
        (container,) = contract["containers"]
        found[container] = [" | ".join(n.strip() for n in layer.split("|"))
                            for layer in contract["layers"]]
    return found


def children(folder: Path) -> set[str]:
    """The modules and subpackages directly inside a package folder."""
    return ({p.stem for p in folder.glob("*.py") if p.stem != "__init__"}
            | {p.name for p in folder.iterdir() if (p / "__init__.py").is_file()})


def test_every_subpackage_and_module_has_a_layer():
    """import-linter's `exhaustive` option is on, so a new module must be given a layer; and
    every subpackage with modules has a contract of its own."""
    found = contracts()
    package = ROOT / "mjhover"
    subpackages = {p.name for p in package.iterdir() if (p / "__init__.py").is_file()}
    assert set(found) == {"mjhover"} | {f"mjhover.{name}" for name in subpackages
                                        if children(package / name)}
    for container, layers in found.items():
        listed = {name.strip() for layer in layers for name in layer.split("|")}
        folder = package.joinpath(*container.split(".")[1:])
        assert listed == children(folder), container


def test_the_readme_architecture_is_the_contracts():
    """The README's architecture block lists every contract of pyproject.toml, its layers in
    order, as they are."""
    text = (ROOT / "README.md").read_text()
    block = text[text.index("\n    mjhover      "):text.index("\nThe paths of mjhover 0.1")]
    listed: dict[str, list[str]] = {}
    pending = ""
    for line in block.splitlines():
        if line.startswith("    mjhover"):
            container = line.split()[0]
            listed[container] = []
        elif line.startswith("      ") and line[6] != " ":
            names = line[6:37].strip()
            pending = f"{pending} {names}"
            if not names.endswith("|"):
                listed[container].append(" ".join(pending.split()))
                pending = ""
    assert listed == contracts()


def run_python(code: str, **env: str | None) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in env}
    environ.update({k: v for k, v in env.items() if v is not None})
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env=environ)


def test_old_module_paths_name_the_new_one():
    """mjhover 0.1's flat modules moved into subpackages: importing an old path says where."""
    import importlib

    from mjhover.core.moved import MOVED

    for old, package in MOVED.items():
        importlib.import_module(f"mjhover.{package}.{old}")   # the new path exists
        with pytest.raises(ModuleNotFoundError, match=re.escape(f"mjhover.{package}.{old}")):
            importlib.import_module(f"mjhover.{old}")
    with pytest.raises(ModuleNotFoundError, match=r"No module named 'mjhover\.nonexistent'"):
        importlib.import_module("mjhover.nonexistent")   # other names: Python's own error


def test_importing_mjhover_sets_nothing_global():
    """No environment variable (Gymnasium's own, set when it is imported, aside), no pyplot."""
    code = ("import os, sys, gymnasium; before = dict(os.environ); "
            "import mjhover, mjhover.cli, mjhover.viz.plots, mjhover.viz.render, mjhover.rl.dmc; "
            "print(sorted(set(os.environ.items()) ^ set(before.items()))); "
            "print(os.environ.get('MUJOCO_GL')); print('matplotlib.pyplot' in sys.modules)")
    proc = run_python(code, MUJOCO_GL=None)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["[]", "None", "False"]


GL_DRIVER = r"libLLVM|_dri\.so|libgallium|libOSMesa"   # what a Mesa context loads


def test_no_gl_driver_loads_until_a_frame_is_requested():
    """Building models and both kinds of environment (MUJOCO_GL=egl, as on a headless
    server) loads no GL driver; the first frame does. MuJoCo's own import may load the EGL
    client library; the driver (Mesa's LLVM) is what clashes with triton."""
    code = ("import re, gymnasium as gym, mjhover, mjhover.rl.dmc\n"
            "def driver():\n"
            f"    return sorted({{l.split()[-1] for l in open('/proc/self/maps') "
            f"if re.search({GL_DRIVER!r}, l)}})\n"
            "env = gym.make('mjhover/DroneflyHover-v0', render_mode='rgb_array')\n"
            "suite = mjhover.rl.dmc.load('dronefly', 'hover'); suite.reset()\n"
            "env.reset(seed=0); env.step(env.action_space.sample())\n"
            "print(len(driver()))\n"
            "frame = suite.physics.render(48, 48); print(int(frame.std() > 1), len(driver()) > 0)")
    proc = run_python(code, MUJOCO_GL="egl")
    assert proc.returncode == 0, proc.stderr
    before, after = proc.stdout.split("\n", 1)
    assert before == "0"
    assert after.split() == ["1", "True"]   # dm_control rendered, and only now a driver


def test_triton_is_imported_before_the_first_mesa_context(tmp_path):
    """Where triton is installed, mjhover imports it before it makes a Mesa context, so the
    order of the user's imports cannot crash torch. A stand-in triton package records whether
    a GL driver was already loaded when it was imported."""
    (tmp_path / "triton").mkdir()
    (tmp_path / "triton" / "__init__.py").write_text(
        "import re\n"
        f"DRIVER_BEFORE = any(re.search({GL_DRIVER!r}, l) for l in open('/proc/self/maps'))\n")
    code = ("import sys, gymnasium as gym, mjhover\n"
            "env = gym.make('mjhover/DroneflyHoverPlanar-v0', render_mode='rgb_array')\n"
            "env.reset(seed=0); assert 'triton' not in sys.modules\n"
            "env.render(); import triton; print(triton.__file__.startswith(sys.argv[1]), "
            "triton.DRIVER_BEFORE)\n")
    environ = {**os.environ, "MUJOCO_GL": "egl",
               "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                          text=True, timeout=300, env=environ)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "False"]


@pytest.mark.skipif(importlib.util.find_spec("triton") is None,
                    reason="triton (PyTorch's CUDA build) is not installed here")
@pytest.mark.parametrize("render_first", [False, True])
def test_triton_loads_after_an_env_headless(render_first):
    """The reproduction of issue 12: an env built (or rendered) with MUJOCO_GL=egl, then
    ``import torch._dynamo`` (which SB3's PPO triggers) used to segfault (exit 139)."""
    frame = ("env.reset(seed=0); env.render(); " if render_first else "")
    code = ("import mjhover, gymnasium as gym; "
            "env = gym.make('mjhover/HawkmothHoverPlanar-v0', render_mode='rgb_array'); "
            f"{frame}import torch._dynamo; print('ok')")
    proc = run_python(code, MUJOCO_GL="egl")
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert proc.stdout.strip() == "ok"


def test_the_gymnasium_env_renders_headless_when_the_user_chose_nothing():
    code = ("import gymnasium as gym, mjhover, os; "
            "env = gym.make('mjhover/DroneflyHoverPlanar-v0', render_mode='rgb_array'); "
            "env.reset(seed=0); frame = env.render(); "
            "print(frame.shape, round(float(frame.std()), 1) > 5, os.environ.get('MUJOCO_GL'))")
    proc = run_python(code, MUJOCO_GL=None, DISPLAY=None, WAYLAND_DISPLAY=None)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["(480,", "480,", "3)", "True", "None"]


def test_headless_rendering_picks_egl_when_the_user_chose_nothing(tmp_path):
    out = tmp_path / "hover.gif"
    code = ("import sys; from mjhover.cli import main; "
            f"sys.exit(main(['render', 'dronefly', '--cycles', '1', '--out', {str(out)!r}, "
            "'--frames-per-wingbeat', '4']))")
    proc = run_python(code, MUJOCO_GL=None, DISPLAY=None, WAYLAND_DISPLAY=None)
    assert proc.returncode == 0, proc.stderr
    import imageio

    frames = np.asarray(imageio.mimread(out))
    assert frames.std() > 5.0   # a picture, not a blank frame


def test_the_cli_leaves_the_warning_state_as_it_found_it(capsys):
    from mjhover.cli import main

    before = (warnings.showwarning, warnings.formatwarning, list(warnings.filters))
    assert main(["info"]) == 0
    assert (warnings.showwarning, warnings.formatwarning, list(warnings.filters)) == before


def test_the_hover_cache_is_bounded_and_clearable(specs):
    from mjhover.analysis.orbit import (
        HOVER_CACHE_SIZE,
        _hover_cycle,
        clear_hover_cache,
        hover_cycle,
    )

    first = hover_cycle(specs["dronefly"], "planar")
    assert _hover_cycle.cache_info().maxsize == HOVER_CACHE_SIZE
    clear_hover_cache()
    assert _hover_cycle.cache_info().currsize == 0
    again = hover_cycle(specs["dronefly"], "planar")
    assert again == first and again is not first   # recomputed, bitwise the same


# -- the generic Newton-Broyden solver, on problems with known answers ------------------

def circle_and_line(x: np.ndarray) -> np.ndarray:
    return np.array([x[0] ** 2 + x[1] ** 2 - 4.0, x[0] - x[1]])


def circle_and_line_jacobian(x: np.ndarray) -> np.ndarray:
    return np.array([[2 * x[0], 2 * x[1]], [1.0, -1.0]])


def test_newton_broyden_finds_a_known_root():
    sol = newton_broyden(circle_and_line, [1.0, 2.0], circle_and_line_jacobian, 1e-12)
    assert sol.success and sol.status == CONVERGED
    assert np.allclose(sol.x, np.sqrt(2.0), atol=1e-11, rtol=0)
    assert sol.history[-1] < 1e-12 and sol.nit == len(sol.history) - 1


def test_newton_broyden_reports_an_iteration_limit():
    sol = newton_broyden(circle_and_line, [1.0, 2.0], circle_and_line_jacobian, 1e-12,
                         max_iterations=1)
    assert not sol.success and sol.status == ITERATION_LIMIT and sol.nit == 1


def test_a_nan_residual_never_converges():
    sol = newton_broyden(lambda x: np.full(2, np.nan), [0.0, 0.0], lambda x: np.eye(2), 1e-8)
    assert not sol.success and sol.status == NOT_FINITE and np.isnan(sol.history[-1])


def test_newton_broyden_finds_no_root_where_there_is_none():
    sol = newton_broyden(lambda x: np.array([x[0] ** 2 + 1.0]), [0.5],
                         lambda x: np.array([[2 * x[0]]]), 1e-10)
    assert not sol.success and sol.status != CONVERGED


# -- the documentation lives in the repository --------------------------------------------

def tracked_text_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    suffixes = {".py", ".md", ".toml", ".c", ".h", ".txt", ".cfg", ""}
    return [ROOT / name for name in listed.stdout.split()
            if Path(name).suffix in suffixes and (ROOT / name).is_file()]


def github_anchor(heading: str) -> str:
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def test_every_docs_reference_points_to_a_file_and_section_that_exist():
    anchors: dict[str, set[str]] = {}
    for doc in (ROOT / "docs").glob("*.md"):
        headings = re.findall(r"^#+\s+(.*)$", doc.read_text(encoding="utf-8"), flags=re.M)
        anchors[doc.name] = {github_anchor(h) for h in headings}
    broken = []
    count = 0
    for path in tracked_text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for match in DOC_REFERENCE.finditer(text):
            count += 1
            name, anchor = match.groups()
            if name not in anchors or (anchor and anchor not in anchors[name]):
                broken.append(f"{path.relative_to(ROOT)}: {match.group(0)}")
    assert count > 20, "the code cites its docs"
    assert not broken, broken


def test_no_file_refers_outside_the_repository():
    outside = re.compile(r"\.\./shared|SCIENCE\.md|DESIGN\.md")
    this_file = Path(__file__).resolve()
    found = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in tracked_text_files()
             if p.resolve() != this_file and not p.is_relative_to(ROOT / ".ci")
             for m in outside.finditer(p.read_text(encoding="utf-8", errors="replace"))]
    assert not found, found


def test_the_dm_control_physics_flies_its_own_model(specs):
    import mjhover.rl.dmc as dmc

    env = dmc.load("dronefly", "hover", body="planar")
    physics = env.physics
    assert physics.sim.model is physics.model.ptr and physics.sim.data is physics.data.ptr


# -- other libraries' privates: read, written or overridden only in mjhover/core/privates.py --

PRIVATES_MODULE = "mjhover/core/privates.py"
DOTTED = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)+$")


def is_private(name: str) -> bool:
    """A single-underscore name: not a dunder, and not a ``_sunder_`` (ctypes' ``_fields_``,
    enum's ``_missing_``: documented hooks)."""
    return name.startswith("_") and not name.startswith("__") and not name.endswith("_")


def mjhover_sources() -> dict[str, ast.Module]:
    return {p.relative_to(ROOT).as_posix(): ast.parse(p.read_text(), filename=str(p))
            for p in sorted((ROOT / "mjhover").rglob("*.py"))}


def defined_by(tree: ast.AST) -> set[str]:
    """The private names a source defines: functions, classes, module- and class-level
    names, and attributes assigned on ``self``/``cls``."""
    names = set()
    bodies = [tree] + [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]
    for body in bodies:
        for stmt in body.body:
            targets = (stmt.targets if isinstance(stmt, ast.Assign)
                       else [stmt.target] if isinstance(stmt, ast.AnnAssign | ast.AugAssign)
                       else [])
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
              and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
            names.add(node.attr)
    return {n for n in names if is_private(n)}


def foreign_privates_of(klass: type) -> set[str]:
    """The private names a class outside mjhover and its bases define (class attributes, and
    attributes their methods assign on ``self``)."""
    import inspect

    names = set()
    for base in klass.__mro__:
        if base.__module__.split(".")[0] in ("mjhover", "builtins", "typing"):
            continue
        names |= {n for n in vars(base) if is_private(n)}
        try:
            names |= defined_by(ast.parse(inspect.getsource(base).lstrip()))
        except (OSError, TypeError, SyntaxError, IndentationError):
            pass
    return names


def test_no_module_touches_another_librarys_privates_but_core_privates():
    """Only mjhover/core/privates.py reads, writes or imports another library's underscored
    names: elsewhere an attribute ``x._name``, a ``from lib import _name``, a string that is
    a private name (``getattr(x, "_name")``, a thread's name) or a dotted path through one,
    must name something mjhover defines itself; and no mjhover class defines a private name
    of a library base class (an override, or an instance attribute it shares)."""
    import importlib

    sources = mjhover_sources()
    own = set().union(*map(defined_by, sources.values()))
    own |= {p.stem for p in (ROOT / "mjhover").rglob("*") if is_private(p.stem)}
    found = []
    for path, tree in sources.items():
        module = importlib.import_module(path[:-3].replace("/", ".").removesuffix(".__init__"))
        for node in tree.body:   # classes: their private names against their library bases
            klass = getattr(module, node.name, None) if isinstance(node, ast.ClassDef) else None
            if not isinstance(klass, type):
                continue
            for name in sorted(defined_by(node) & foreign_privates_of(klass)):
                found.append(f"{path}: {node.name}.{name} is a private of a library base")
                own.discard(name)
    for path, tree in sources.items():
        if path == PRIVATES_MODULE:
            continue
        skipped = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef)
                      and n.body and isinstance(n.body[0], ast.Expr)}
        skipped |= {id(part) for n in ast.walk(tree) if isinstance(n, ast.JoinedStr)
                       for part in n.values}   # (and the text of f-strings)
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Attribute):
                names = [node.attr]
            elif isinstance(node, ast.ImportFrom) and not (node.module or "").startswith(
                    "mjhover") and node.level == 0:
                names = [a.name for a in node.names] + (node.module or "").split(".")
            elif isinstance(node, ast.Import):
                names = [part for a in node.names for part in a.name.split(".")[1:]]
            elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
                  and id(node) not in skipped):
                if DOTTED.match(node.value) and not node.value.startswith("mjhover."):
                    names = node.value.split(".")[1:]
                elif re.fullmatch(r"_\w+", node.value):
                    names = [node.value]
            for name in names:
                if is_private(name) and name not in own:
                    found.append(f"{path}:{node.lineno}: {name}")
    assert not found, "\n".join(found)


# -- the library speaks of parameters, the CLI of flags ---------------------------------------
CLI_FLAG = re.compile(r"(?<![\w-])--[A-Za-z]")


def _docstrings(tree: ast.AST) -> set[int]:
    """The ids of the module, class and function docstrings (documentation may show a
    command line)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                found.add(id(body[0].value))
    return found


def cli_flags_in_strings(path: Path) -> list[str]:
    """``line: text`` of each string literal (f-string parts included) naming a CLI flag."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docs = _docstrings(tree)
    found = [node for node in ast.walk(tree)
             if isinstance(node, ast.Constant) and isinstance(node.value, str)
             and id(node) not in docs and CLI_FLAG.search(node.value)]
    return [f"{node.lineno}: {node.value!r}"
            for node in sorted(found, key=lambda n: (n.lineno, n.col_offset))]


def library_modules() -> list[str]:
    return sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "mjhover").rglob("*.py")
                  if p.relative_to(ROOT).as_posix() != "mjhover/cli.py")


def test_the_flag_detector_sees_strings_and_f_string_parts_not_docstrings(tmp_path):
    module = tmp_path / "m.py"
    module.write_text('"""Run ``mjhover x --out F``."""\n'
                      'def f(out):\n    """--out in a docstring."""\n'
                      '    raise ValueError(f"--out: {out!r} is bad")\n'
                      'A = "a--b, x-y --, -n"\nB = "give one of --jobs and --ray"\n')
    assert [line.split(":")[0] for line in cli_flags_in_strings(module)] == ["4", "6"]


@pytest.mark.parametrize("module", library_modules())
def test_library_messages_name_parameters_not_cli_flags(module):
    """Only mjhover/cli.py (and the envs/ scripts, command lines too) names flags: the
    library's errors name its parameters (``out: ...``) and the CLI translates them
    (:func:`mjhover.cli.in_flags`)."""
    found = cli_flags_in_strings(ROOT / module)
    assert not found, found
