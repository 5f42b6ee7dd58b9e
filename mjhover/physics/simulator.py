"""The simulator: an insect's MjModel/MjData, stepped with its wing drive and aerodynamics.

Units mm, mg, ms; see :mod:`mjhover.core.units`. Body states are in Sun's convention
(:mod:`mjhover.insect.bodystate`). The model gets its physics from
:func:`mjhover.physics.handler.attach`;
the simulator resets, settles the wings, schedules kinematics and steps.

**Wing drive.** The wing joints follow the prescribed kinematics whatever the body does
(:mod:`mjhover.physics.drive`). The wing motion the drive produces is a fixed periodic function of
time; :meth:`Simulator.reset` starts the wings on that settled motion (the drive flown for 12
time constants from the analytic state, cached), so that a flight restarted at any wingbeat
continues as an uninterrupted one (to about 1e-10).

**Integrator.** RK4. MuJoCo's Euler integrator is first order for this coupled system: with
the wing flipping through about 125 deg in a quarter period it lost about 11 % of the wing
momentum exchanged during each flip at 500 steps per wingbeat (measured with air and gravity
off), while RK4 at 200 steps keeps it to about 0.06 % (``tests/physics/test_simulator.py`` bounds
it). RK4 evaluates the callbacks four times per step at the stage times.

**Step grid.** :meth:`Simulator.step` advances whole timesteps of ``T / steps_per_wingbeat``
(outer steps); those of the spec's refined windows around the wing flips
(:mod:`mjhover.physics.grid`) it flies as ``flip_substeps`` MuJoCo steps of a second model,
:attr:`Simulator.fine_model`, the same insect at the fine timestep with its own handler.
Whatever steps an insect (the threaded rollouts, the environments, the renderer) goes through
:meth:`Simulator.step` or :meth:`Simulator.plan`, so every site flies the same grid; a bare
``mj_step`` of :attr:`Simulator.model` flies the uniform outer grid instead. The fine model is
a copy made at construction: options changed on ``model`` afterwards do not reach it.

**Kinematic parameters** of both wings live in ``d.userdata`` (layout in
:mod:`mjhover.insect.kinematics`: old and new parameters and a switch time, for phase-continuous
changes), so the callbacks are pure functions of ``(m, d)`` and each MjData can fly its own
kinematics.
"""

from __future__ import annotations

import copy
import threading
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager

import mujoco
import numpy as np

from mjhover.core.errors import NotAttachedError, ParameterError, require_finite, require_int
from mjhover.core.units import M_PER_S2_TO_MM_PER_MS2
from mjhover.insect import bodystate
from mjhover.insect.kinematics import (
    SIDES,
    WingKinematics,
    joint_state,
    pack_userdata,
    spec_kinematics,
    unpack_userdata,
)
from mjhover.insect.model import BodyJoints, check_body, model_xml
from mjhover.insect.resolved import ResolvedInsect, resolve
from mjhover.physics.callbacks import REGISTRY, compile_xml
from mjhover.physics.drive import DRIVE_BANDWIDTH_STEPS, SETTLE_BANDWIDTHS
from mjhover.physics.grid import StepGrid
from mjhover.physics.handler import WingWrench, attach
from mjhover.spec import InsectSpec

SETTLED_CACHE_SIZE = 1024   # settled wing motions kept per simulator (least recently used go)
PHASE_TABLES_KEPT = 4       # phase_joint_states tables kept per simulator


class Simulator:
    """One insect in MuJoCo: model, data, wing drive and aerodynamics.

    ``body`` is ``"planar"`` (x, z, pitch) or ``"free"`` (6 DoF); with
    ``aerodynamics=False`` the passive callback applies no air loads (for conservation
    checks; :meth:`aero_wrenches` still evaluates them); ``integrator`` other than RK4 is for
    numerical checks only; ``backend`` is ``"auto"`` (compiled if built, else numpy),
    ``"c"`` or ``"numpy"``. ``model`` and ``data`` fly an insect model compiled elsewhere
    (dm_control's physics) instead of compiling one. Kinematic parameters
    are set with :meth:`set_kinematics`; :meth:`reset` places the body and the wings at a
    wingbeat phase; :meth:`step` advances with the callbacks installed. :meth:`close` frees
    the model's slot in the compiled backend's table at once (at most 256 models are attached
    at a time); a closed simulator refuses to reset or step.
    """

    def __init__(self, spec: InsectSpec | ResolvedInsect, body: BodyJoints = "planar",
                 aerodynamics: bool = True, integrator: str = "RK4", backend: str = "auto",
                 *, model: mujoco.MjModel | None = None, data: mujoco.MjData | None = None):
        body = check_body(body)
        self.insect = resolve(spec)
        self.spec = spec = self.insect.spec
        self.body = body
        self.model = compile_xml(model_xml(spec, body, integrator)) if model is None \
            else model
        self.data = mujoco.MjData(self.model) if data is None else data
        free = self.model.njnt > 0 and self.model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
        if free != (body == "free"):
            raise ParameterError(f"body: {body!r} does not match the model, "
                                 f"whose body has {'a free joint' if free else 'planar joints'}")
        self.handler = attach(self.model, spec, aerodynamics, backend)
        self.period = self.handler.period
        self.timestep = float(self.model.opt.timestep)
        self.steps_per_wingbeat = spec.simulation.steps_per_wingbeat
        self.grid = StepGrid.of(spec)
        self.fine_model: mujoco.MjModel | None = None   # the refined steps' model
        self.fine_handler = None
        if not self.grid.uniform:
            self.fine_model = copy.copy(self.model)
            self.fine_model.opt.timestep = self.timestep / self.grid.substeps
            try:
                self.fine_handler = attach(self.fine_model, spec, aerodynamics, backend)
            except BaseException:
                self.handler.detach()
                raise
        self.backend = self.handler.backend
        #: the air-load states among the simulator's (``aero.inflow``, ``aero.circulation``):
        #: beside the body state in :meth:`state`, :meth:`reset` and the Floquet coordinates
        self.aero_states: tuple[str, ...] = (
            (() if self.handler.inflow is None else (bodystate.INFLOW,))
            + (() if self.handler.circulation is None else bodystate.LAG_STATES[body]))
        #: the air-load states of symmetric flight (all but the lag's antisymmetric ones):
        #: the orbit's unknowns beside the longitudinal state
        self.symmetric_air_states: tuple[str, ...] = tuple(
            n for n in self.aero_states if n not in bodystate.LAG_ANTISYMMETRIC)
        #: the air-load states from MuJoCo's activations and back (:meth:`air_state`)
        self.air_reading, self.air_writing = self._air_maps()
        self.weight = self.model.body_subtreemass[self.handler.indices.body_id] * (
            spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2)
        self._settled: OrderedDict[tuple[bytes, float, float | None],
                                   tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._workers: list[mujoco.MjData] = []
        self._phases: OrderedDict[tuple[bytes, int], list] = OrderedDict()
        self._spare: list[mujoco.MjData] = []   # scratch data lent by scratch()
        self._spare_lock = threading.Lock()
        self.set_kinematics(spec_kinematics(spec))

    # -- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        """Detach the model now (its table slot and callback entry go; idempotent). The
        model and data stay readable; stepping or resetting is refused afterwards."""
        self.handler.detach()
        if self.fine_handler is not None:
            self.fine_handler.detach()

    @property
    def table_slots(self) -> int:
        """Slots of the compiled backend's model table this simulator holds (2 with a
        refined grid: its fine model is attached too)."""
        return self.grid.models

    @property
    def closed(self) -> bool:
        return not self.handler.attached

    def _check_open(self) -> None:
        if not self.handler.attached:
            raise NotAttachedError("this simulator was closed: its model is no longer "
                                   "attached (create a new one)")

    # -- kinematics ---------------------------------------------------------------------
    def set_kinematics(self, left: WingKinematics, right: WingKinematics | None = None,
                       data: mujoco.MjData | None = None) -> None:
        """Store the wing kinematic parameters (right defaults to the mirror of left), in
        force at all times (no switch)."""
        d = self.data if data is None else data
        d.userdata[:] = pack_userdata((left, left if right is None else right))

    def schedule_kinematics(self, left: WingKinematics, right: WingKinematics | None = None,
                            t_switch: float | None = None,
                            data: mujoco.MjData | None = None) -> None:
        """Switch to new parameters phase-continuously: the wings blend from the parameters in
        force now to these over one period starting at ``t_switch`` (default: now)."""
        d = self.data if data is None else data
        _, current, _ = unpack_userdata(d.userdata)
        d.userdata[:] = pack_userdata(current, (left, left if right is None else right),
                                      d.time if t_switch is None else t_switch)

    def kinematics(self, data: mujoco.MjData | None = None) -> dict[str, WingKinematics]:
        """The kinematic parameters in force after the last switch, by side."""
        _, new, _ = unpack_userdata((self.data if data is None else data).userdata)
        return dict(zip(SIDES, new, strict=True))

    def place_wings(self, t: float, data: mujoco.MjData | None = None) -> None:
        """Put the wing joints exactly on the analytic kinematics (angles and rates) at t (ms)."""
        d = self.data if data is None else data
        self.set_wing_states({side: joint_state(d.userdata, side, t, self.period)
                              for side in SIDES}, d)

    def set_wing_states(self, states: dict[str, tuple[np.ndarray, ...]],
                        data: mujoco.MjData | None = None) -> None:
        """Put each wing's joints at its (angles, rates, ...) of ``states`` (by side, rad and
        rad/ms, as :func:`~mjhover.insect.kinematics.joint_state` and
        :meth:`phase_joint_states` give them; what follows the rates is not read)."""
        d = self.data if data is None else data
        for side in SIDES:
            d.qpos[self.handler.indices.wing_qpos[side]] = states[side][0]
            d.qvel[self.handler.indices.wing_dof[side]] = states[side][1]

    def phase_joint_states(self, n: int, data: mujoco.MjData | None = None
                           ) -> list[dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """The analytic (angles, rates, accelerations) of each wing at the ``n`` phases
        t = k T / n (k = 0 .. n-1) of the kinematics in ``data``, as :meth:`set_wing_states`
        takes them (kept for the last few kinematics: the cycle means of one trim share
        them). Read-only arrays."""
        d = self.data if data is None else data
        key = (d.userdata.tobytes(), n)
        table = self._phases.get(key)
        if table is None:
            table = []
            for k in range(n):
                t = k * self.period / n
                row = {side: joint_state(d.userdata, side, t, self.period) for side in SIDES}
                for arrays in row.values():
                    for a in arrays:
                        a.flags.writeable = False
                table.append(row)
            self._phases[key] = table
            while len(self._phases) > PHASE_TABLES_KEPT:
                self._phases.popitem(last=False)
        else:
            self._phases.move_to_end(key)
        return table

    def settle_wings(self, t: float, data: mujoco.MjData | None = None) -> None:
        """Put the wing joints on the drive's settled periodic motion at time t (ms).

        The drive's motion does not depend on the body, so it is computed once per
        (kinematics, phase) by flying the drive from the analytic state
        ``SETTLE_BANDWIDTHS`` time constants earlier; what is left of the start-up transient
        is below (1 + 12) e^-12 = 8e-5 of the 1.5e-6 rad pattern, about 1e-10 rad.
        """
        self._check_open()
        d = self.data if data is None else data
        wings = self.handler.indices.wing_dofs
        qpos_idx = np.concatenate([self.handler.indices.wing_qpos[s] for s in SIDES])
        phase = round((t / self.period) % 1.0, 12)
        old, new, t_switch = unpack_userdata(d.userdata)
        since = None
        if t - self.period >= t_switch + self.period:     # the blend is long over
            userdata = pack_userdata(new)
        elif t <= t_switch:                                # the switch is still to come
            userdata = pack_userdata(old)
        else:   # inside a blend the settled motion depends on the time since the switch too
            userdata = d.userdata.copy()
            since = round((t - t_switch) / self.period, 12)
        key = (userdata.tobytes(), phase, since)
        if key in self._settled:
            self._settled.move_to_end(key)
        else:
            steps = int(SETTLE_BANDWIDTHS * DRIVE_BANDWIDTH_STEPS)
            with self.scratch() as scratch:
                scratch.userdata[:] = d.userdata
                scratch.time = t - steps * self.timestep
                self.place_wings(scratch.time, scratch)
                with REGISTRY.installed():
                    mujoco.mj_forward(self.model, scratch)
                self.step(steps, scratch)
                self._settled[key] = (scratch.qpos[qpos_idx].copy(),
                                      scratch.qvel[wings].copy())
            if len(self._settled) > SETTLED_CACHE_SIZE:
                self._settled.popitem(last=False)
        d.qpos[qpos_idx], d.qvel[wings] = self._settled[key]

    # -- body state ---------------------------------------------------------------------
    def set_body_state(self, state: dict[str, float], data: mujoco.MjData | None = None) -> None:
        """Set the body from Sun-convention values (missing keys are zero)."""
        bodystate.set_body_state(self.data if data is None else data, self.body, state)

    def body_state(self, data: mujoco.MjData | None = None) -> dict[str, float]:
        """The body state in Sun's convention, with positions (mm) and heading."""
        return bodystate.body_state(self.data if data is None else data, self.body)

    def hover_air_state(self) -> dict[str, float]:
        """The air-load states at their hover values (the inflow at v_0, mm/ms; the Wagner
        lag's at 0), the default where a state dict leaves them out; empty without any."""
        out = {}
        if self.handler.inflow is not None:
            out[bodystate.INFLOW] = self.handler.inflow.hover_inflow
        for name in self.aero_states:
            out.setdefault(name, 0.0)
        return out

    def air_state(self, data: mujoco.MjData | None = None) -> dict[str, float]:
        """The air-load states (:attr:`aero_states`) as ``data`` holds them: the inflow
        (mm/ms) and the Wagner lag's terms (mm^2/ms: each the mean of the two wings', and in
        6 DoF half their difference, left less right; :attr:`air_reading`)."""
        d = self.data if data is None else data
        return dict(zip(self.aero_states, (float(x) for x in self.air_reading @ d.act),
                        strict=True))

    def set_air_state(self, values: dict[str, float], data: mujoco.MjData | None = None
                      ) -> None:
        """Put the air-load states at ``values`` (the names of :attr:`aero_states`, units of
        :meth:`air_state`), those left out at their hover values (:attr:`air_writing`)."""
        if not self.aero_states:
            return
        d = self.data if data is None else data
        values = {**self.hover_air_state(), **values}
        d.act[:] = self.air_writing @ np.array([require_finite(name, values[name])
                                                for name in self.aero_states])

    def _air_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """(reading, writing): the air-load states from the activations, states = reading @
        act, and back, act = writing @ states (every activation is an air-load state's)."""
        names, na = self.aero_states, self.model.na
        reading, writing = np.zeros((len(names), na)), np.zeros((na, len(names)))
        h = self.handler
        if h.inflow is not None:
            i = names.index(bodystate.INFLOW)
            reading[i, h.inflow_adr] = writing[h.inflow_adr, i] = 1.0
        if h.circulation is not None:
            left, right = h.lag_adr[SIDES[0]], h.lag_adr[SIDES[1]]
            for term in range(len(bodystate.LAG_SYMMETRIC)):
                i = names.index(bodystate.LAG_SYMMETRIC[term])
                reading[i, [left[term], right[term]]] = 0.5
                writing[[left[term], right[term]], i] = 1.0
                if bodystate.LAG_ANTISYMMETRIC[term] in names:
                    j = names.index(bodystate.LAG_ANTISYMMETRIC[term])
                    reading[j, left[term]], reading[j, right[term]] = 0.5, -0.5
                    writing[left[term], j], writing[right[term], j] = 1.0, -1.0
        return reading, writing

    def state(self, data: mujoco.MjData | None = None) -> dict[str, float]:
        """:meth:`body_state` and the air-load states (:meth:`air_state`), what a period run
        ends in."""
        d = self.data if data is None else data
        return {**bodystate.body_state(d, self.body), **self.air_state(d)}

    def reset(self, body: dict[str, float] | None = None, time: float = 0.0,
              data: mujoco.MjData | None = None) -> None:
        """Body at the given state (default: reference attitude at rest), wings on the drive's
        settled motion at ``time`` (ms), the air-load states (if any) at their values in
        ``body`` (default their hover values, :meth:`set_air_state`), then ``mj_forward``."""
        self._check_open()
        time = require_finite("time", time)
        body = dict(body or {})
        allowed = bodystate.ALL_STATES + self.aero_states
        unknown = sorted(set(body) - set(allowed))
        if unknown:
            raise ParameterError(f"body: unknown state {', '.join(map(repr, unknown))}; "
                                 f"allowed {', '.join(allowed)}")
        air = {name: body.pop(name) for name in self.aero_states if name in body}
        d = self.data if data is None else data
        kin = d.userdata.copy()
        mujoco.mj_resetData(self.model, d)
        d.userdata[:] = kin
        d.time = time
        self.set_body_state(body, d)
        self.settle_wings(time, d)
        self.set_air_state(air, d)
        with REGISTRY.installed():
            mujoco.mj_forward(self.model, d)

    def set_hover_air_state(self, data: mujoco.MjData | None = None,
                            inflow_perturbation: float = 0.0) -> None:
        """Put the air-load states at their hover values (:meth:`hover_air_state`), the
        inflow plus ``inflow_perturbation`` (mm/ms; the part that acts on the wings; only 0
        without an inflow state)."""
        if self.handler.inflow is None and inflow_perturbation:
            raise ParameterError("inflow_perturbation: this model has no inflow state "
                                 "(aero.inflow is 'none'); allowed: 0")
        values = ({} if self.handler.inflow is None else
                  {bodystate.INFLOW: self.handler.inflow.hover_inflow + inflow_perturbation})
        self.set_air_state(values, data)

    def step(self, n: int = 1, data: mujoco.MjData | None = None) -> None:
        """Advance ``n`` timesteps (outer steps of the step grid) with the aerodynamics and
        the wing drive."""
        if type(n) is not int or n < 0:   # the common call, step(), checks nothing more
            n = require_int("n", n, 0)
        self._check_open()
        d = self.data if data is None else data
        with REGISTRY.installed():
            if self.fine_model is None:
                if n:
                    mujoco.mj_step(self.model, d, nstep=n)
                return
            for model, nstep, _ in self.plan(d.time, n):
                mujoco.mj_step(model, d, nstep=nstep)

    def plan(self, time: float, n: int) -> list[tuple[mujoco.MjModel, int, int]]:
        """How ``n`` outer steps from ``time`` (ms) are flown: runs of ``(model, MuJoCo
        steps, outer steps)``, the refined ones on :attr:`fine_model`."""
        grid = self.grid
        if self.fine_model is None:
            return [(self.model, n, n)] if n else []
        return [(self.fine_model, count * grid.substeps, count) if refined
                else (self.model, count, count)
                for refined, count in grid.segments(grid.index(time, self.timestep), n)]

    @contextmanager
    def scratch(self) -> Iterator[mujoco.MjData]:
        """A scratch MjData of this model for the ``with`` block, as a fresh one: kept ones
        are lent again after ``mj_resetData`` (which leaves every field as ``MjData(model)``
        does; a test checks), as allocating one (its arena) costs about 1 ms."""
        with self._spare_lock:
            d = self._spare.pop() if self._spare else None
        if d is None:
            d = mujoco.MjData(self.model)
        else:
            mujoco.mj_resetData(self.model, d)
        try:
            yield d
        finally:
            with self._spare_lock:
                self._spare.append(d)

    def rollout_workers(self, n: int) -> list[mujoco.MjData]:
        """``n`` scratch MjData for threaded ``mujoco.rollout`` calls (kept between calls)."""
        while len(self._workers) < n:
            self._workers.append(mujoco.MjData(self.model))
        return self._workers[:n]

    # -- forces -------------------------------------------------------------------------
    def aero_wrenches(self, data: mujoco.MjData | None = None) -> dict[str, WingWrench]:
        """Per-wing aerodynamic wrench at the current state, without stepping.

        Runs MuJoCo's position and velocity stages (no callbacks) and evaluates the same maths
        the passive callback applies.
        """
        d = self.data if data is None else data
        self.forward_velocities(d)
        return self.handler.wing_wrenches(self.model, d)

    def forward_velocities(self, data: mujoco.MjData | None = None) -> None:
        """MuJoCo's position and velocity stages (no callbacks): what the air loads read."""
        d = self.data if data is None else data
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_comVel(self.model, d)

    def wing_angles(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(stroke, deviation, pitch) of left then right wing, rad."""
        d = self.data if data is None else data
        return np.concatenate([d.qpos[self.handler.indices.wing_qpos[s]] for s in SIDES])

    def wing_reference(self, t: float, data: mujoco.MjData | None = None) -> np.ndarray:
        """The analytic (stroke, deviation, pitch) of left then right wing at t (ms), rad."""
        d = self.data if data is None else data
        return np.concatenate([joint_state(d.userdata, s, t, self.period)[0] for s in SIDES])
