"""The experiment of docs/checks.md 2.7: a finer timestep only where the rotational switch acts.

    python docs/substep_experiment.py [--offset L1] [--steps N] [--refine K,W ...]
                                      [--around PHASES] [--hold-drive]

The hawkmoth's exponents at ``N`` uniform steps per wingbeat, and at ``N`` steps of which the
few around each crossing of the rotational-force switch (v_c = 0 at the wing tip, where the
wing passes 90 deg angle of attack) are each flown as ``K`` steps of 1/K the size, within
``W`` outer steps either side of the crossing; against the uniform 3200-step grid. The
crossings are read from that reference orbit, flown once at 3200 steps, or given
(``--around 0,0.5``: the reversals).
With ``--hold-drive`` the refined steps fly a second model whose wing drive keeps the outer
step's feedback bandwidth (the drive's is set per timestep, 1 / (10 dt)).

The prototype that preceded :mod:`mjhover.physics.grid`, kept for its experiment (windows at
the orbit's own crossings, which the library's fixed windows replace): the refined grid runs
here through
:class:`RefinedSimulator`, whose ``step`` changes ``model.opt.timestep`` around each crossing,
and the period runs go serially (the threaded rollouts fly one timestep), which is why the
script switches the registry's native dispatch off while it runs. What it measures is the
accuracy a refined grid buys, not its speed.
"""

from __future__ import annotations

import argparse
import sys
from unittest import mock

import mujoco
import numpy as np

from mjhover.analysis.monodromy import finite_difference_monodromy
from mjhover.analysis.orbit import OrbitResult, find_orbit
from mjhover.analysis.periods import apply_kinematics
from mjhover.analysis.stability import EPS
from mjhover.analysis.trim import body_fixed_trim
from mjhover.insect.bodystate import REDUCED
from mjhover.numerics.floquet import display_order, exponents
from mjhover.physics import native
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec, builtin_spec

REFERENCE_STEPS = 3200
KEY = "body.wing_root_offset_body_lengths"


def tip_crossings(sim: Simulator, orbit: OrbitResult) -> np.ndarray:
    """Phases (fractions of the wingbeat) where the left wing tip strip's chordwise velocity
    v_c changes sign along ``orbit``, flown on ``sim``'s grid."""
    m, d = sim.model, sim.data
    apply_kinematics(sim, orbit.kinematics, d)
    sim.reset(orbit.state, time=0.0)
    aero = sim.handler.aero["left"]
    wing = sim.handler.indices.wing_id["left"]
    velocity = np.zeros(6)
    v_c = np.zeros(sim.steps_per_wingbeat)
    for k in range(sim.steps_per_wingbeat):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, wing, velocity, 0)
        rotation = d.xmat[wing].reshape(3, 3)
        v_root, omega = rotation.T @ velocity[3:], rotation.T @ velocity[:3]
        v_c[k] = v_root[0] - omega[2] * aero.span_y[-1]
        sim.step()
    flips = np.nonzero(np.sign(v_c[1:]) != np.sign(v_c[:-1]))[0]
    return (flips + 0.5) / sim.steps_per_wingbeat


class RefinedSimulator(Simulator):
    """A simulator whose outer steps marked in ``refined`` are flown as ``factor`` substeps."""

    def __init__(self, spec: InsectSpec, refined: np.ndarray, factor: int,
                 hold_drive: bool = False):
        super().__init__(spec, "planar")
        self.refined, self.factor = refined, factor
        self.refined_flown = 0   # refined steps flown: none means the grid was bypassed
        self.fine: Simulator | None = None
        if hold_drive and factor > 1:   # the same insect at 1/K the timestep, drive K times slower
            with mock.patch.object(native, "DRIVE_BANDWIDTH_STEPS",
                                   native.DRIVE_BANDWIDTH_STEPS * factor):
                self.fine = Simulator(spec.with_values({"simulation.steps_per_wingbeat":
                                                        self.steps_per_wingbeat * factor}),
                                      "planar")

    def step(self, n: int = 1, data: mujoco.MjData | None = None) -> None:
        d = self.data if data is None else data
        for _ in range(n):
            k = round(d.time / self.timestep) % self.steps_per_wingbeat
            self.refined_flown += bool(self.refined[k])
            if self.refined[k] and self.fine is not None:
                with REGISTRY.installed():
                    mujoco.mj_step(self.fine.model, d, nstep=self.factor)
            elif self.refined[k]:
                self.model.opt.timestep = self.timestep / self.factor
                try:
                    super().step(self.factor, data)
                finally:
                    self.model.opt.timestep = self.timestep
            else:
                super().step(1, data)


def refined_steps(crossings: np.ndarray, steps: int, width: float) -> np.ndarray:
    """The outer steps within ``width`` steps of a crossing phase."""
    marked = np.zeros(steps, dtype=bool)
    for phase in crossings:
        for k in range(int(np.floor(phase * steps - width)), int(np.ceil(phase * steps + width))):
            marked[k % steps] = True
    return marked


def longitudinal_exponents(sim: Simulator) -> np.ndarray:
    """rho_1,2 (the first of the pair), rho_3, rho_4 of ``sim``'s hover orbit."""
    orbit = find_orbit(sim, body_fixed_trim(sim))
    n = len(REDUCED["planar"])
    values = display_order(exponents(finite_difference_monodromy(orbit, EPS)[:n, :n]).exponents)
    return values[[0, 2, 3]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--offset", type=float, default=0.0, help=f"{KEY} (default 0)")
    parser.add_argument("--steps", type=int, default=200, help="outer steps per wingbeat")
    parser.add_argument("--refine", nargs="*", default=["8,1", "4,1", "4,0.5"],
                        help="substeps K and half-width W (outer steps) of each refinement")
    parser.add_argument("--around", default="",
                        help="phases to refine around, comma-separated (default: the crossings)")
    parser.add_argument("--hold-drive", action="store_true",
                        help="the refined steps' drive at the outer step's bandwidth")
    args = parser.parse_args(argv)
    spec = builtin_spec("hawkmoth").with_values({KEY: args.offset})
    reference_sim = Simulator(spec.with_values(
        {"simulation.steps_per_wingbeat": REFERENCE_STEPS}), "planar")
    reference = longitudinal_exponents(reference_sim)
    crossings = tip_crossings(reference_sim, find_orbit(reference_sim,
                                                        body_fixed_trim(reference_sim)))
    reference_sim.close()
    if args.around:
        crossings = np.array([float(p) for p in args.around.split(",")])
    coarse = spec.with_values({"simulation.steps_per_wingbeat": args.steps})
    print(f"hawkmoth, {KEY} = {args.offset:g}; refined around phases "
          + ", ".join(f"{p:.4f}" for p in crossings))
    print("grid                      steps  Re rho_1,2   Im rho_1,2   rho_3        rho_4"
          "        worst error")
    rows = [(f"uniform {REFERENCE_STEPS}", REFERENCE_STEPS, reference)]
    with mock.patch.object(REGISTRY, "dispatches_natively", return_value=False):
        sim = RefinedSimulator(coarse, np.zeros(args.steps, dtype=bool), 1)
        rows.append((f"uniform {args.steps}", args.steps, longitudinal_exponents(sim)))
        sim.close()
        for item in args.refine:
            factor, width = int(item.split(",")[0]), float(item.split(",")[1])
            marked = refined_steps(crossings, args.steps, width)
            sim = RefinedSimulator(coarse, marked, factor, args.hold_drive)
            rows.append((f"{args.steps}, x{factor} within {width:g}", args.steps
                         + int(marked.sum()) * (factor - 1), longitudinal_exponents(sim)))
            if marked.any() and not sim.refined_flown:
                raise RuntimeError("no refined step was flown: the period runs no longer "
                                   "step through Simulator.step")
            sim.close()
            if sim.fine is not None:
                sim.fine.close()
    for name, steps, values in rows:
        parts = np.array([values[0].real, values[0].imag, values[1].real, values[2].real])
        ref = np.array([reference[0].real, reference[0].imag, reference[1].real,
                        reference[2].real])
        print(f"{name:<25} {steps:5d}  " + "  ".join(f"{x:+.8f}" for x in parts)
              + f"  {np.max(np.abs(parts - ref)):.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
