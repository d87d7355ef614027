"""Optical focus-error heads: an S-shaped curve, its sensitivity, and its noise.

The focus-error signal of a deflection ``d`` (m) is modelled as

    V(d) = S d exp(-d^2 / (2 w^2))

linear near zero with sensitivity ``S`` (V/m), peaks of ``+-S w e^-1/2`` at
``d = +-w``, and falling past them: beyond a peak a voltage no longer says
which side of it the mirror is (the ambiguity a real head has).  The
instrument inverts the curve on its monotonic branch with its *nominal*
``S`` and ``w``; a signal near a peak is flagged, and so is a mirror past
it (which a real head's sum signal, the light it gets back, tells).

Noise, in metres of deflection at the head's output, from a seeded generator
so that a run is reproducible: white (default 10 nm rms per sample at 10
kHz, the paper's resolution over the acquisition bandwidth; it scales as
the square root of the sample rate at constant density), 1/f (Voss-McCartney:
one held random value per octave, summed; the rms is given per decade), and
drift (a random walk, m per square root of a second).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..quantity import quantity
from ._jit import kernel

#: a signal above this fraction of the peak voltage is flagged as near the peak
NEAR_PEAK = 0.98

# a head's constants, packed (pack_heads): sensitivity, peak, offset
HEAD_S = 0
HEAD_PEAK = 1
HEAD_OFFSET = 2
N_HEAD = 3
# where each head's constants start: the true ones make the signal, the nominal ones read it
HV_TRUE_LATERAL = 0
HV_TRUE_NORMAL = 3
HV_NOMINAL_LATERAL = 6
HV_NOMINAL_NORMAL = 9
N_HV = 12


@dataclass(frozen=True)
class FocusErrorHead:
    sensitivity: float = quantity(5e4, "V/m", 1e2, 1e8, "slope of the S-curve at zero (0.05 V/um)")
    peak: float = quantity(120e-6, "m", 1e-7, 1e-3, "deflection at the S-curve's peaks")
    offset: float = quantity(0.0, "m", -1e-3, 1e-3, "deflection the head reads as zero")
    white_noise: float = quantity(10e-9, "m", 0.0, 1e-6, "white noise, rms per sample at 10 kHz")
    pink_noise: float = quantity(2e-9, "m", 0.0, 1e-6, "1/f noise, rms per decade")
    drift: float = quantity(2e-9, "m/s^0.5", 0.0, 1e-6, "random-walk drift, per square root of a second")

    @property
    def peak_voltage(self) -> float:
        """``S w e^-1/2`` (V)."""
        return self.sensitivity * self.peak * math.exp(-0.5)


def pack_heads(
    true_lateral: FocusErrorHead, true_normal: FocusErrorHead, lateral: FocusErrorHead, normal: FocusErrorHead
) -> np.ndarray:
    """The four heads' constants (true and nominal, lateral and normal) in the ``HV_*`` blocks."""
    hv = np.empty(N_HV)
    for start, h in (
        (HV_TRUE_LATERAL, true_lateral),
        (HV_TRUE_NORMAL, true_normal),
        (HV_NOMINAL_LATERAL, lateral),
        (HV_NOMINAL_NORMAL, normal),
    ):
        hv[start + HEAD_S] = h.sensitivity
        hv[start + HEAD_PEAK] = h.peak
        hv[start + HEAD_OFFSET] = h.offset
    return hv


@kernel
def scurve(d, sensitivity, peak):
    """Focus-error voltage (V) of deflection ``d`` (m)."""
    r = d / peak
    return sensitivity * d * math.exp(-0.5 * r * r)


@kernel
def scurve_and_slope(d, sensitivity, peak):
    """``(V(d), dV/dd)`` (V, V/m)."""
    r = d / peak
    e = math.exp(-0.5 * r * r)
    return sensitivity * d * e, sensitivity * e * (1.0 - r * r)


@kernel
def inverse_scurve(v, sensitivity, peak, guess=0.0):
    """Deflection (m) on the monotonic branch ``|d| < peak`` giving voltage ``v``.

    Voltages at or past the peak voltage return ``+-peak`` (the caller flags
    them).  ``guess``: a nearby deflection (the last sample's) to start from.
    """
    vpk = sensitivity * peak * math.exp(-0.5)
    if v >= vpk:
        return peak
    if v <= -vpk:
        return -peak
    # Newton from the linear estimate, safeguarded by bisection on (-peak, peak)
    lo = -peak
    hi = peak
    d = guess if lo < guess < hi and guess != 0.0 else v / sensitivity
    if not (lo < d < hi):
        d = 0.5 * (lo + hi)
    for _ in range(100):
        r = d / peak
        e = math.exp(-0.5 * r * r)
        f = sensitivity * d * e - v
        if f > 0.0:
            hi = d
        else:
            lo = d
        df = sensitivity * e * (1.0 - r * r)
        step = f / df if df > 0.0 else 0.0
        if df > 0.0 and abs(step) <= 1e-6 * peak:
            # Newton converges quadratically here: after this step the error is
            # below (step / peak)^2 peak <= 1e-12 peak, a thousandth of a pm
            return d - step
        dn = d - step
        if df <= 0.0 or not (lo < dn < hi):
            dn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * peak:
            return dn
        d = dn
    return d


# slots of the 1/f generator's state
PINK_COUNT = 0
PINK_SUM = 1


@kernel
def _noise_block(out, draws, white, rows, state, sigma, drift_step, drift_level):
    """One pass over a block: ``out[i] = white d0[i] + pink + drift`` from the standard normals
    ``draws`` (float32, one row each for the white noise, the 1/f rows' redraws if ``sigma`` >
    0, the drift's steps if ``drift_step`` > 0, in that order).  Returns the drift's level.

    1/f: Voss-McCartney, row ``r`` is redrawn every ``2^(r+1)`` samples (the trailing zeros of
    the sample count), and the sum of the rows is ~1/f; ``state[PINK_COUNT]``: the samples so
    far, ``state[PINK_SUM]``: the running sum.  Drift: a random walk of ``drift_step`` (m)
    per sample from ``drift_level``.
    """
    n_rows = rows.size
    pink = sigma > 0.0
    drift = drift_step > 0.0
    kp = 1
    kd = 2 if pink else 1
    count = int(state[PINK_COUNT])
    total = state[PINK_SUM]
    walk = 0.0
    for i in range(out.size):
        v = white * np.float64(draws[0, i])
        if pink:
            count += 1
            k = count
            r = 0
            while (k & 1) == 0 and r < n_rows - 1:
                k >>= 1
                r += 1
            new = sigma * np.float64(draws[kp, i])
            total += new - rows[r]
            rows[r] = new
            v += total
        if drift:
            walk += drift_step * np.float64(draws[kd, i])
            v += drift_level + walk
        out[i] = v
    state[PINK_COUNT] = count
    state[PINK_SUM] = total
    return drift_level + walk


class HeadNoise:
    """Stateful noise of one head (m), continuous across blocks, from a seeded generator."""

    def __init__(self, head: FocusErrorHead, sample_rate: float, rng: np.random.Generator):
        self.rng = rng
        self.rate = float(sample_rate)
        self.white = head.white_noise * math.sqrt(self.rate / 10e3)
        # one row per octave from the Nyquist frequency down to about 1 mHz;
        # 3.32 octaves make a decade, so each row carries rms / sqrt(3.32)
        n_rows = max(1, int(math.ceil(math.log2(self.rate / 2.0 / 1e-3))))
        self.sigma = head.pink_noise / math.sqrt(math.log2(10.0))
        self.rows = self.sigma * rng.standard_normal(n_rows)  # start stationary
        self.state = np.zeros(2)
        self.state[PINK_SUM] = float(self.rows.sum())
        self.drift_step = head.drift / math.sqrt(self.rate)
        self.drift_level = 0.0

    def block(self, n: int) -> np.ndarray:
        """The next ``n`` samples of noise (m)."""
        # single-precision draws: half the cost, and 1e-7 relative is far below any use; all
        # of a block's in one call, in the order the components take them, and one pass
        kinds = 1 + (self.sigma > 0.0) + (self.drift_step > 0.0)
        draws = self.rng.standard_normal((kinds, n), dtype=np.float32)
        out = np.empty(n)
        self.drift_level = _noise_block(
            out, draws, self.white, self.rows, self.state, self.sigma, self.drift_step, self.drift_level
        )
        return out
