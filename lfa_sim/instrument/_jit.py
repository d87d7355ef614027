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


def kernel_inline(fn):
    """As :func:`kernel`, but inlined into its compiled callers (numba's IR inlining): the tick
    loop's kernels.  Called from another compiled function, a plain kernel is a function of its
    own, and the loop's code then depended on whether it had been compiled before the loop in
    the same process: compiled from Python first (a test, the loop's linearisation, a
    calibration), it made the tick loop compiled after it, and cached for every later run,
    about 20-25% slower (fig6, from a cache the instrument tests had filled: 313-326 against
    254-271 ns per tick over nine processes).
    Inlined, the loop's code is the same whatever ran before it.  Still cached for Python."""
    return njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)
