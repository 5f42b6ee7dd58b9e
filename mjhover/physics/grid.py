"""The step grid: which timesteps of a wingbeat are flown in finer substeps.

The rotational force switches sign with the chordwise velocity at each wing flip
(docs/reference-model.md#4-sign-switches), a pulse of about 0.0035 T at the tip of the
hawkmoth's wing; a timestep of T/200 samples it instead of resolving it. The grid keeps
``steps_per_wingbeat`` outer steps of ``T / N`` and flies each outer step within
``flip_window_wingbeats`` of a flip as ``flip_substeps`` MuJoCo steps of ``T / (N K)``
(docs/checks.md#27-converged-at-200-steps-what-the-switches-cost measured what it buys).

The flips are centred at the stroke reversals (phases 0 and 0.5) plus the spec's
``kinematics.rotation_timing``; the grid is fixed by the spec, so a change of kinematics (a
trim's Newton step, an action) never moves it, and the period map stays smooth. Outer step
``k`` covers ``[k T/N, (k+1) T/N)``; a step that starts at time ``t`` is outer step
``round(t / (T/N)) mod N``. Pure maths: nothing here touches MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mjhover.spec import InsectSpec

FLIP_PHASES = (0.0, 0.5)   # the stroke reversals, fractions of the wingbeat
#: most (start, count) runs a grid keeps worked out (:meth:`StepGrid.segments`)
RUNS_KEPT = 4096


@dataclass(frozen=True)
class StepGrid:
    """``steps`` outer steps per wingbeat; those marked in ``refined`` (a read-only bool
    array of length ``steps``) are flown as ``substeps`` MuJoCo steps each."""

    steps: int
    substeps: int
    refined: np.ndarray
    #: :meth:`segments` already worked out, by (start, count): a run asks for the same few
    #: thousands of times (every step of an environment, every period of a shooting)
    _runs: dict[tuple[int, int], tuple[tuple[bool, int], ...]] = field(
        default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def of(cls, spec: InsectSpec) -> StepGrid:
        """The grid of a spec's ``simulation`` section."""
        sim = spec.simulation
        return cls.around(sim.steps_per_wingbeat, sim.flip_substeps,
                          sim.flip_window_wingbeats,
                          [p + spec.kinematics.rotation_timing for p in FLIP_PHASES])

    @classmethod
    def around(cls, steps: int, substeps: int, half_width: float,
               phases: list[float]) -> StepGrid:
        """Refine every outer step whose interval overlaps ``phases`` +- ``half_width``
        (fractions of the wingbeat)."""
        middle = np.arange(steps) + 0.5                         # in outer steps
        refined = np.zeros(steps, dtype=bool)
        if substeps > 1 and half_width > 0:
            for phase in phases:
                distance = np.abs((middle - phase * steps + 0.5 * steps) % steps - 0.5 * steps)
                refined |= distance < half_width * steps + 0.5 - 1e-9
        refined.flags.writeable = False
        return cls(steps=steps, substeps=substeps, refined=refined)

    @property
    def uniform(self) -> bool:
        """No outer step is refined: every step is one MuJoCo step."""
        return self.substeps == 1 or not self.refined.any()

    @property
    def finest_steps(self) -> int:
        """Uniform phases per wingbeat at the grid's finest spacing, ``steps * substeps`` on a
        refined grid (the cycle means' quadrature: a uniform rule stays spectrally accurate
        where the integrand is smooth, and resolves the switch where it is not)."""
        return self.steps if self.uniform else self.steps * self.substeps

    @property
    def models(self) -> int:
        """Models a simulator on this grid attaches: the outer one, and the fine one of a
        refined grid."""
        return 1 if self.uniform else 2

    @property
    def mujoco_steps_per_wingbeat(self) -> int:
        return int(self.steps + (self.substeps - 1) * self.refined.sum())

    def index(self, time: float, timestep: float) -> int:
        """The outer step that starts at ``time`` (ms), for outer steps of ``timestep``."""
        return round(time / timestep) % self.steps

    def segments(self, start: int, count: int) -> tuple[tuple[bool, int], ...]:
        """``count`` outer steps from outer step ``start``, as runs of ``(refined, outer
        steps)`` (consecutive steps of one kind joined)."""
        key = (start, count)
        runs = self._runs.get(key)
        if runs is None:
            runs = self._segments(start, count)
            if len(self._runs) >= RUNS_KEPT:
                self._runs.clear()
            self._runs[key] = runs
        return runs

    def _segments(self, start: int, count: int) -> tuple[tuple[bool, int], ...]:
        if self.uniform:
            return ((False, count),) if count else ()
        marks = self.refined[(start + np.arange(count)) % self.steps]
        edges = np.flatnonzero(np.diff(marks)) + 1
        return tuple((bool(chunk[0]), len(chunk)) for chunk in np.split(marks, edges)
                     if len(chunk))
