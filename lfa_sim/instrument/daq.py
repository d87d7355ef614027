"""Acquisition: sample clock, anti-alias filter, ADC.

The engine evaluates the analog signals at ``oversampling`` points per
sample period; a second-order Butterworth low-pass (bilinear transform,
pre-warped, cut-off ``antialias_cutoff`` times the sample rate) runs at that
rate and every ``oversampling``-th output is converted.  The ADC has
``adc_bits`` over ``+-adc_range`` volts; a value beyond the range is
converted to the end code and counted as an over-range, never silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import kernel


@dataclass(frozen=True)
class Acquisition:
    sample_rate: float = 10e3  # Hz
    oversampling: int = 4  # analog evaluations per sample (1)
    antialias_cutoff: float = 0.4  # cut-off / sample rate (1)
    adc_bits: int = 16
    adc_range: float = 10.0  # +- V

    @property
    def lsb(self) -> float:
        """One ADC step (V)."""
        return 2.0 * self.adc_range / 2**self.adc_bits

    def antialias(self) -> np.ndarray:
        """Biquad ``(b0, b1, b2, a1, a2)`` of the filter at the oversampled rate."""
        fs = self.sample_rate * self.oversampling
        fc = self.antialias_cutoff * self.sample_rate
        k = math.tan(math.pi * fc / fs)
        q = 1.0 / math.sqrt(2.0)
        norm = 1.0 / (1.0 + k / q + k * k)
        b0 = k * k * norm
        return np.array([b0, 2.0 * b0, b0, 2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm])


@kernel
def biquad(x, c, state, j):
    """One step of filter ``j`` (direct form II transposed); its state is ``state[2j:2j+2]``."""
    i = 2 * j
    y = c[0] * x + state[i]
    state[i] = c[1] * x - c[3] * y + state[i + 1]
    state[i + 1] = c[2] * x - c[4] * y
    return y


@kernel
def biquad_settle(x, c, state, j):
    """Set filter ``j`` to its steady state for a constant input ``x``."""
    # the DC gain is 1: with y = x, solve the two state equations
    i = 2 * j
    state[i + 1] = c[2] * x - c[4] * x
    state[i] = c[1] * x - c[3] * x + state[i + 1]


@kernel
def adc(v, bits, full_range):
    """``(code_voltage, over_range)``: ``v`` quantised to the ADC's steps (V)."""
    n = 2.0**bits
    lsb = 2.0 * full_range / n
    code = math.floor(v / lsb + 0.5)
    over = False
    if code > n / 2 - 1:
        code = n / 2 - 1
        over = True
    elif code < -n / 2:
        code = -n / 2
        over = True
    return code * lsb, over
