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
from numba import njit

# numpy's ziggurat on a bit generator, the function numba compiles ``Generator.standard_normal()``
# to: the compiled code is handed the generator's bit generator, which numba unboxes without
# a reference count (the generator it unboxes with one, which a loop compiled without them
# never gives back)
from numba.np.random.distributions import random_standard_normal

from ..quantity import quantity
from ._jit import kernel, kernel_inline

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


@kernel_inline
def scurve_and_slope(d, sensitivity, peak):
    """``(V(d), dV/dd)`` (V, V/m)."""
    r = d * (1.0 / peak)
    e = math.exp(-0.5 * r * r)
    return sensitivity * d * e, sensitivity * e * (1.0 - r * r)


@kernel
def inverse_scurve(v, sensitivity, peak, guess=0.0):
    """Deflection (m) on the monotonic branch ``|d| < peak`` giving voltage ``v``.

    Voltages at or past the peak voltage return ``+-peak`` (the caller flags
    them).  ``guess``: a nearby deflection (the last sample's) to start from.
    """
    return inverse_scurve_and_slope(v, sensitivity, peak, guess)[0]


@kernel_inline
def inverse_scurve_and_slope(v, sensitivity, peak, guess=0.0):
    """``(d, dV/dd)``: :func:`inverse_scurve`, and the curve's slope (V/m) at the last
    Newton iterate, within a millionth of the peak of ``d`` (0 at or past a peak).

    With the last sample's deflection, voltage and slope, the tick loop starts this
    sample's inversion a Newton step ahead of the last deflection, ``d + (v - V) / slope``,
    at no cost: the deflection moves by nanometres from sample to sample, so that guess is
    within picometres, and one Newton iteration (one exponential) finishes it to round-off
    where starting from ``d`` takes two.
    """
    vpk = sensitivity * peak * math.exp(-0.5)
    if v >= vpk:
        return peak, 0.0
    if v <= -vpk:
        return -peak, 0.0
    # Newton from the linear estimate, safeguarded by bisection on (-peak, peak)
    lo = -peak
    hi = peak
    d = guess if lo < guess < hi and guess != 0.0 else v / sensitivity
    if not (lo < d < hi):
        d = 0.5 * (lo + hi)
    df = 0.0
    inv_peak = 1.0 / peak
    for _ in range(100):
        r = d * inv_peak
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
            return d - step, df
        dn = d - step
        if df <= 0.0 or not (lo < dn < hi):
            dn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * peak:
            return dn, df
        d = dn
    return d, df


# a head's noise: its settings ``nz[h]`` (m) and its state ``ns[h]``, head ``h`` a row (the
# engine's: 0 lateral, 1 normal), and its 1/f rows ``rows[h]`` (m)
NZ_WHITE = 0  # white noise, rms per sample
NZ_SIGMA = 1  # the rms of each 1/f row
NZ_DRIFT = 2  # the random walk's rms step per sample
N_NZ = 3
NS_COUNT = 0  # samples so far: the 1/f rows' clock
NS_PINK = 1  # the sum of the 1/f rows
NS_WALK = 2  # the drift's level
N_NS = 3


def pack_noise(heads, sample_rate: float, rng: np.random.Generator):
    """``(nz, ns, rows)`` for ``heads`` (one row each) at ``sample_rate`` (Hz): the white
    noise scaled to the rate, one 1/f row per octave from the Nyquist frequency down to about
    1 mHz, each drawn from ``rng`` so that the 1/f noise starts stationary, the drift at 0."""
    rate = float(sample_rate)
    # 3.32 octaves make a decade, so each row carries rms / sqrt(3.32)
    n_rows = max(1, int(math.ceil(math.log2(rate / 2.0 / 1e-3))))
    nz = np.zeros((len(heads), N_NZ))
    ns = np.zeros((len(heads), N_NS))
    rows = np.zeros((len(heads), n_rows))
    for h, head in enumerate(heads):
        nz[h, NZ_WHITE] = head.white_noise * math.sqrt(rate / 10e3)
        nz[h, NZ_SIGMA] = head.pink_noise / math.sqrt(math.log2(10.0))
        nz[h, NZ_DRIFT] = head.drift / math.sqrt(rate)
        rows[h] = nz[h, NZ_SIGMA] * rng.standard_normal(n_rows)
        ns[h, NS_PINK] = rows[h].sum()
    return nz, ns, rows


@njit(nogil=True, error_model="numpy", inline="always")
def noise_sample(bits, nz, ns, rows, h):
    """The next sample of head ``h``'s noise (m), drawn from ``bits``, a seeded generator's
    ``bit_generator`` (each draw is the generator's ``standard_normal()``), in the compiled
    code (the tick loop's, between its other work): the white noise, the 1/f rows' redraw,
    then the drift's step, each a standard normal if its level is above zero.

    1/f: Voss-McCartney, row ``r`` is redrawn every ``2^(r+1)`` samples (the trailing zeros of
    the sample count), and the sum of the rows is ~1/f.  Drift: a random walk.
    """
    v = 0.0
    white = nz[h, NZ_WHITE]
    if white > 0.0:
        v = white * random_standard_normal(bits)
    sigma = nz[h, NZ_SIGMA]
    if sigma > 0.0:
        count = int(ns[h, NS_COUNT]) + 1
        ns[h, NS_COUNT] = count
        n_rows = rows.shape[1]
        r = 0
        while (count & 1) == 0 and r < n_rows - 1:
            count >>= 1
            r += 1
        new = sigma * random_standard_normal(bits)
        total = ns[h, NS_PINK] + new - rows[h, r]
        rows[h, r] = new
        ns[h, NS_PINK] = total
        v += total
    drift = nz[h, NZ_DRIFT]
    if drift > 0.0:
        walk = ns[h, NS_WALK] + drift * random_standard_normal(bits)
        ns[h, NS_WALK] = walk
        v += walk
    return v


def noise_block(rng: np.random.Generator, nz, ns, rows, out):
    """The next ``out.shape[0]`` samples of every head's noise into ``out[:, h]`` (m), in the
    tick loop's order: each sample, head by head; drawn from ``rng``."""
    _noise_loop(rng.bit_generator, nz, ns, rows, out)


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _noise_loop(bits, nz, ns, rows, out):
    """:func:`noise_block`'s loop, compiled without reference counts as the tick loop is
    (with them, each draw counted the generator in and out: fig6's two heads, 130 against
    30 ns per sample)."""
    for i in range(out.shape[0]):
        for h in range(nz.shape[0]):
            out[i, h] = noise_sample(bits, nz, ns, rows, h)


class HeadNoise:
    """Stateful noise of one head (m), continuous across blocks, from a seeded generator: the
    tick loop's own kernel (:func:`noise_sample`), sample by sample."""

    def __init__(self, head: FocusErrorHead, sample_rate: float, rng: np.random.Generator):
        self.rng = rng
        self.nz, self.ns, self.rows = pack_noise([head], sample_rate, rng)

    def block(self, n: int) -> np.ndarray:
        """The next ``n`` samples of noise (m)."""
        out = np.empty((n, 1))
        noise_block(self.rng, self.nz, self.ns, self.rows, out)
        return out[:, 0]
