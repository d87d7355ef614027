"""RODAS4: an L-stable Rosenbrock integrator with the analytic Jacobian, compiled.

A stepper in the scipy sense: :func:`rodas_integrate` advances one segment
``[t0, t1]`` with fixed parameters, writing the solution at the requested
output times by cubic Hermite interpolation (order 3, the order of the
embedded error estimate), and returns the state, the next step size and
counters, so that the caller owns the loop (segments, parameter changes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels import jac, rhs
from .tableaus import RODAS_A, RODAS_ALPHA, RODAS_C, RODAS_GAMMA
from .toolbox import (
    NOT_FINITE,
    OK,
    S_JAC,
    S_REJECTED,
    S_RHS,
    S_STEPS,
    SINGULAR,
    Result,
    error_norm,
    grid_end,
    grid_start,
    lu_factor,
    lu_solve,
    step_guard,
)

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def rodas_integrate(
    tier, y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats
):
    """Advance ``y`` (augmented state, modified in place) from ``t0`` to ``t1``.

    The output grid is ``t_k = (g0 + k) / srate`` for ``k < y_out.shape[0]``
    (``g0`` a whole number as a float, so that ``t_k`` is exactly the sample
    time); the ``t_k <= t1`` with ``k >= k_out`` are filled into ``y_out[k]``,
    its first ``y_out.shape[1]`` components (the caller may leave out the
    quadratures).  Only the first ``n_ctrl`` components enter the
    error control (the quadratures follow).  Returns
    a :data:`Result`.
    """
    n = y.size
    f0 = np.empty(n)
    f1 = np.empty(n)
    ynew = np.empty(n)
    u = np.empty(n)
    fu = np.empty(n)
    K = np.empty((6, n))
    J = np.empty((n, n))
    M = np.empty((n_ctrl, n_ctrl))
    piv = np.empty(n_ctrl, dtype=np.int64)
    tmp = np.empty(n)
    m_out = min(y_out.shape[1], n)
    c1 = np.empty(m_out)
    c2 = np.empty(m_out)
    c3 = np.empty(m_out)
    t = t0
    k_out = grid_start(y, y_out, k_out, g0, srate, t0, m_out)
    rhs(tier, 2, t, y, p, f0)
    stats[S_RHS] += 1
    if t1 <= t0:
        return Result(OK, h, k_out, t)
    h = min(h, hmax, t1 - t0)
    steps = 0
    reject_run = 0
    while t < t1:
        status, h, last = step_guard(t, t1, h, steps, max_steps)
        if status != OK:
            return Result(status, h, k_out, t)
        jac(tier, 2, t, y, p, J)
        stats[S_JAC] += 1
        g = 1.0 / (RODAS_GAMMA * h)
        # The quadratures (rows >= n_ctrl) do not feed back: (g I - J) is block
        # lower triangular, so only the n_ctrl x n_ctrl block is factorised.
        for i in range(n_ctrl):
            for j in range(n_ctrl):
                M[i, j] = -J[i, j]
            M[i, i] += g
        if not lu_factor(M, piv):
            return Result(SINGULAR, h, k_out, t)
        finite = True
        for s in range(6):
            if s == 0:
                for i in range(n):
                    fu[i] = f0[i]
            else:
                for i in range(n):
                    acc = y[i]
                    for j in range(s):
                        acc += RODAS_A[s, j] * K[j, i]
                    u[i] = acc
                rhs(tier, 2, t + RODAS_ALPHA[s] * h, u, p, fu)
                stats[S_RHS] += 1
            for i in range(n):
                acc = fu[i]
                for j in range(s):
                    acc += RODAS_C[s, j] * K[j, i] / h
                tmp[i] = acc
            lu_solve(M, piv, tmp[:n_ctrl])
            for i in range(n_ctrl, n):
                acc = tmp[i]
                for j in range(n_ctrl):
                    acc += J[i, j] * tmp[j]
                tmp[i] = acc / g
            for i in range(n):
                K[s, i] = tmp[i]
                if not math.isfinite(tmp[i]):
                    finite = False
        for i in range(n):
            ynew[i] = u[i] + K[5, i]
        steps += 1
        stats[S_STEPS] += 1
        err = error_norm(K[5], y, ynew, rtol, atol, n_ctrl) if finite else math.inf
        if not math.isfinite(err) or err > 1.0:
            stats[S_REJECTED] += 1
            reject_run += 1
            if reject_run > 50:
                return Result(NOT_FINITE, h, k_out, t)
            fac = 0.2 if not math.isfinite(err) else max(0.2, 0.9 * err**-0.25)
            h *= fac
            continue
        reject_run = 0
        rhs(tier, 2, t + h, ynew, p, f1)
        stats[S_RHS] += 1
        tn = t1 if last else t + h
        k_end = grid_end(k_out, g0, srate, tn, y_out.shape[0])
        if k_end > k_out:
            # cubic Hermite in Horner form, coefficients once per step
            for i in range(m_out):
                d = ynew[i] - y[i]
                c1[i] = h * f0[i]
                c2[i] = 3.0 * d - 2.0 * h * f0[i] - h * f1[i]
                c3[i] = -2.0 * d + h * f0[i] + h * f1[i]
            th0 = ((g0 + k_out) / srate - t) / h
            dth = 1.0 / (srate * h)
            for k in range(k_out, k_end):
                th = th0 + (k - k_out) * dth
                for i in range(m_out):
                    y_out[k, i] = y[i] + th * (c1[i] + th * (c2[i] + th * c3[i]))
            k_out = k_end
        for i in range(n):
            y[i] = ynew[i]
            f0[i] = f1[i]
        t = tn
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.25))
        h = min(h * fac, hmax)
    return Result(OK, h, k_out, t)
