"""The compiled backend against the numpy reference, and the numpy fallback."""

from __future__ import annotations

import ctypes
import dataclasses
import os
import re
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjhover.core.io import complex_values
from mjhover.insect import kinematics
from mjhover.physics import native
from mjhover.physics.simulator import Simulator

pytestmark = pytest.mark.skipif(native.library() is None,
                                reason=f"compiled backend not built: {native.unavailable_reason()}")

finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)


@pytest.fixture(scope="module")
def pairs(specs):
    out = {}
    for name in ("dronefly", "hawkmoth"):
        out[name] = (Simulator(specs[name], "free", backend="numpy"),
                     Simulator(specs[name], "free", backend="c"))
    return out


def assert_wrenches_agree(slow, quick) -> None:
    """Per wing, force and moment of the numpy reference and the compiled backend to 1e-12."""
    for side in ("left", "right"):
        for a, b in ((slow[side].force, quick[side].force),
                     (slow[side].moment, quick[side].moment)):
            assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(a)))


def assert_trajectories_agree(ref, fast) -> None:
    """qpos, qvel and ctrl of a numpy and a compiled Simulator to 1e-10."""
    for a, b in ((ref.data.qpos, fast.data.qpos), (ref.data.qvel, fast.data.qvel),
                 (ref.data.ctrl, fast.data.ctrl)):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-10 * np.max(np.abs(a)))


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["dronefly", "hawkmoth"]), phase=st.floats(0, 1),
       body=st.lists(finite, min_size=8, max_size=8),
       wings=st.lists(finite, min_size=12, max_size=12),
       params=st.lists(st.floats(0.1, 1.4), min_size=4, max_size=4))
def test_forces_agree_on_random_states(pairs, trims, name, phase, body, wings, params):
    ref, fast = pairs[name]
    kin = trims[name].kinematics.with_changes(alpha_down=params[0], alpha_up=params[1],
                                              mean_stroke=params[2] - 0.75,
                                              stroke_amplitude=1.2 + params[3])
    d = mujoco.MjData(ref.model)
    ref.set_kinematics(kin, kin.with_changes(alpha_down=params[1]), data=d)
    # a phase-continuous switch in progress: old and new kinematics blend
    ref.schedule_kinematics(kin.with_changes(alpha_up=params[0]), kin,
                            t_switch=(phase - 0.4) * ref.period, data=d)
    U = 3.0
    keys = ("u", "w", "q", "theta", "v", "p", "r", "phi")
    scale = {"u": U, "w": U, "v": U, "q": 0.05, "p": 0.05, "r": 0.05, "theta": 0.8, "phi": 0.8}
    ref.set_body_state({k: b * scale[k] for k, b in zip(keys, body, strict=True)}, d)
    ref.place_wings(phase * ref.period, data=d)
    wing_idx = np.concatenate([ref.handler.indices.wing_qpos[s] for s in ("left", "right")])
    d.qpos[wing_idx] += 0.3 * np.array(wings[:6])
    d.qvel[ref.handler.indices.wing_dofs] += 0.2 * np.array(wings[6:])
    d.time = phase * ref.period
    mujoco.mj_kinematics(ref.model, d)
    mujoco.mj_comPos(ref.model, d)
    mujoco.mj_comVel(ref.model, d)
    slow = ref.handler.numpy_wing_wrenches(ref.model, d)
    quick = fast.handler.wing_wrenches(fast.model, d)   # same layout: fast.model twin
    assert_wrenches_agree(slow, quick)


def test_registration_refuses_what_the_drive_cannot_drive(specs):
    """Repeated or out-of-range dof and actuator indices (a wing joint missing from a custom
    model, say) are refused, not driven wrongly."""
    sim = Simulator(specs["hawkmoth"], "free", backend="c")
    handler = sim.handler
    good = handler.indices
    try:
        handler.indices = dataclasses.replace(
            good, wing_dofs=np.r_[good.wing_dofs[:5], good.wing_dofs[4]])
        with pytest.raises(RuntimeError, match="model rejected"):
            native.register(handler)
        handler.indices = dataclasses.replace(
            good, wing_act={**good.wing_act, "right": np.r_[good.wing_act["right"][:2], -1]})
        with pytest.raises(RuntimeError, match="model rejected"):
            native.register(handler)
    finally:
        handler.indices = good
        assert native.register(handler)   # the valid entry back in the table


@pytest.mark.parametrize("n_strips", [1, 5, 37])
def test_forces_agree_for_strip_counts_that_need_padding(specs, n_strips):
    """The compiled strip loop pads each wing to a multiple of 4 strips (of no area)."""
    rng = np.random.default_rng(n_strips)
    for name in ("dronefly", "hawkmoth"):
        spec = specs[name].with_values({"wing.n_strips": n_strips})
        ref = Simulator(spec, "free", backend="numpy")
        fast = Simulator(spec, "free", backend="c")
        for _ in range(10):
            d = mujoco.MjData(ref.model)
            d.userdata[:] = ref.data.userdata
            ref.place_wings(rng.uniform() * ref.period, data=d)
            d.qvel[:] += rng.normal(size=ref.model.nv)
            mujoco.mj_forward(ref.model, d)
            slow = ref.handler.numpy_wing_wrenches(ref.model, d)
            quick = fast.handler.wing_wrenches(fast.model, d)
            assert_wrenches_agree(slow, quick)


@pytest.mark.parametrize("build", ["mjh_kernels", "mjh_kernels_baseline"])
def test_branch_free_kernels_match_libm_to_a_few_ulp(build):
    """The vectorisable tanh, atan2, sin/cos and 1/sqrt of the strip loop against numpy, as
    compiled for this CPU's instruction set and for baseline x86-64."""
    kernels = getattr(native.library(), build)
    ptr = ctypes.POINTER(ctypes.c_double)
    kernels.argtypes = [ptr, ptr, ctypes.c_int, ptr]
    kernels.restype = None
    rng = np.random.default_rng(7)
    half = 200_000
    x = np.concatenate([np.linspace(-25, 25, half), [0.0, -0.0, 19.06, 19.1, -40.0, 0.66, 1e-310],
                        10.0 ** rng.uniform(-300, 1.5, half) * rng.choice([-1, 1], half)])
    y = np.concatenate([np.linspace(-12, 12, half), [0.0, 1.0, 0.0, 2.0, 1e-300, 1.0, 3.0],
                        10.0 ** rng.uniform(-300, 7.9, half)])   # sin_cos's kernel: < 1e8
    out = np.empty(7 * len(x))
    kernels(x.ctypes.data_as(ptr), y.ctypes.data_as(ptr), len(x), out.ctypes.data_as(ptr))
    got = out.reshape(7, len(x))
    normal = np.abs(x) > 1e-300          # reciprocal_sqrt takes positive normal numbers
    expected = [np.tanh(x), np.tanh(x) * np.tanh(-0.5 * x), np.tanh(3 * x),
                np.arctan2(np.abs(x), np.abs(y)), np.sin(y), np.cos(y)]
    pairs = [*zip(got[:6], expected, strict=True), (got[6][normal], 1 / np.sqrt(np.abs(x[normal])))]
    for row, want in pairs:
        ulp = np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))
        assert np.max(np.abs(row - want) / ulp) <= 8
    assert got[0][half + 3] == 1.0 and got[0][half + 4] == -1.0   # saturated exactly
    assert np.signbit(got[0][half + 1])                           # tanh(-0) = -0


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_full_period_trajectories_agree(pairs, trims, name):
    ref, fast = pairs[name]
    for sim in (ref, fast):
        sim.set_kinematics(trims[name].kinematics)
        sim.reset({"u": 0.2, "q": 0.003, "theta": 0.05, "p": 0.01, "v": 0.05})
        sim.step(sim.steps_per_wingbeat)
    assert_trajectories_agree(ref, fast)


@pytest.mark.parametrize(("sabotage", "reason"), [
    ("n._load = lambda: (_ for _ in ()).throw(OSError('no compiler at install'))",
     "no compiler at install"),
    # a library built from older or newer sources than native.py (a stale build in place)
    ("n.INTERFACE_VERSION += 1", "stale compiled extension: interface version"),
])
def test_numpy_fallback_warns_once_and_runs(sabotage, reason):
    code = (f"import warnings, mjhover.physics.native as n; {sabotage};"
            "from mjhover.spec import load_spec; from mjhover.physics.simulator import Simulator;"
            "s = load_spec('dronefly');"
            "a = Simulator(s); b = Simulator(s); print(a.backend, b.backend)")
    proc = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True,
                          text=True, timeout=120, env={**os.environ, "MJHOVER_BACKEND": ""})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["numpy", "numpy"]
    warnings = [line for line in proc.stderr.splitlines() if "using the numpy backend" in line]
    assert len(warnings) == 1 and reason in warnings[0]


def test_the_library_and_native_agree_on_the_interface():
    lib = native.library()
    assert lib.mjh_interface_version() == native.INTERFACE_VERSION
    assert lib.mjh_nparam() == kinematics.N_PARAMS
    assert lib.mjh_registration_size() == ctypes.sizeof(native.Registration)


def test_load_refuses_another_interface_version(monkeypatch):
    native._load()   # the library as built passes
    built = native.INTERFACE_VERSION
    monkeypatch.setattr(native, "INTERFACE_VERSION", built + 1)
    with pytest.raises(OSError, match=rf"^stale compiled extension: interface version {built}, "
                                      rf"expected {built + 1}; reinstall with pip install -e \.$"):
        native._load()
    # a library from before the version was exported counts as version 1
    monkeypatch.setattr(native, "INTERFACE_VERSION", built)
    with pytest.raises(OSError, match=f"interface version 1, expected {built};"):
        native._check_interface(types.SimpleNamespace())


def test_load_refuses_another_nparam_or_registration_size(monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(native, "N_PARAMS", kinematics.N_PARAMS + 1)
        with pytest.raises(OSError, match=f"stale compiled extension: {kinematics.N_PARAMS} "
                                          f"kinematic parameters per wing, expected "
                                          f"{kinematics.N_PARAMS + 1} "):
            native._load()

    class Longer(ctypes.Structure):
        _fields_ = [*native.Registration._fields_, ("extra", ctypes.c_int)]

    monkeypatch.setattr(native, "Registration", Longer)
    size = native.library().mjh_registration_size()
    with pytest.raises(OSError, match=f"registration struct has {size} bytes, "
                                      f"native.Registration {ctypes.sizeof(Longer)};"):
        native._load()


def test_registration_mirrors_the_header():
    """native.Registration has mjhRegistration's fields (_qsaero.h) in order, with their types
    and array sizes, and native's constants are the header's."""
    header = (Path(native.__file__).parent / "_qsaero.h").read_text()
    constants = {k: int(v) for k, v in re.findall(r"^#define (MJH_\w+) (\d+)", header, re.M)}
    assert constants["MJH_INTERFACE_VERSION"] == native.INTERFACE_VERSION
    assert constants["MJH_NPARAM"] == kinematics.N_PARAMS
    assert constants["MJH_MAXSTRIP"] == native.MAXSTRIP
    assert constants["MJH_MAXBODYDOF"] == native.MAXBODYDOF
    assert constants["MJH_NWINGDOF"] == native.NWINGDOF
    body = re.search(r"typedef struct \{(.*?)\} mjhRegistration;", header, re.S).group(1)
    declared = []
    for declaration in re.sub(r"/\*.*?\*/", "", body, flags=re.S).split(";"):
        if declaration.strip():
            kind, names = declaration.split(None, 1)
            for name in names.split(","):
                dims = [constants.get(d) or int(d) for d in re.findall(r"\[(\w+)\]", name)]
                declared.append((name.split("[")[0].strip(), kind, dims))

    def describe(t):
        dims = []
        while hasattr(t, "_length_"):
            dims.append(t._length_)
            t = t._type_
        return {ctypes.c_int: "int", ctypes.c_double: "double"}[t], dims

    assert [(name, *describe(t)) for name, t in native.Registration._fields_] == declared


def test_registration_reads_only_the_handlers_documented_attributes(specs):
    sim = Simulator(specs["dronefly"], "free", backend="c")
    h = sim.handler
    names = ("model", "indices", "aero", "aerodynamics", "period", "stroke_plane_angle",
             "inflow_act", "inflow", "lag_act", "circulation")
    bare = types.SimpleNamespace(**{name: getattr(h, name) for name in names})
    assert bytes(native.build_registration(bare)) == bytes(native.build_registration(h))
    assert native.register(bare)


def test_registration_refuses_counts_beyond_its_arrays(specs):
    """mjh_register checks every count of the struct; native passes a count past an array's
    size on (filling what fits), so that the C refuses it."""
    sim = Simulator(specs["dronefly"], "free", backend="c")
    lib = native.library()
    address = ctypes.c_void_p(sim.model._address)
    for field, value in (("nstrip", 0), ("nstrip", native.MAXSTRIP + 1), ("nbody_dofs", 0),
                         ("nbody_dofs", native.MAXBODYDOF + 1), ("nwing_dofs", 5),
                         ("body_id", 0), ("body_id", sim.model.nbody)):
        reg = native.build_registration(sim.handler)
        setattr(reg, field, value)
        assert lib.mjh_register(address, ctypes.byref(reg), None) == native.REFUSED, (field, value)
    handler = sim.handler
    aero = handler.aero
    n = native.MAXSTRIP + 1
    handler.aero = {s: dataclasses.replace(
        a, span_y=np.resize(a.span_y, n), chord=np.resize(a.chord, n),
        x_cp=np.resize(a.x_cp, n), x_half_chord=np.resize(a.x_half_chord, n))
        for s, a in aero.items()}
    try:
        assert native.build_registration(handler).nstrip == n
        with pytest.raises(RuntimeError, match=f"model rejected .*more than {n - 1} strips"):
            native.register(handler)
    finally:
        handler.aero = aero
        assert native.register(handler)   # the valid entry back, tied to the model


def test_the_c_files_headers_are_build_dependencies_and_shipped():
    """Every header _qsaero.c includes (directly or not) is in setup.py's depends (a change
    rebuilds), in the sdist (MANIFEST.in) and in the wheel (package data)."""
    root = Path(__file__).resolve().parents[2]
    folder = root / "mjhover" / "physics"
    headers, todo = set(), ["_qsaero.c"]
    while todo:
        for name in re.findall(r'^#include "([^"]+)"', (folder / todo.pop()).read_text(), re.M):
            if name not in headers:
                headers.add(name)
                todo.append(name)
    assert "_qsaero_kernels.h" in headers
    setup_py = (root / "setup.py").read_text()
    manifest = (root / "MANIFEST.in").read_text().split()
    package_data = tomllib.loads((root / "pyproject.toml").read_text())[
        "tool"]["setuptools"]["package-data"]["mjhover.physics"]
    for name in headers:
        assert f'"mjhover/physics/{name}"' in setup_py
        assert "mjhover/physics/*.h" in manifest and name.endswith(".h")
        assert "*.h" in package_data

@pytest.mark.slow
@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_stability_results_do_not_depend_on_the_backend(specs, name):
    from mjhover.analysis.stability import Options, analyse

    results = {}
    for backend in ("numpy", "c"):
        report = analyse(specs[name], Options(checks=False, lateral=False, backend=backend)
                         ).to_dict()
        results[backend] = (report["floquet"]["exponents"], report["averaged"]["eigenvalues"],
                            report["averaged_along_orbit"]["eigenvalues"])
    for slow, fast in zip(results["numpy"], results["c"], strict=True):
        assert np.max(np.abs(complex_values(slow) - complex_values(fast))) < 1e-8


def test_asymmetric_and_blending_trajectories_agree(pairs, trims):
    """The compiled drive and aero outside the symmetric shortcut: left != right, mid-blend."""
    ref, fast = pairs["hawkmoth"]
    kin = trims["hawkmoth"].kinematics
    right = kin.with_changes(alpha_down=kin.alpha_down + 0.1, mean_stroke=kin.mean_stroke + 0.05)
    for sim in (ref, fast):
        sim.set_kinematics(kin, right)
        sim.reset({"u": 0.1, "p": 0.002})
        sim.schedule_kinematics(kin.with_changes(stroke_amplitude=kin.stroke_amplitude + 0.1),
                                kin, t_switch=0.3 * sim.period)
        sim.step(sim.steps_per_wingbeat)
    assert_trajectories_agree(ref, fast)
    assert abs(fast.body_state()["phi"]) > 1e-6   # the asymmetry did roll the body


@pytest.mark.parametrize("name", ["hawkmoth", "dronefly"])
def test_the_cycle_mean_is_the_same_bits_on_any_number_of_threads(specs, trims, name):
    """The compiled cycle mean shares its phases among threads and sums them in phase order:
    one data or several, the same bits (and the numpy backend's value to 1e-12)."""
    from mjhover.analysis.trim import cycle_mean

    velocity = {"u": 0.01, "w": -0.02, "q": 0.003}
    sim = Simulator(specs[name], "planar", backend="c")
    m, what = sim.model, mujoco.mjtState.mjSTATE_INTEGRATION
    sim.set_kinematics(trims[name].kinematics)
    sim.set_body_state(velocity)
    state = np.empty(mujoco.mj_stateSize(m, what))
    mujoco.mj_getState(m, sim.data, state, what)
    means = []
    for count in (1, 2, 3, 7):
        datas = [mujoco.MjData(m) for _ in range(count)]
        for d in datas:
            mujoco.mj_setState(m, d, state, what)
        means.append(native.cycle_mean(m, datas, sim.grid.finest_steps)[0])
    assert all(mean.tobytes() == means[0].tobytes() for mean in means[1:])
    assert cycle_mean(sim, trims[name].kinematics, velocity).aero_force.tobytes() == \
        means[0][:3].tobytes()   # the library's call, its threads as it chooses
    reference = Simulator(specs[name], "planar", backend="numpy")
    force = cycle_mean(reference, trims[name].kinematics, velocity).aero_force
    assert np.allclose(means[0][:3], force, rtol=0, atol=1e-12 * np.max(np.abs(force)))
    reference.close()
    sim.close()
