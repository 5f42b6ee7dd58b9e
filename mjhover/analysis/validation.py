"""Nonlinear validation of the linear theories (docs/checks.md#25-nonlinear-validation).

From the periodic orbit the body is perturbed slightly along one mode (the real part of its
eigenvector for a complex pair) and flown, without resetting, until the perturbation has grown
tenfold (or shrunk tenfold) or for ``max_wingbeats``. Sampled once per wingbeat, the deviation
from the orbit is fitted jointly over all components, on one common non-dimensional scale, by
``x_k = Re(a lambda^k)``: ``ln|lambda|`` is the growth rate and ``arg lambda`` the frequency,
both per wingbeat. (Normalising each component separately lets a tiny heave response
dominate and fakes nonlinearity; docs/checks.md#25-nonlinear-validation.)
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy import optimize

from mjhover.analysis.orbit import OrbitResult
from mjhover.core.errors import ParameterError, require_in_range, require_int, require_positive
from mjhover.insect.bodystate import state_scales
from mjhover.physics.guard import DivergenceGuard

PERTURBATION = 1e-4   # largest non-dimensional component of the initial perturbation


@dataclass(frozen=True)
class ModeFit:
    growth_rate: float        # per wingbeat
    frequency: float          # rad per wingbeat (0 for a real mode)
    wingbeats: int
    samples: np.ndarray       # (K+1, n) non-dimensional deviations from the orbit
    fitted: np.ndarray


def fly_perturbed(orbit: OrbitResult, direction: np.ndarray, amplitude: float = PERTURBATION,
                  max_wingbeats: int = 50, stop_ratio: float = 10.0) -> np.ndarray:
    """Deviations from the orbit at every wingbeat, non-dimensional, shape (K+1, n): from the
    orbit perturbed by ``amplitude`` (largest component) along ``direction``, for at most
    ``max_wingbeats``, until the deviation grew or shrank by ``stop_ratio``."""
    amplitude = require_positive("amplitude", amplitude)
    max_wingbeats = require_int("max_wingbeats", max_wingbeats, 1)
    stop_ratio = require_in_range("stop_ratio", stop_ratio, 1, np.inf, lo_open=True)
    sim = orbit.sim
    names = orbit.names
    scales = state_scales(sim.spec, names)
    x_orbit = np.array([orbit.state[n] for n in names]) / scales
    size = np.max(np.abs(np.real(direction)))
    if not (np.isfinite(size) and size > 0):
        raise ParameterError("direction: its real part must be finite and not zero")
    delta = amplitude * np.real(direction) / size
    d = mujoco.MjData(sim.model)
    sim.set_kinematics(orbit.kinematics, data=d)
    sim.reset(dict(zip(names, (x_orbit + delta) * scales, strict=True)), data=d)
    guard = DivergenceGuard(d, sim.body, from_reset=True)
    out = [delta]
    size0 = np.linalg.norm(delta)
    for _ in range(max_wingbeats):
        sim.step(sim.steps_per_wingbeat, data=d)
        state = sim.state(d)   # the air-load states too, where the orbit has them
        guard.check(state)
        x = np.array([state[n] for n in names]) / scales
        out.append(x - x_orbit)
        ratio = np.linalg.norm(out[-1]) / size0
        if ratio >= stop_ratio or ratio <= 1 / stop_ratio:
            break
    return np.array(out)


def fit_mode(samples: np.ndarray, guess: complex) -> ModeFit:
    """Fit ``x_k = Re(a lambda^k)`` (complex guess) or ``a lambda^k`` (real guess)."""
    k = np.arange(len(samples))
    n = samples.shape[1]
    oscillatory = abs(guess.imag) > 1e-9

    def model(p: np.ndarray) -> np.ndarray:
        if oscillatory:
            lam = complex(p[0], p[1])
            a = p[2:2 + n] + 1j * p[2 + n:]
            return np.real(np.exp(np.outer(k, [lam]) ) * a[None, :])
        return np.exp(p[0] * k)[:, None] * p[1:][None, :]

    if oscillatory:
        a0 = samples[0].astype(complex)
        p0 = np.concatenate([[guess.real, guess.imag], a0.real, a0.imag])
    else:
        p0 = np.concatenate([[guess.real], samples[0]])
    scale = np.max(np.abs(samples))
    sol = optimize.least_squares(lambda p: ((model(p) - samples) / scale).ravel(), p0,
                                 xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return ModeFit(growth_rate=float(sol.x[0]), frequency=float(abs(sol.x[1])) if oscillatory
                   else 0.0, wingbeats=len(samples) - 1, samples=samples, fitted=model(sol.x))
