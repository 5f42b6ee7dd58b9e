"""A stabilising baseline from the stability analysis: discrete LQR on the wingbeat map.

Around the hover limit cycle, sampled once per wingbeat at phase 0, the insect is the discrete
system ``x+ = A x + B_old u_prev + B_new u``: A is the monodromy matrix (positions included,
so the controller also holds the hover point), and the input matrices are central finite
differences of the period map with respect to the action, which the environment applies
phase-continuously by blending from the previous action (``u_prev``) to the new one over the
wingbeat. With the augmented state ``z = [x, u_prev]`` the gain comes from scipy's discrete
Riccati solver. States and inputs are non-dimensional (Sun's units; the env's normalised
actions).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from mjhover.analysis.periods import PeriodMap, run_periods
from mjhover.core.errors import ParameterError
from mjhover.insect.kinematics import pack_userdata
from mjhover.numerics.differences import central_quotient
from mjhover.numerics.floquet import monodromy_matrix
from mjhover.rl.hover_env import HoverEnv
from mjhover.rl.task import action_to_kinematics


class PeriodicLQR:
    """LQR policy for a :class:`~mjhover.rl.hover_env.HoverEnv` stepping one wingbeat at a time.

    ``policy = PeriodicLQR(env)``; then ``action = policy(env)`` before every ``env.step``.
    ``state_weight`` and ``action_weight`` scale the identity LQR weights; ``eps`` is the
    finite-difference step (non-dimensional state, normalised action).
    """

    def __init__(self, env: HoverEnv, state_weight: float = 1.0, action_weight: float = 1.0,
                 eps: float = 1e-4):
        env = getattr(env, "unwrapped", env)
        if env.wingbeats_per_step != 1:
            raise ParameterError(f"env: PeriodicLQR needs wingbeats_per_step == 1, got "
                                 f"{env.wingbeats_per_step}")
        self.sim = env.sim
        hover = env.hover
        self.period_map = PeriodMap(self.sim, hover.kinematics, hover.state)
        pm = self.period_map
        self.A = monodromy_matrix(pm, pm.x0, eps, batch_map=pm.batch)
        n_u = env.action_space.shape[0]
        h = hover.kinematics
        rows = []
        for j in range(n_u):
            for sign in (1.0, -1.0):
                du = np.zeros(n_u)
                du[j] = sign * eps
                moved = action_to_kinematics(h, du, env.action_scale)
                rows.append(pack_userdata(moved, (h, h), 0.0))      # u_prev = du
                rows.append(pack_userdata((h, h), moved, 0.0))      # u = du
        starts = [dict(hover.state)] * len(rows)
        runs = run_periods(self.sim, starts, rows)
        ends = np.array([pm.nondim(r.end) for r in runs])
        ends = ends.reshape(n_u, 2, 2, -1)   # action, sign, (old, new), state
        self.B_old = central_quotient(ends[:, 0, 0], ends[:, 1, 0], eps)
        self.B_new = central_quotient(ends[:, 0, 1], ends[:, 1, 1], eps)
        n_x = self.A.shape[0]
        A_aug = np.block([[self.A, self.B_old], [np.zeros((n_u, n_x + n_u))]])
        B_aug = np.vstack([self.B_new, np.eye(n_u)])
        Q = np.diag(np.concatenate([state_weight * np.ones(n_x), 1e-3 * np.ones(n_u)]))
        R = action_weight * np.eye(n_u)
        P = linalg.solve_discrete_are(A_aug, B_aug, Q, R)
        self.K = np.linalg.solve(R + B_aug.T @ P @ B_aug, B_aug.T @ P @ A_aug)
        self.closed_loop_multipliers = np.linalg.eigvals(A_aug - B_aug @ self.K)

    def reset(self) -> None:
        """Nothing to forget: the previous action is read from the environment."""

    def action_for(self, state: dict[str, float], u_prev: np.ndarray,
                   hover_state: dict[str, float] | None = None) -> np.ndarray:
        """The action for a state (:meth:`Simulator.state`: the body's and any air-load
        states', simulation units, phase 0) that the action ``u_prev``
        led to, as a deviation from ``hover_state`` (default: the hover state the gain was
        computed on; :meth:`__call__` gives the environment's own)."""
        pm = self.period_map
        x0 = pm.x0 if hover_state is None else pm.nondim(pm.completed(hover_state))
        x = pm.nondim(state) - x0
        u = np.clip(-self.K @ np.concatenate([x, u_prev]), -1.0, 1.0)
        return u.astype(np.float32)

    def __call__(self, env: HoverEnv) -> np.ndarray:
        """The action for the environment's current state (call at the start of every
        wingbeat), around the environment's own hover state."""
        env = getattr(env, "unwrapped", env)
        return self.action_for(env.sim.state(), env.last_action, env.hover.state)
