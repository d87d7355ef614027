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

from ._jit import kernel

C_INTEGRAL = 0  # integrator state (N)
C_OUTPUT = 1  # last output (m)
C_SATURATED = 2  # 1.0 while the output is limited
N_CONTROLLER = 3


@dataclass(frozen=True)
class FeedbackLoop:
    gain: float = 5e-5  # m/N
    integral_time: float = 2e-3  # s
    output_low: float = 0.0  # m (piezo extension)
    output_high: float = 100e-6  # m
    ideal: bool = False


@kernel
def pi_step(state, error, gain, integral_time, dt, low, high):
    """One controller update; returns the command (m)."""
    integ = state[C_INTEGRAL] + error * dt / integral_time
    out = gain * (error + integ)
    sat = 0.0
    if out > high:
        out = high
        sat = 1.0
        if error > 0.0:
            integ = state[C_INTEGRAL]  # do not wind up further
    elif out < low:
        out = low
        sat = 1.0
        if error < 0.0:
            integ = state[C_INTEGRAL]
    state[C_INTEGRAL] = integ
    state[C_OUTPUT] = out
    state[C_SATURATED] = sat
    return out


@kernel
def pi_bumpless(state, error, command, gain):
    """Take over from another source at ``command`` (m) without a jump."""
    state[C_INTEGRAL] = command / gain - error
    state[C_OUTPUT] = command
    state[C_SATURATED] = 0.0
