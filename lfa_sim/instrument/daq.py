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
from typing import ClassVar

import numpy as np

from ..quantity import quantity
from ._jit import kernel, kernel_inline
from .component import Carried

# slots of the packed settings (Acquisition.pack)
DQ_B0 = 0  # the anti-alias biquad: y = b0 x + s0; s0 = b1 x - a1 y + s1; s1 = b2 x - a2 y
DQ_B1 = 1
DQ_B2 = 2
DQ_A1 = 3
DQ_A2 = 4
DQ_BITS = 5  # ADC bits
DQ_RANGE = 6  # ADC range, +- (V)
DQ_OVERSAMPLING = 7  # analog points per sample (1)
DQ_DT = 8  # sample period (s)
N_DQ = 9

# the filters of the analog signals: filter j keeps its state in filt[2j : 2j + 2]
F_LATERAL = 0
F_NORMAL = 1
F_PIEZO = 2
N_FILTER_STATE = 6


@dataclass(frozen=True)
class Acquisition:
    #: the anti-alias filters' states (V), two per channel
    period_map: ClassVar[Carried] = Carried(scales=(1e-3,) * N_FILTER_STATE, state="filt")
    # at most 100 kHz: the device's ring keeps 60 s of blocks for fetch, and a block at 1 MHz
    # is 7 MB (a real LFA samples at 10 kHz)
    sample_rate: float = quantity(10e3, "Hz", 100.0, 1e5, "acquisition rate")
    oversampling: int = quantity(4, "1", 1, 64, "analog evaluations per sample period")
    antialias_cutoff: float = quantity(
        0.4, "1", 0.05, 0.5, "cut-off of the 2nd-order Butterworth anti-alias filter / sample rate"
    )
    adc_bits: int = quantity(16, "1", 8, 24, "ADC resolution (bits)")
    adc_range: float = quantity(10.0, "V", 0.1, 100.0, "ADC input range, +- this")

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

    def pack(self) -> np.ndarray:
        """The filter, the ADC and the clock in the ``DQ_*`` slots."""
        dq = np.empty(N_DQ)
        dq[DQ_B0 : DQ_A2 + 1] = self.antialias()
        dq[DQ_BITS] = self.adc_bits
        dq[DQ_RANGE] = self.adc_range
        dq[DQ_OVERSAMPLING] = self.oversampling
        dq[DQ_DT] = 1.0 / self.sample_rate
        return dq


@kernel_inline
def biquad(x, c, state, j):
    """One step of filter ``j`` (direct form II transposed); its state is ``state[2j:2j+2]``."""
    i = 2 * j
    y = c[DQ_B0] * x + state[i]
    state[i] = c[DQ_B1] * x - c[DQ_A1] * y + state[i + 1]
    state[i + 1] = c[DQ_B2] * x - c[DQ_A2] * y
    return y


@kernel
def biquad_settle(x, c, state, j):
    """Set filter ``j`` to its steady state for a constant input ``x``."""
    # the DC gain is 1: with y = x, solve the two state equations
    i = 2 * j
    state[i + 1] = c[DQ_B2] * x - c[DQ_A2] * x
    state[i] = c[DQ_B1] * x - c[DQ_A1] * x + state[i + 1]


@kernel_inline
def adc(v, bits, full_range):
    """``(code_voltage, over_range)``: ``v`` quantised to the ADC's steps (V)."""
    n = 2.0**bits
    lsb = 2.0 * full_range / n
    code = math.floor(v * (n / (2.0 * full_range)) + 0.5)  # times the constants' quotient
    over = False
    if code > n / 2 - 1:
        code = n / 2 - 1
        over = True
    elif code < -n / 2:
        code = -n / 2
        over = True
    return code * lsb, over
