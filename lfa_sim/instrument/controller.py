"""The normal-force feedback loop: a digital PI controller at the sample rate.

It acts on the *measured* normal force (the normal head's signal through
the nominal calibration), so head noise and cross-talk enter the loop as on
the real instrument.  Gains are in the usual form: a proportional gain
``gain`` (m of piezo extension per N of force error) and an integral time
``integral_time`` (s):

    c = gain (e + (1/T_i) sum e dt),   e = setpoint - F_n,measured

The output is limited to ``[output_low, output_high]`` (the piezo's range by
default); while it is limited the integrator does not wind up further in the
limiting direction (conditional integration).  ``ideal`` holds F_n exactly
at the setpoint: that is the paper's reduced system, Eq. (26).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..quantity import quantity
from ._jit import kernel_inline
from .component import Carried

# state slots
C_INTEGRAL = 0  # integrator state (N)
C_OUTPUT = 1  # last output (m)
N_CONTROLLER = 2

# slots of the packed settings (FeedbackLoop.pack)
LOOP_GAIN = 0  # m/N
LOOP_TI = 1  # integral time (s)
LOOP_LOW = 2  # output limits (m)
LOOP_HIGH = 3
LOOP_SETPOINT = 4  # the normal force it holds (N): the one place the setpoint is kept
N_LOOP = 5


@dataclass(frozen=True)
class FeedbackLoop:
    #: the integrator (N) and the last output (m)
    period_map: ClassVar[Carried] = Carried(
        scales=(1e-6, 1e-8), state="ctl", frozen_when_ideal=True, controller=True
    )
    gain: float = quantity(5e-5, "m/N", 1e-9, 1e-2, "P-gain: piezo extension per N of force error")
    integral_time: float = quantity(2e-3, "s", 1e-5, 10.0, "integral time T_i")
    output_low: float = quantity(0.0, "m", 0.0, 1e-3, "lowest piezo extension the loop commands")
    output_high: float = quantity(
        100e-6,
        "m",
        0.0,
        1e-3,
        "highest piezo extension the loop commands (at most the piezo range)",
        low_open=True,
    )
    ideal: bool = quantity(False, "", help="true: F_n held exactly at the setpoint (the paper's Eq. 26)")

    def pack(self, setpoint: float) -> np.ndarray:
        """The loop's settings and its setpoint (N), in the ``LOOP_*`` slots."""
        cp = np.empty(N_LOOP)
        cp[LOOP_GAIN] = self.gain
        cp[LOOP_TI] = self.integral_time
        cp[LOOP_LOW] = self.output_low
        cp[LOOP_HIGH] = self.output_high
        cp[LOOP_SETPOINT] = setpoint
        return cp


@kernel_inline
def pi_step(state, error, cp, dt):
    """One controller update; returns ``(command (m), limited)``."""
    integ = state[C_INTEGRAL] + error * (dt / cp[LOOP_TI])  # the constants' quotient off the error's path
    out = cp[LOOP_GAIN] * (error + integ)
    limited = False
    if out > cp[LOOP_HIGH]:
        out = cp[LOOP_HIGH]
        limited = True
        if error > 0.0:
            integ = state[C_INTEGRAL]  # do not wind up further
    elif out < cp[LOOP_LOW]:
        out = cp[LOOP_LOW]
        limited = True
        if error < 0.0:
            integ = state[C_INTEGRAL]
    state[C_INTEGRAL] = integ
    state[C_OUTPUT] = out
    return out, limited


@kernel_inline
def pi_bumpless(state, error, command, gain):
    """Take over from another source at ``command`` (m) without a jump."""
    state[C_INTEGRAL] = command / gain - error
    state[C_OUTPUT] = command
