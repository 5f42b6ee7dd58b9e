"""The divergence guard: one test of whether a simulation is still admissible.

In the spirit of dm_control's ``check_invalid_state``, a flight has diverged when

* MuJoCo flagged a bad acceleration, position, velocity or control since the guard started
  watching (models are built with MuJoCo's autoreset disabled, so a blown-up state shows as
  NaN instead of being silently reset; a bad control means MuJoCo zeroed the motors, so the
  wings were no longer driven);
* the body state is not finite;
* the pitch or roll angle left ``max_attitude_deg`` (when a limit is given).

Used by the period maps, flight recording, rendering, validation and the environments.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjhover.core.errors import DivergenceError, require_positive
from mjhover.insect.bodystate import BodyJoints, body_state

WATCHED_WARNINGS = {
    mujoco.mjtWarning.mjWARN_BADQACC: "MuJoCo reported a bad acceleration",
    mujoco.mjtWarning.mjWARN_BADQPOS: "MuJoCo reported a bad position",
    mujoco.mjtWarning.mjWARN_BADQVEL: "MuJoCo reported a bad velocity",
    mujoco.mjtWarning.mjWARN_BADCTRL: "MuJoCo reported a bad control (the wing motors were "
                                      "zeroed)",
}
ATTITUDE_ANGLES = ("theta", "phi")


def warning_counts(d: mujoco.MjData) -> np.ndarray:
    """How often MuJoCo raised each watched warning on ``d`` (counters since the last reset)."""
    return np.array([int(d.warning[k].number) for k in WATCHED_WARNINGS])


class DivergenceGuard:
    """Watches one MjData from now on, or since its last reset (see the module docstring).

    ``reason()`` says why the flight is no longer admissible, or None; ``check()`` raises
    :class:`~mjhover.core.errors.DivergenceError` with the time and the body state.
    """

    def __init__(self, d: mujoco.MjData, body: BodyJoints,
                 max_attitude_deg: float | None = None, from_reset: bool = False):
        self.data = d
        self.body = body
        self.max_attitude = (None if max_attitude_deg is None else
                             np.radians(require_positive("max_attitude_deg", max_attitude_deg)))
        # from_reset: count every warning since the last mj_resetData (which zeroes the
        # counters), those of the reset's own forward pass too
        self.start = np.zeros(len(WATCHED_WARNINGS), dtype=int) if from_reset else (
            warning_counts(d))

    def warned(self) -> str | None:
        """The first MuJoCo warning raised since the guard started, or None."""
        new = warning_counts(self.data) > self.start
        for flagged, text in zip(new, WATCHED_WARNINGS.values(), strict=True):
            if flagged:
                return text
        return None

    def reason(self, state: dict[str, float] | None = None) -> str | None:
        d = self.data
        warned = self.warned()
        if warned is not None:
            return warned
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return "state is not finite"
        if self.max_attitude is not None:
            state = body_state(d, self.body) if state is None else state
            for key in ATTITUDE_ANGLES:
                if key in state and abs(state[key]) > self.max_attitude:
                    return f"|{key}| exceeded {np.degrees(self.max_attitude):g} deg"
        return None

    def check(self, state: dict[str, float] | None = None) -> None:
        """Raise :class:`~mjhover.core.errors.DivergenceError` if the flight diverged."""
        state = body_state(self.data, self.body) if state is None else state
        why = self.reason(state)
        if why is not None:
            raise DivergenceError(why, self.data.time, state)
