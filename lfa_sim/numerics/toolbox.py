"""The toolbox every integrator shares: status codes, counters, LU, the output grid, error norm.

Every integrator of :mod:`lfa_sim.numerics` is a stepper in the scipy sense:
it advances a segment ``[t0, t1]`` with fixed parameters, writes its dense
output onto the grid ``t_k = (g0 + k) / srate`` and returns a :data:`Result`.
"""

from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

jit = njit(cache=True, nogil=True, error_model="numpy")
#: inlined into its compiled callers (numba's IR inlining): the steppers' common pieces
jit_inline = njit(nogil=True, error_model="numpy", inline="always")

OK = 0
MAX_STEPS = 1
STEP_TOO_SMALL = 2
NOT_FINITE = 3
SINGULAR = 4
SWITCHED = 5  # the hybrid driver's phase switch: not a failure
STATUS_TEXT = {
    OK: "ok",
    MAX_STEPS: "the step limit was reached",
    STEP_TOO_SMALL: "the step size fell below the round-off limit",
    NOT_FINITE: "the solution became non-finite",
    SINGULAR: "the iteration matrix became singular",
    SWITCHED: "switched phase",
}

# slots of ``carry``, the integer state an integrator keeps across calls (the caller owns it)
CARRY_MODE = 0  # the quasistatic tier's stick/slip mode (kernels.MODE_*)
CARRY_PHASE = 1  # the hybrid's phase (hybrid.INERTIAL or MANIFOLD)
N_CARRY = 2

# stats slots
S_STEPS = 0
S_REJECTED = 1
S_RHS = 2
S_JAC = 3  # Jacobians evaluated (the implicit methods)
S_EVENTS = 3  # events located (DOPRI5 with the Bingham law: the same slot)
N_STATS = 4


#: the smallest step relative to the time (below it the step is lost in round-off)
H_FLOOR = 1e-14


@jit_inline
def step_guard(t, t1, h, steps, max_steps):
    """Every stepper's prologue to a step from ``t`` towards ``t1``: ``(status, h, last)``,
    the status MAX_STEPS or STEP_TOO_SMALL when the step cannot be taken, else OK with the step
    stretched to end on ``t1`` when it would come within 1% of it (``last``)."""
    if steps >= max_steps:
        return MAX_STEPS, h, False
    if h <= H_FLOOR * max(abs(t), 1e-30):
        return STEP_TOO_SMALL, h, False
    if t + 1.01 * h >= t1:
        return OK, t1 - t, True
    return OK, h, False


@jit
def lu_factor(a, piv):
    """In-place LU with partial pivoting, real or complex; False if singular.

    The pivot is the entry of largest ``|re| + |im|`` (as BLAS izamax; for a real matrix
    that is ``|a|``), which spares a square root per comparison in the complex case.
    """
    n = a.shape[0]
    for k in range(n):
        m = k
        big = abs(a[k, k].real) + abs(a[k, k].imag)
        for i in range(k + 1, n):
            v = abs(a[i, k].real) + abs(a[i, k].imag)
            if v > big:
                big = v
                m = i
        piv[k] = m
        if big == 0.0 or not math.isfinite(big):
            return False
        if m != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[m, j]
                a[m, j] = tmp
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@jit
def lu_solve(a, piv, b):
    """Solve in place for the first ``n = a.shape[0]`` entries of ``b`` (the rest untouched)."""
    n = a.shape[0]
    # rows were swapped whole during factorisation: permute b first, then substitute
    for k in range(n):
        m = piv[k]
        if m != k:
            tmp = b[k]
            b[k] = b[m]
            b[m] = tmp
    for k in range(n):
        for i in range(k + 1, n):
            b[i] -= a[i, k] * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= a[i, j] * b[j]
        b[i] = s / a[i, i]


@jit
def grid_start(y, y_out, k_out, g0, srate, t0, m_out):
    """Skip the grid times ``(g0 + k) / srate`` up to ``t0``, writing ``y`` at one equal to it.

    Returns the next ``k_out``.  The grid is computed as ``(g0 + k) / srate`` everywhere, so a
    time equal to a segment's end is exactly it (``g0`` a whole number as a float).
    """
    while k_out < y_out.shape[0] and (g0 + k_out) / srate <= t0:
        if (g0 + k_out) / srate == t0:
            for i in range(m_out):
                y_out[k_out, i] = y[i]
        k_out += 1
    return k_out


@jit
def grid_end(k_out, g0, srate, tn, n_rows):
    """One past the last grid index ``k >= k_out`` with ``(g0 + k) / srate <= tn`` (the samples of
    a step ending at ``tn``): a guess from ``tn * srate``, settled on the exact grid times."""
    if k_out >= n_rows or (g0 + k_out) / srate > tn:
        return k_out
    k_end = min(n_rows, int(math.floor(tn * srate - g0)) + 2)
    while k_end > k_out and (g0 + k_end - 1) / srate > tn:
        k_end -= 1
    return k_end


@jit
def error_norm(err, y0, y1, rtol, atol, n_ctrl):
    s = 0.0
    for i in range(n_ctrl):
        sc = atol[i] + rtol * max(abs(y0[i]), abs(y1[i]))
        e = err[i] / sc
        s += e * e
    return math.sqrt(s / n_ctrl)


#: what every integrator returns: its status, the next step size (s), the next output
#: index, and the time it reached (s; ``t1`` unless it stopped early)
Result = namedtuple("Result", "status h k_out t")
