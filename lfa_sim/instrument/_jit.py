"""The hook through which instrument kernels are compiled (as ``physics._jit``).

Each component is a frozen dataclass of settings (SI units) and a few scalar
kernels: a state and a pure update, compiled so that the engine's tick loop
runs without Python in it.
"""

from __future__ import annotations

from numba import njit


def kernel(fn):
    """Compile a scalar instrument kernel (numba, nopython, cached)."""
    return njit(cache=True, nogil=True, error_model="numpy")(fn)
