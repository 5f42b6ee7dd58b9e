"""Period runs: one wingbeat flown from phase 0, singly or as one threaded rollout batch.

The building block of shooting, monodromy and the LQR's input matrices. A run starts with
:meth:`~mjhover.physics.simulator.Simulator.reset` (body state given in simulation units, wings on
their settled motion) and flies ``steps_per_wingbeat`` steps. A run that diverges (a MuJoCo
warning, see :mod:`mjhover.physics.guard`, or a non-finite state) ends with an all-NaN state, so no
solver can mistake it for a small residual.

:class:`PeriodMap` is the period map in Sun's non-dimensional coordinates that
:func:`mjhover.numerics.floquet.monodromy_matrix` differentiates.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from mjhover.core.cpus import threads
from mjhover.insect.bodystate import POSITIONS, REDUCED, nondimensional, pitch_series, state_scales
from mjhover.insect.kinematics import WingKinematics
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.guard import DivergenceGuard, warning_counts
from mjhover.physics.simulator import Simulator

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass
class PeriodRun:
    """One period flown from phase 0: end state (simulation units: :meth:`Simulator.state`, the
    air-load states included) and cycle statistics."""

    end: dict[str, float]
    mean_theta: float
    samples: np.ndarray | None = None   # (N+1, len(names)) if recorded
    names: tuple[str, ...] = ()


def coordinates(sim: Simulator) -> tuple[str, ...]:
    """The Floquet coordinates of ``sim``'s period map: the reduced body state, the air-load
    states (:attr:`~mjhover.physics.simulator.Simulator.aero_states`), then the symmetry
    coordinates (positions; heading in 6 DoF)."""
    return REDUCED[sim.body] + sim.aero_states + POSITIONS[sim.body]


def apply_kinematics(sim: Simulator, kinematics: WingKinematics | np.ndarray,
                     d: mujoco.MjData) -> None:
    """Set both wings' kinematics (no switch), or a whole userdata row, on ``d``."""
    if isinstance(kinematics, WingKinematics):
        sim.set_kinematics(kinematics, data=d)
    else:
        d.userdata[:] = kinematics


def run_period(sim: Simulator, start: dict[str, float],
               kinematics: WingKinematics | np.ndarray,
               data: mujoco.MjData | None = None, record: bool = False) -> PeriodRun:
    """Fly one period from ``start`` (body state, simulation units) at phase 0."""
    d = sim.data if data is None else data
    apply_kinematics(sim, kinematics, d)
    sim.reset(start, time=0.0, data=d)
    guard = DivergenceGuard(d, sim.body, from_reset=True)
    n = sim.steps_per_wingbeat
    names = coordinates(sim)
    rows = []
    theta_sum = 0.0
    with REGISTRY.installed():   # once for the period: each step's own install only nests
        for k in range(n + 1):
            if k:
                sim.step(data=d)   # Simulator.step: the one way a period run steps
            state = sim.state(d)
            if k == n and guard.warned() is not None:
                state = dict.fromkeys(state, np.nan)
            weight = 0.5 if k in (0, n) else 1.0
            theta_sum += weight * state["theta"]
            if record:
                rows.append([state[name] for name in names])
    return PeriodRun(end=state, mean_theta=theta_sum / n,
                     samples=np.array(rows) if record else None, names=names)


def rollouts_completed(x0: np.ndarray, ends: np.ndarray, nstep: int,
                       timestep: float) -> np.ndarray:
    """Which rollouts of one ``mujoco.rollout`` call flew all ``nstep`` steps cleanly, from
    their full-physics start states ``x0`` and end states ``ends`` (rows; time first).

    MuJoCo clears each worker's warning counters at the start of every rollout, so the
    counters cannot say which rollout of a batch warned; but a warning's reset of the data
    (or the end of a trajectory) leaves the time short of ``nstep`` steps, or the state not
    finite, and that is what this checks. (A warning that leaves the state finite at the full
    time, such as a bad control that MuJoCo zeroes, is not seen.)"""
    expected = x0[:, 0] + nstep * timestep
    return (np.abs(ends[:, 0] - expected) < 0.5 * timestep) & np.all(np.isfinite(ends), axis=1)


def fly_rollouts(sims: Simulator | list[Simulator], workers: list[mujoco.MjData],
                 x0: np.ndarray, controls: np.ndarray, nstep: int,
                 persistent_pool: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The batch of period runs and of the vector env's wingbeats: threaded
    ``mujoco.rollout`` calls of ``nstep`` timesteps (outer steps of the step grid) from the
    full-physics states ``x0`` (rows), each with its userdata row ``controls[i, 0]`` as the
    rollout's control, with mjhover's callbacks installed (natively dispatched: the caller
    checks ``REGISTRY.dispatches_natively()``).

    ``sims``: the simulator of every rollout, or one per rollout (all of one insect's step
    grid). On a uniform grid this is one rollout call; on a refined grid the rollouts whose
    timesteps have the same runs of plain and refined steps fly each run of
    :meth:`Simulator.plan` as one call, chained.
    Returns the states after each timestep (rollout, timestep, full-physics state) and which
    rollouts completed (:func:`rollouts_completed`, every run of them). ``workers``: one data
    per thread; ``persistent_pool``: keep MuJoCo's thread pool for the next call."""
    one = isinstance(sims, Simulator)
    first = sims if one else sims[0]
    if first.fine_model is None:
        models = first.model if one else [sim.model for sim in sims]
        return _rollout(models, workers, x0, controls, nstep, persistent_pool)
    sims = [sims] * len(x0) if one else list(sims)
    controls = np.broadcast_to(controls, (len(x0), *controls.shape[1:]))
    states = np.empty((len(x0), nstep, x0.shape[1]))
    completed = np.ones(len(x0), dtype=bool)
    # rollouts that fly the same runs go together (one timestep from any phase: two kinds)
    plans = [tuple(first.grid.segments(first.grid.index(t, first.timestep), nstep))
             for t in x0[:, 0]]
    for plan in dict.fromkeys(plans):
        rows = np.array([i for i, other in enumerate(plans) if other == plan])
        x, done = x0[rows], 0
        for model, steps, outer in first.plan(x0[rows[0], 0], nstep):
            fine = model is first.fine_model
            models = [sims[i].fine_model if fine else sims[i].model for i in rows]
            flown, ok = _rollout(models, workers, x, np.ascontiguousarray(controls[rows]),
                                 steps, persistent_pool)
            states[rows, done:done + outer] = flown[:, steps // outer - 1::steps // outer]
            completed[rows] &= ok
            x, done = flown[:, -1], done + outer
    return states, completed


def _rollout(models: mujoco.MjModel | list[mujoco.MjModel], workers: list[mujoco.MjData],
             x0: np.ndarray, controls: np.ndarray, nstep: int,
             persistent_pool: bool) -> tuple[np.ndarray, np.ndarray]:
    """One threaded ``mujoco.rollout`` of ``nstep`` MuJoCo steps: states, completed."""
    with REGISTRY.installed():
        states, _ = rollout.rollout(models, workers, x0, controls, nstep=nstep,
                                    control_spec=mujoco.mjtState.mjSTATE_USERDATA,
                                    persistent_pool=persistent_pool)
    timestep = (models if isinstance(models, mujoco.MjModel) else models[0]).opt.timestep
    return states, rollouts_completed(x0, states[:, -1], nstep, timestep)


def run_periods(sim: Simulator, starts: list[dict[str, float]],
                kinematics: list[WingKinematics | np.ndarray]) -> list[PeriodRun]:
    """:func:`run_period` for many starts at once: one threaded ``mujoco.rollout`` call.

    The kinematic parameters travel as the rollout's per-step "control" (``d.userdata``), so
    each start may fly its own kinematics: a WingKinematics (both wings, no switch) or a whole
    userdata row (see mjhover.insect.kinematics, e.g. a switch at t = 0). Falls back to serial runs
    whenever a step would run Python callbacks (numpy backend, or a user's callback chained),
    which must not run in rollout threads.
    """
    if not REGISTRY.dispatches_natively():
        return [run_period(sim, st, k) for st, k in zip(starts, kinematics, strict=True)]
    with sim.scratch() as scratch:
        return _run_periods_on(sim, scratch, starts, kinematics)


def _run_periods_on(sim: Simulator, scratch: mujoco.MjData, starts: list[dict[str, float]],
                    kinematics: list[WingKinematics | np.ndarray]) -> list[PeriodRun]:
    m = sim.model
    x0 = np.zeros((len(starts), mujoco.mj_stateSize(m, STATE)))
    controls = np.zeros((len(starts), 1, m.nuserdata))
    blown = np.zeros(len(starts), dtype=bool)
    for i, (start, kin) in enumerate(zip(starts, kinematics, strict=True)):
        apply_kinematics(sim, kin, scratch)
        sim.reset(start, time=0.0, data=scratch)
        blown[i] = warning_counts(scratch).sum() > 0   # already unphysical at the start
        mujoco.mj_getState(m, scratch, x0[i], STATE)
        controls[i, 0] = scratch.userdata
    workers = sim.rollout_workers(min(threads(), len(starts)))
    n = sim.steps_per_wingbeat
    states, completed = fly_rollouts(sim, workers, x0, controls, n)
    runs = []
    for i in range(len(starts)):
        if not completed[i]:   # MuJoCo flagged it: fly it alone, where its guard sees why
            runs.append(run_period(sim, starts[i], kinematics[i]))
            continue
        qpos = np.vstack([x0[i, 1:1 + m.nq], states[i, :, 1:1 + m.nq]])
        theta = pitch_series(sim.body, qpos)
        mean_theta = (0.5 * (theta[0] + theta[-1]) + theta[1:-1].sum()) / n
        mujoco.mj_setState(m, scratch, states[i, -1], STATE)
        end = sim.state(scratch)
        if blown[i]:   # (a completed rollout's state is finite)
            end = dict.fromkeys(end, np.nan)
        runs.append(PeriodRun(end=end, mean_theta=mean_theta))
    return runs


class PeriodMap:
    """A period map in non-dimensional coordinates ``names`` (reduced + positions).

    ``__call__(x)`` flies one period from the non-dimensional state x at phase 0 with the
    given kinematics and returns the non-dimensional state at the end; ``batch`` maps rows.
    ``x0`` is the reference state (the orbit's).
    """

    def __init__(self, sim: Simulator, kinematics: WingKinematics | np.ndarray,
                 state: dict[str, float], names: tuple[str, ...] | None = None):
        self.sim = sim
        self.kinematics = kinematics
        self.names = names or coordinates(sim)
        self.scales = state_scales(sim.spec, self.names)
        self.x0 = self.nondim(self.completed(state))

    def completed(self, state: dict[str, float]) -> dict[str, float]:
        """``state`` with the coordinates it leaves out filled in: the body's at 0, the
        air-load states' at their hover values."""
        return {**dict.fromkeys(self.names, 0.0), **self.sim.hover_air_state(), **state}

    def nondim(self, state: dict[str, float]) -> np.ndarray:
        """A body-state dict (simulation units) as a non-dimensional vector over ``names``."""
        return nondimensional(state, self.names, self.scales)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.batch([x])[0]

    def batch(self, xs: np.ndarray) -> np.ndarray:
        """The period map of many states in one threaded rollout."""
        starts = [dict(zip(self.names, np.asarray(x) * self.scales, strict=True)) for x in xs]
        runs = run_periods(self.sim, starts, [self.kinematics] * len(starts))
        return np.array([self.nondim(run.end) for run in runs])
