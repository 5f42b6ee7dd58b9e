"""Reliability, class 3: the compiled model table is memory-safe.

The C table keys its entries on the mjModel pointer. An entry used to outlive its model when
it was registered without the lifetime tie, and then drove whatever model MuJoCo later put at
the same address (a 1-DoF model's qpos went NaN as the drive wrote actuators it lacks); a
copied model flew silently without air loads or drive; a full table was a bare RuntimeError.
Now an entry lives exactly as long as its model, a lookup also checks the model's signature,
copies are attached (dm_control) or refused (raw MjModel), and closing an environment frees
its slot at once (docs/design.md#17-the-model-table).
"""

from __future__ import annotations

import copy
import ctypes
import gc
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from mjhover.core.errors import MjhoverError, NotAttachedError, TableFullError
from mjhover.insect.model import asset_path, attachment_stamp, model_xml, stamp_address
from mjhover.physics import native
from mjhover.physics.callbacks import REGISTRY, compile_xml
from mjhover.physics.handler import WingHandler, attach, new_stamp
from mjhover.physics.simulator import Simulator
from mjhover.rl import dmc

pytestmark = pytest.mark.skipif(native.library() is None,
                                reason=f"compiled backend not built: {native.unavailable_reason()}")

# a 1-DoF model: a slider falling under gravity, one motor, no userdata
ONE_DOF = """<mujoco><worldbody><body><joint name="z" type="slide" axis="0 0 1"/>
<geom size="0.1" mass="1"/></body></worldbody><actuator><motor joint="z"/></actuator></mujoco>"""
REFUSAL = "not attached"


@pytest.fixture
def compiled_callbacks():
    """The compiled callbacks themselves installed as MuJoCo's (as REGISTRY does when every
    handler is compiled), whatever the registry holds; removed afterwards."""
    lib = native.library()
    mujoco.set_mjcb_passive(lib.passive_callback)
    mujoco.set_mjcb_control(lib.control_callback)
    yield lib
    mujoco.set_mjcb_passive(None)
    mujoco.set_mjcb_control(None)


def stale_entry(spec, body="free") -> tuple[int, int]:
    """Register a model straight in the C table, without the lifetime tie, and free the model:
    the old bug's state. Returns the freed model's address and the registration id."""
    model = compile_xml(model_xml(spec, body))
    model.numeric_data[stamp_address(model)] = new_stamp()
    handler = WingHandler(model, spec)
    rid = ctypes.c_ulonglong(0)
    slot = native.library().mjh_register(ctypes.c_void_p(model._address),
                                         ctypes.byref(native.build_registration(handler)),
                                         ctypes.byref(rid))
    assert slot >= 0 and native.registered(model)
    address = model._address
    del handler, model
    gc.collect()
    return address, rid.value


def model_at(address: int, make, tries: int = 400):
    """Models from ``make(i)`` until MuJoCo puts one at ``address`` (None if it never does)."""
    kept = []   # kept alive, so that each try takes fresh memory
    for i in range(tries):
        model = make(i)
        if model._address == address:
            return model
        kept.append(model)
    return None


def recycled(spec, make, body="free"):
    """A model from ``make`` at the address of a freed model whose entry is still in the
    table; (model, address, registration id). Retries with a new stale entry (the allocator
    does not always hand the address back at once)."""
    for _ in range(30):
        address, rid = stale_entry(spec, body)
        model = model_at(address, make)
        if model is not None:
            return model, address, rid
        native.library().mjh_unregister(ctypes.c_void_p(address), rid)
    pytest.skip("MuJoCo never reused a freed model's address")


def fly(model, data, nstep: int) -> np.ndarray:
    rows = []
    for _ in range(nstep):
        mujoco.mj_step(model, data)
        rows.append(np.r_[data.qpos, data.qvel, data.ctrl, data.qfrc_passive])
    return np.array(rows)


def flight(sim: Simulator, nstep: int) -> np.ndarray:
    rows = []
    for _ in range(nstep):
        sim.step()
        rows.append(np.r_[sim.data.time, sim.data.qpos, sim.data.qvel, sim.data.ctrl])
    return np.array(rows)


def used() -> int:
    return native.table_usage()[0]


# -- 1. an entry never outlives its model, and never acts on another ----------------------

def test_native_register_ties_the_entry_to_the_models_lifetime(specs):
    """native.register is the only way the package enters a model, and it ties the entry to
    the model itself: no attach, no handler kept, yet the slot goes with the model."""
    before = used()
    model = compile_xml(model_xml(specs["dronefly"], "planar"))
    entry = native.register(WingHandler(model, specs["dronefly"]))
    assert entry.alive and native.registered(model) and used() == before + 1
    del model   # no gc.collect: the finalizer runs as the model is freed
    assert not entry.alive and used() == before


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_an_attached_model_takes_its_entries_with_it(specs, name):
    """A simulator's models (two on a refined step grid: the fine one too) hold their table
    entries while they exist, and give them back when they go."""
    gc.collect()   # models an earlier test left to the collector go now, not mid-test
    before, handlers = used(), len(REGISTRY._handlers)
    sim = Simulator(specs[name], "free")
    models = [sim.model] + ([sim.fine_model] if sim.fine_model is not None else [])
    assert len(models) == sim.table_slots == sim.grid.models
    assert all(native.registered(model) for model in models)
    assert used() == before + sim.table_slots
    del sim, models
    gc.collect()
    assert used() == before and len(REGISTRY._handlers) == handlers


def test_a_stale_entry_never_acts_on_a_one_dof_model_at_its_address(specs, compiled_callbacks):
    """The old bug: a freed insect model's entry, a 1-DoF model at its address. It is not
    registered, so the compiled callbacks leave it alone: it falls exactly like a twin
    stepped with no callbacks, its actuator untouched."""
    template = mujoco.MjModel.from_xml_string(ONE_DOF)

    def make(i):   # a compile and a copy in turn (mj_copyModel allocates the struct first)
        return mujoco.MjModel.from_xml_string(ONE_DOF) if i % 2 else copy.copy(template)

    model, address, rid = recycled(specs["hawkmoth"], make)
    try:
        assert model._address == address and not native.registered(model)
        with pytest.raises(RuntimeError, match="not registered"):
            native.wrenches(model, mujoco.MjData(model))
        data, twin = mujoco.MjData(model), mujoco.MjData(template)
        nstep = 50
        path = fly(model, data, nstep)
        mujoco.set_mjcb_passive(None)
        mujoco.set_mjcb_control(None)
        reference = fly(template, twin, nstep)
        assert np.all(np.isfinite(path)) and np.array_equal(path, reference)
        assert np.all(data.ctrl == 0) and np.all(data.qfrc_passive == 0)
        # it fell freely: semi-implicit Euler's v_n = -g n h, z_n = -g h^2 n (n + 1) / 2
        g, h = -model.opt.gravity[2], model.opt.timestep
        assert data.qvel[0] == pytest.approx(-g * nstep * h, rel=1e-12)
        assert data.qpos[0] == pytest.approx(-g * h * h * nstep * (nstep + 1) / 2, rel=1e-12)
    finally:
        native.library().mjh_unregister(ctypes.c_void_p(address), rid)


def test_a_stale_entry_never_acts_on_the_same_insect_at_its_address(specs, compiled_callbacks):
    """Every size matches (the same insect compiled again), only the attachment stamp
    differs: the new model is not the entry's. Unattached and stamp 0, it is neither driven
    nor refused; its wings hang under gravity exactly as with no callbacks."""
    spec = specs["hawkmoth"]
    template = compile_xml(model_xml(spec, "free"))
    model, address, rid = recycled(spec, lambda i: copy.copy(template))
    try:
        assert (model.nq, model.nv, model.nu, model.nbuffer) == (
            template.nq, template.nv, template.nu, template.nbuffer)
        assert attachment_stamp(model) == 0 and not native.registered(model)
        data, twin = mujoco.MjData(model), mujoco.MjData(template)
        path = fly(model, data, 20)
        mujoco.set_mjcb_passive(None)
        mujoco.set_mjcb_control(None)
        assert np.array_equal(path, fly(template, twin, 20))
        assert np.all(data.ctrl == 0)
        assert np.ptp(path[:, 2]) > 0   # the body fell (no lift, no drive)
    finally:
        native.library().mjh_unregister(ctypes.c_void_p(address), rid)


def test_the_signature_leaves_out_what_a_user_may_change(specs):
    """Timestep and masses are read live by the callbacks, so changing them keeps the model
    registered: at half the timestep the drive still holds the wings on their kinematics."""
    sim = Simulator(specs["dronefly"], "planar")
    sim.reset()
    sim.model.opt.timestep = 0.5 * sim.timestep
    sim.model.body_mass[sim.handler.indices.body_id] *= 1.01
    assert native.registered(sim.model)
    sim.step(sim.steps_per_wingbeat)
    error = sim.wing_angles() - sim.wing_reference(sim.data.time)
    assert np.max(np.abs(error)) < 1e-4   # rad: tracked (unregistered, the wings would drop)


def test_each_attachment_stamps_the_model_afresh(specs):
    """The MJCF (and the committed assets) carry stamp 0; every attachment a new nonzero one,
    which the C entry keeps as part of the model's signature."""
    for body in ("free", "planar"):
        assert attachment_stamp(mujoco.MjModel.from_xml_path(
            str(asset_path("dronefly", body)))) == 0
    sim = Simulator(specs["dronefly"], "planar")
    first = attachment_stamp(sim.model)
    again = attach(sim.model, specs["dronefly"])
    assert first != 0 and attachment_stamp(sim.model) not in (0, first)
    assert native.registered(sim.model) and REGISTRY.handler_for(sim.model) is again
    sim.model.numeric_data[stamp_address(sim.model)] = first   # not the entry's stamp now
    assert not native.registered(sim.model)


# -- 2. a copied model is driven like the original, or refused ------------------------------

@pytest.mark.parametrize("how", ["deepcopy", "copy", "pickle"])
def test_a_raw_copy_of_an_attached_model_is_refused_when_stepped(specs, how):
    """A copy is not attached (MuJoCo copies the stamp, not the table entry): stepping it is
    an error, not a flight without air loads or drive. The original, and a twin of it, fly on
    undisturbed, bitwise."""
    sim, twin = Simulator(specs["hawkmoth"], "free"), Simulator(specs["hawkmoth"], "free")
    for s in (sim, twin):
        s.reset({"u": 0.05})
    clone = {"deepcopy": copy.deepcopy, "copy": copy.copy,
             "pickle": lambda m: pickle.loads(pickle.dumps(m))}[how](sim.model)
    assert attachment_stamp(clone) == attachment_stamp(sim.model) != 0
    assert not native.registered(clone) and REGISTRY.handler_for(clone) is None
    data = mujoco.MjData(clone)
    data.userdata[:] = sim.data.userdata
    assert REGISTRY.dispatches_natively()
    with REGISTRY.installed(), pytest.raises(mujoco.FatalError, match=REFUSAL):
        mujoco.mj_step(clone, data)
    assert np.array_equal(flight(sim, 30), flight(twin, 30))


def test_the_python_dispatchers_refuse_a_copy_too(specs):
    """With a numpy handler in the registry the Python dispatchers run: they refuse a copy
    with NotAttachedError, the same rule in Python."""
    sim = Simulator(specs["dronefly"], "planar", backend="numpy")
    clone = copy.deepcopy(sim.model)
    assert attachment_stamp(clone) != 0
    assert not REGISTRY.dispatches_natively()
    with REGISTRY.installed(), pytest.raises(NotAttachedError, match=REFUSAL):
        mujoco.mj_step(clone, mujoco.MjData(clone))
    assert issubclass(NotAttachedError, MjhoverError)


def test_an_attached_copy_flies_bitwise_like_the_original(specs):
    """The remedy the refusal names: attach the copy, and it is driven exactly like the
    original (the same registration, so the same maths, bit for bit)."""
    spec = specs["hawkmoth"]
    sim = Simulator(spec, "free")
    sim.reset({"w": 0.03, "q": 0.001})
    clone = Simulator(spec, "free", model=copy.deepcopy(sim.model), data=copy.deepcopy(sim.data))
    clone.data.userdata[:] = sim.data.userdata
    assert native.registered(clone.model) and native.registered(sim.model)
    assert attachment_stamp(clone.model) != attachment_stamp(sim.model)
    assert np.array_equal(flight(clone, 60), flight(sim, 60))


def test_compiling_under_the_compiled_callbacks_is_not_refused(specs):
    """MuJoCo runs the callbacks while it compiles (4 calls each, measured), before anyone
    could attach the model; the model has stamp 0 then, so the refusal does not trip."""
    sim = Simulator(specs["dronefly"], "free")   # gives REGISTRY a compiled handler
    with REGISTRY.installed():
        assert mujoco.get_mjcb_control() is native.library().control_callback
        fresh = compile_xml(model_xml(specs["dronefly"], "free"))
        loaded = mujoco.MjModel.from_xml_path(str(asset_path("dronefly", "free")))
        mujoco.mj_step(loaded, mujoco.MjData(loaded))   # never attached: MuJoCo alone
    assert attachment_stamp(fresh) == 0 and attachment_stamp(loaded) == 0
    assert sim.model is not fresh


def test_a_single_threaded_rollout_of_a_copy_raises(specs):
    from mujoco import rollout

    sim = Simulator(specs["dronefly"], "free")
    clone = copy.deepcopy(sim.model)
    data = mujoco.MjData(clone)
    state = np.zeros((1, mujoco.mj_stateSize(clone, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    with REGISTRY.installed(), pytest.raises(mujoco.FatalError, match=REFUSAL):
        rollout.rollout(clone, data, state, nstep=3)


def test_a_threaded_rollout_of_a_copy_ends_the_process_with_the_message(tmp_path):
    """MuJoCo turns mju_error into an exception only in the calling thread; in a rollout's
    worker thread its default handler prints the message (and appends it to MUJOCO_LOG.TXT in
    the working folder) and exits with status 1. One copy flies beside its original here: when
    several workers refuse at the same moment, their exits race inside MuJoCo and the process
    may die of a signal instead (seen about once in six runs with four copies on two threads).
    Documented in docs/design.md#17-the-model-table."""
    script = textwrap.dedent("""
        import copy, mujoco, numpy as np
        from mujoco import rollout
        from mjhover.physics.callbacks import REGISTRY
        from mjhover.physics.simulator import Simulator
        from mjhover.spec import load_spec
        sim = Simulator(load_spec("dronefly"), "free")
        clone = copy.deepcopy(sim.model)
        state = np.zeros((2, mujoco.mj_stateSize(clone, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
        with REGISTRY.installed():
            rollout.rollout([sim.model, clone], [mujoco.MjData(clone) for _ in range(2)],
                            state, nstep=3)
        print("flew")
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert run.returncode == 1, run.stderr
    assert REFUSAL in run.stderr and "flew" not in run.stdout
    assert "Traceback" not in run.stderr     # MuJoCo's worker-thread handler, not Python's
    assert REFUSAL in (tmp_path / "MUJOCO_LOG.TXT").read_text()


@pytest.fixture(scope="module")
def dm_physics(specs):
    physics = dmc.Physics.for_insect(specs["dronefly"], "free")
    physics.sim.reset({"u": 0.02, "p": 0.001})
    physics.step(37)   # mid-wingbeat, with a kinematics switch in progress
    physics.sim.schedule_kinematics(*physics.sim.kinematics().values(),
                                    t_switch=physics.data.time)
    return physics


def dm_flight(physics: dmc.Physics, nstep: int) -> np.ndarray:
    rows = []
    for _ in range(nstep):
        physics.step()
        rows.append(np.r_[physics.data.time, physics.data.qpos, physics.data.qvel,
                          physics.data.ctrl])
    return np.array(rows)


@pytest.mark.parametrize("how", ["copy", "pickle", "deepcopy"])
def test_a_dm_control_copy_is_attached_and_flies_bitwise_like_the_original(dm_physics, how):
    clone = {"copy": lambda p: p.copy(share_model=False),
             "pickle": lambda p: pickle.loads(pickle.dumps(p)),
             "deepcopy": copy.deepcopy}[how](dm_physics)
    assert clone.model.ptr is not dm_physics.model.ptr
    assert native.registered(clone.model.ptr) and clone.sim.model is clone.model.ptr
    assert np.array_equal(clone.data.userdata, dm_physics.data.userdata)
    reference = copy.deepcopy(dm_physics)   # the original continued, not disturbed
    path = dm_flight(clone, 80)
    assert np.array_equal(path, dm_flight(reference, 80))
    assert np.ptp(path[:, 4]) > 0   # it flew (the wings moved: the drive acted)


def test_a_dm_control_copy_sharing_the_model_flies_it_without_owning_it(specs):
    physics = dmc.Physics.for_insect(specs["dronefly"], "free")
    physics.sim.reset({"w": 0.02})
    shared = physics.copy(share_model=True)
    assert shared.model.ptr is physics.model.ptr and shared.sim.data is shared.data.ptr
    assert shared.data.ptr is not physics.data.ptr
    assert np.array_equal(dm_flight(shared, 40), dm_flight(physics, 40))
    shared.close()   # frees nothing: the original attached the model
    assert native.registered(physics.model.ptr)
    physics.close()
    assert not native.registered(physics.model.ptr)
    with pytest.raises(NotAttachedError):
        shared.step()


# -- 3. a full table is a clear error; closing frees a slot at once ---------------------------

def test_the_table_holds_256_models_and_the_next_is_a_clear_error(specs):
    spec = specs["dronefly"]
    template = compile_xml(model_xml(spec, "planar"))
    capacity = native.table_usage()[1]
    assert capacity == native.TABLE_CAPACITY == 256
    header = (Path(native.__file__).parent / "_qsaero.h").read_text()
    assert f"#define MJH_MAXENTRY {capacity} " in header
    models = [copy.copy(template) for _ in range(capacity - used())]
    handlers = [attach(m, spec) for m in models]
    assert used() == capacity   # 256 live models, each attached
    extra = copy.copy(template)
    before = len(REGISTRY._handlers)
    with pytest.raises(TableFullError) as caught:
        attach(extra, spec)
    message = str(caught.value)
    assert "\n" not in message and "256" in message and "close" in message
    assert isinstance(caught.value, MjhoverError)
    # the failed attach left nothing behind: no stamp, no handler
    assert attachment_stamp(extra) == 0 and len(REGISTRY._handlers) == before
    handlers[0].detach()   # one freed slot is enough, at once
    assert used() == capacity - 1
    assert attach(extra, spec).native and used() == capacity
    del models, handlers, extra
    gc.collect()


def test_closing_an_env_frees_its_slot_at_once(specs):
    gym.make("mjhover/DroneflyHoverPlanar-v0").close()   # the hover orbit is cached now
    gc.collect()   # the orbit's simulators go now, so that used() counts what stays
    spec = specs["dronefly"]
    template = compile_xml(model_xml(spec, "planar"))
    models = [copy.copy(template) for _ in range(native.TABLE_CAPACITY - used() - 1)]
    handlers = [attach(m, spec) for m in models]
    env = gym.make("mjhover/DroneflyHoverPlanar-v0")   # the 256th
    env.reset(seed=0)
    with pytest.raises(TableFullError):
        gym.make("mjhover/DroneflyHoverPlanar-v0")   # the 257th
    model = env.unwrapped.model
    env.close()
    assert not native.registered(model) and REGISTRY.handler_for(model) is None
    again = gym.make("mjhover/DroneflyHoverPlanar-v0")   # fits, without a gc.collect
    again.reset(seed=0)
    assert np.all(np.isfinite(again.step(np.zeros(again.action_space.shape))[0]))
    again.close()
    del models, handlers
    gc.collect()


def test_a_closed_env_refuses_to_step_and_its_model_is_refused_too(specs):
    env = gym.make("mjhover/DroneflyHoverPlanar-v0")
    env.reset(seed=1)
    inner = env.unwrapped
    env.close()
    env.close()   # idempotent
    with pytest.raises(NotAttachedError, match="closed"):
        inner.step(np.zeros(inner.action_space.shape))
    with pytest.raises(NotAttachedError, match="closed"):
        inner.sim.reset()
    data = copy.copy(inner.data)
    qpos = data.qpos.copy()
    other = Simulator(specs["dronefly"], "planar")   # compiled dispatchers installed
    with REGISTRY.installed(), pytest.raises(mujoco.FatalError, match=REFUSAL):
        mujoco.mj_step(inner.model, data)
    assert np.array_equal(data.qpos, qpos)   # refused before it integrated anything
    before = used()
    del env, inner, data
    gc.collect()   # the finalizers find nothing left to do, and free no one else's entry
    assert used() == before and native.registered(other.model)


def test_a_released_entry_never_frees_a_later_one_at_the_same_address(specs):
    """Release is by registration id: a closed model's finalizer, when it finally runs,
    leaves alone a model registered since (here the same model attached again)."""
    sim = Simulator(specs["dronefly"], "planar")
    old = sim.handler
    sim.close()
    assert sim.closed and not native.registered(sim.model)
    with pytest.raises(NotAttachedError):
        sim.step()
    new = attach(sim.model, specs["dronefly"])
    old.detach()   # again, late: nothing happens to the new registration
    assert native.registered(sim.model) and REGISTRY.handler_for(sim.model) is new


def test_closing_a_dm_control_env_frees_its_slot(specs):
    before = used()
    with dmc.load("dronefly", body="planar") as env:
        env.reset()
        env.step(np.zeros(env.action_spec().shape))
        model = env.physics.model.ptr
        assert native.registered(model) and used() == before + 1
    assert not native.registered(model) and used() == before
    with pytest.raises(NotAttachedError, match="closed"):
        env.physics.step()
