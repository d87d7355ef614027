"""The sample stage: drive speed with an acceleration limit, a start delay, a travel limit.

The real LFA drives at 1-40 um/s; wider speeds are allowed with a warning.
After landing the stage waits ``start_delay`` (the t0 of Fig. 3) and then
accelerates at ``acceleration`` to the drive speed; at the end of its
``travel`` it stops and says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..quantity import quantity
from ._jit import kernel_inline

# state slots
S_POSITION = 0  # m
S_SPEED = 1  # m/s
S_COMMAND = 2  # the speed it is told to drive at (m/s); 0 when stopped
N_STAGE = 3

# slots of the packed settings (Stage.pack)
STAGE_ACCELERATION = 0  # m/s^2
STAGE_START_DELAY = 1  # s
STAGE_TRAVEL = 2  # m
N_STAGE_SETTINGS = 3

REAL_SPEED_RANGE = (1e-6, 40e-6)  # m/s


@dataclass(frozen=True)
class Stage:
    acceleration: float = quantity(1e-3, "m/s^2", 1e-6, 10.0, "acceleration of the stage")
    start_delay: float = quantity(1.0, "s", 0.0, 3600.0, "t0 between landing and the start of the drive")
    travel: float = quantity(10e-3, "m", 1e-4, 1.0, "travel of the stage")

    def pack(self) -> np.ndarray:
        """The settings in the ``STAGE_*`` slots."""
        sp = np.empty(N_STAGE_SETTINGS)
        sp[STAGE_ACCELERATION] = self.acceleration
        sp[STAGE_START_DELAY] = self.start_delay
        sp[STAGE_TRAVEL] = self.travel
        return sp

    def warnings(self, drive_speed: float) -> list[str]:
        lo, hi = REAL_SPEED_RANGE
        if not (lo <= drive_speed <= hi):
            return [
                f"drive speed {drive_speed:.3g} m/s is outside the real LFA's 1-40 um/s: "
                "the instrument model is extrapolated"
            ]
        return []


@kernel_inline
def stage_step(state, target, acceleration, dt, travel):
    """Advance over one sample period; returns ``(mean speed over the period, at_limit)``."""
    v = state[S_SPEED]
    dv = acceleration * dt
    if v < target:
        vn = min(v + dv, target)
    else:
        vn = max(v - dv, target)
    mean = 0.5 * (v + vn)
    x = state[S_POSITION] + mean * dt
    if x >= travel:
        state[S_POSITION] = travel
        state[S_SPEED] = 0.0
        return 0.0, True
    state[S_POSITION] = x
    state[S_SPEED] = vn
    return mean, False
