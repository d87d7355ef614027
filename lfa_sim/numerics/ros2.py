"""ROS2: a two-stage L-stable Rosenbrock method of order 2, allocation-free, for tick loops.

The instrument advances the contact one sample period at a time while the
feedback loop moves the piezo, so the integrator is called ten thousand times
per simulated second.  There the cost per call matters more than the order:
ROS2 takes one step per period in the smooth phases (one Jacobian, one 3 x 3
LU, two right-hand sides), adapts within the period where the motion is fast
(the slip), and works in arrays the caller owns.

Stages (Verwer et al. 1999), with ``W = I - gamma h J``:

    W k1 = f(t, y) + gamma h f_t
    W k2 = f(t + h, y + h k1) - 2 k1 - gamma h f_t
    y+   = y + 3/2 h k1 + 1/2 h k2,     error  h/2 (k1 + k2)

``f_t`` is the explicit time derivative (the piezo's motion in the sprung
tier).  Output inside a step is cubic Hermite from the end-point slopes
(the slope at the end is the next step's first stage: free).  The
quadratures (components ``>= n_ctrl``) ride along through the block
structure of ``W``, as in RODAS4.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..physics import rate_state as rs
from ..physics.systems import sprung_forces
from .kernels import RS_SPRUNG, SPRUNG, jac, rhs, sprung_ft
from .tableaus import ROS2_GAMMA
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
    lu_factor,
    lu_solve,
    step_guard,
)

jit = njit(cache=True, nogil=True, error_model="numpy")
# the tick loop calls the integrator once per sample period: inlined into it, the
# call costs nothing (a call with some twenty arrays costs about 0.2 us)
jit_inline = njit(nogil=True, error_model="numpy", inline="always")

#: a W-method keeps its order with an older Jacobian: reuse it for this many steps
#: of unchanged size (the slow phases), refresh it after a rejection or a new step size
JAC_REUSE = 8

# slots of ``jstate``: steps since the Jacobian was evaluated, the h of the factorised W
J_AGE, J_H = 0, 1


def workspace(n: int, n_ctrl: int) -> tuple:
    """The arrays :func:`ros2_integrate` works in, for an augmented size ``n``.

    ``(f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate)``: separate arrays, not
    rows of one, so that the inlined integrator creates no array views (each
    costs a reference count in the tick loop).
    """
    vecs = tuple(np.zeros(n) for _ in range(7))
    return vecs + (
        np.zeros((n, n)),
        np.zeros((n_ctrl, n_ctrl)),
        np.zeros(n_ctrl, np.int64),
        np.array([1e9, -1.0]),
    )


@jit
def _time_derivative(tier, t, y, p, f, out):
    """``df/dt`` at fixed state: nonzero only in the sprung tier, where the piezo moves."""
    for i in range(y.size):
        out[i] = 0.0
    if tier == RS_SPRUNG:
        out[0], out[1], out[2], out[3], out[4] = rs.quasistatic_time_derivative(t, y[0], y[1], y[2], p)
        return
    if tier != SPRUNG:
        return
    fn, _ = sprung_forces(t, y[0], y[2], p)
    out[1], out[2], out[3], out[4] = sprung_ft(t, y[2], f[2], fn, p)


@jit_inline
def ros2_integrate(
    tier, y, t0, t1, t_out, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats,
    f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
):  # fmt: skip
    """Advance ``y`` (augmented, in place) from ``t0`` to ``t1``; as ``rodas_integrate``.

    Returns a :data:`~lfa_sim.numerics.toolbox.Result`.
    """
    n = y.size
    nc = n_ctrl
    m_out = min(y_out.shape[1], n)
    t = t0
    while k_out < t_out.size and t_out[k_out] <= t0:
        if t_out[k_out] == t0:
            for i in range(m_out):
                y_out[k_out, i] = y[i]
        k_out += 1
    if t1 <= t0:
        return Result(OK, h, k_out, t)
    rhs(tier, 2, t, y, p, f0)
    stats[S_RHS] += 1
    h = min(h, hmax, t1 - t0)
    steps = 0
    g = ROS2_GAMMA
    while t < t1:
        status, h, last = step_guard(t, t1, h, steps, max_steps)
        if status != OK:
            return Result(status, h, k_out, t)
        _time_derivative(tier, t, y, p, f0, ft)
        gh = g * h
        if jstate[J_AGE] >= JAC_REUSE or jstate[J_H] != h:
            if jstate[J_AGE] >= JAC_REUSE or jstate[J_H] < 0.0:
                jac(tier, 2, t, y, p, J)
                stats[S_JAC] += 1
                jstate[J_AGE] = 0.0
            for i in range(nc):
                for j in range(nc):
                    M[i, j] = -gh * J[i, j]
                M[i, i] += 1.0
            if not lu_factor(M, piv):
                return Result(SINGULAR, h, k_out, t)
            jstate[J_H] = h
        jstate[J_AGE] += 1.0
        # stage 1
        for i in range(n):
            k1[i] = f0[i] + gh * ft[i]
        lu_solve(M, piv, k1)  # touches only the first nc entries (M is nc x nc)
        for i in range(nc, n):
            acc = k1[i]
            for j in range(nc):
                acc += gh * J[i, j] * k1[j]
            k1[i] = acc
        # stage 2
        for i in range(n):
            u[i] = y[i] + h * k1[i]
        rhs(tier, 2, t + h, u, p, k2)
        stats[S_RHS] += 1
        for i in range(n):
            k2[i] = k2[i] - 2.0 * k1[i] - gh * ft[i]
        lu_solve(M, piv, k2)
        for i in range(nc, n):
            acc = k2[i]
            for j in range(nc):
                acc += gh * J[i, j] * k2[j]
            k2[i] = acc
        finite = True
        for i in range(n):
            ynew[i] = y[i] + h * (1.5 * k1[i] + 0.5 * k2[i])
            u[i] = 0.5 * h * (k1[i] + k2[i])  # the error estimate
            if not math.isfinite(ynew[i]):
                finite = False
        steps += 1
        stats[S_STEPS] += 1
        err = error_norm(u, y, ynew, rtol, atol, nc) if finite else math.inf
        if not math.isfinite(err) or err > 1.0:
            stats[S_REJECTED] += 1
            h *= 0.2 if not math.isfinite(err) else max(0.2, 0.9 / math.sqrt(err))
            jstate[J_AGE] = 1e9  # a fresh Jacobian for the retry
            continue
        tn = t1 if last else t + h
        rhs(tier, 2, tn, ynew, p, f1)
        stats[S_RHS] += 1
        if k_out < t_out.size and t_out[k_out] <= tn:
            inv_h = 1.0 / h
            while k_out < t_out.size and t_out[k_out] <= tn:
                th = (t_out[k_out] - t) * inv_h
                t2 = th * th
                t3 = t2 * th
                h00 = 2.0 * t3 - 3.0 * t2 + 1.0
                h10 = t3 - 2.0 * t2 + th
                h01 = -2.0 * t3 + 3.0 * t2
                h11 = t3 - t2
                for i in range(m_out):
                    y_out[k_out, i] = h00 * y[i] + h10 * h * f0[i] + h01 * ynew[i] + h11 * h * f1[i]
                k_out += 1
        for i in range(n):
            y[i] = ynew[i]
            f0[i] = f1[i]
            if not math.isfinite(y[i]):
                return Result(NOT_FINITE, h, k_out, t)
        t = tn
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 / math.sqrt(err)))
        if 1.0 <= fac <= 1.2:
            fac = 1.0  # keep h, and with it the factorised W
        h = min(h * fac, hmax)
    return Result(OK, h, k_out, t)
