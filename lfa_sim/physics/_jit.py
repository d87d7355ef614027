"""The one hook through which physics kernels are compiled.

Physics kernels are written once, as scalar functions of floats and a flat
parameter vector, so that the same source serves Python callers, tests and
the compiled integrators in :mod:`lfa_sim.numerics`.  ``kernel`` compiles
them with numba (cached on disk); nothing else of numba is used here.
"""

from __future__ import annotations

from numba import njit


def kernel(fn):
    """Compile a scalar physics kernel (numba, nopython, cached)."""
    return njit(cache=True, nogil=True, error_model="numpy")(fn)


def kernel_inline(fn):
    """As :func:`kernel`, but inlined into its callers (for the tick loop's hot path)."""
    return njit(nogil=True, error_model="numpy", inline="always")(fn)
