"""DOPRI5 for the quasistatic tier, with Bingham stick and slip located as events.

The quasistatic tier is not stiff (its rates are those of the spring and of
the depth relaxation), so an explicit 5(4) pair with Shampine's quartic dense
output is the cheap choice.  With the Bingham law the right-hand side has a
kink where the tip sticks or slips; each mode is integrated with its own
smooth right-hand side and the switch is an event, found on the dense output
and stepped onto exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..physics.material import is_set_valued
from ..physics.systems import quasistatic_speed
from .kernels import (
    MODE_AUTO,
    MODE_BACKWARD,
    MODE_FORWARD,
    MODE_STICK,
    inertia_time,
    quasistatic_rhs,
    slip_speed_signed,
    stick_margin,
)
from .tableaus import DOPRI_A, DOPRI_E, DOPRI_P
from .toolbox import (
    CARRY_MODE,
    MAX_STEPS,
    NOT_FINITE,
    OK,
    S_EVENTS,
    S_REJECTED,
    S_RHS,
    S_STEPS,
    STEP_TOO_SMALL,
    SWITCHED,
    Result,
    error_norm,
    grid_end,
    grid_start,
)

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def initial_mode(y, p):
    """Mode of the quasistatic tier at state ``y``."""
    if not is_set_valued(p):
        return MODE_AUTO
    if stick_margin(y, p) <= 0.0:
        return MODE_STICK
    return MODE_FORWARD if y[0] < 0.0 else MODE_BACKWARD


@jit
def event_value(y, p, mode):
    """Crosses zero (from below) where the current mode ends."""
    if mode == MODE_STICK:
        return stick_margin(y, p)
    if mode == MODE_AUTO:
        return -1.0
    return -slip_speed_signed(y, p, mode)


@jit
def dense(y0, K, h, theta, out):
    t1 = theta
    t2 = t1 * theta
    t3 = t2 * theta
    t4 = t3 * theta
    for i in range(y0.size):
        acc = 0.0
        for s in range(7):
            acc += K[s, i] * (
                DOPRI_P[s, 0] * t1 + DOPRI_P[s, 1] * t2 + DOPRI_P[s, 2] * t3 + DOPRI_P[s, 3] * t4
            )
        out[i] = y0[i] + h * acc


@jit
def _step(mode, t, y, f0, h, p, K, ynew, u):
    n = y.size
    for i in range(n):
        K[0, i] = f0[i]
    for s in range(1, 7):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += DOPRI_A[s, j] * K[j, i]
            u[i] = y[i] + h * acc
        quasistatic_rhs(mode, u, p, K[s])
    for i in range(n):
        ynew[i] = u[i]  # stage 7 is evaluated at the fifth-order solution (FSAL)


@jit
def dopri_integrate(
    y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, carry,
    tau_switch=0.0,
):  # fmt: skip
    """Advance the augmented quasistatic state from ``t0`` to ``t1``; returns a :data:`Result`.

    ``carry[CARRY_MODE]`` holds the stick/slip mode across calls.  With
    ``tau_switch > 0`` (the arctan law's slow manifold, see ``hybrid``) it
    stops with status ``SWITCHED`` after the first step where the inertia time
    exceeds ``tau_switch``.
    """
    mode = carry[CARRY_MODE]
    n = y.size
    f0 = np.empty(n)
    K = np.empty((7, n))
    ynew = np.empty(n)
    u = np.empty(n)
    tmp = np.empty(n)
    err = np.empty(n)
    m_out = min(y_out.shape[1], n)
    C = np.empty((4, n))
    t = t0
    k_out = grid_start(y, y_out, k_out, g0, srate, t0, m_out)
    if mode == MODE_AUTO and is_set_valued(p):
        mode = initial_mode(y, p)
    quasistatic_rhs(mode, y, p, f0)
    stats[S_RHS] += 1
    if t1 <= t0:
        carry[CARRY_MODE] = mode
        return Result(OK, h, k_out, t)
    h = min(h, hmax, t1 - t0)
    steps = 0
    while t < t1:
        if steps >= max_steps:
            carry[CARRY_MODE] = mode
            return Result(MAX_STEPS, h, k_out, t)
        if h <= 1e-14 * max(abs(t), 1e-30):
            carry[CARRY_MODE] = mode
            return Result(STEP_TOO_SMALL, h, k_out, t)
        last = False
        if t + 1.01 * h >= t1:
            h = t1 - t
            last = True
        _step(mode, t, y, f0, h, p, K, ynew, u)
        stats[S_RHS] += 6
        steps += 1
        stats[S_STEPS] += 1
        for i in range(n):
            acc = 0.0
            for s in range(7):
                acc += DOPRI_E[s] * K[s, i]
            err[i] = h * acc
        e = error_norm(err, y, ynew, rtol, atol, n_ctrl)
        if not math.isfinite(e) or e > 1.0:
            stats[S_REJECTED] += 1
            h *= 0.2 if not math.isfinite(e) else max(0.2, 0.9 * e**-0.2)
            continue
        # event: does the current mode end inside this step?
        g1 = event_value(ynew, p, mode)
        switched = False
        if g1 > 0.0 and mode != MODE_AUTO:
            lo = 0.0
            hi = 1.0
            # bisection on the dense output (robust; ~50 halvings reach round-off)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                dense(y, K, h, mid, tmp)
                gm = event_value(tmp, p, mode)
                if gm > 0.0:
                    hi = mid
                else:
                    lo = mid
                if hi - lo < 1e-15:
                    break
            he = hi * h
            # step exactly onto the event from the start of the step
            _step(mode, t, y, f0, he, p, K, ynew, u)
            stats[S_RHS] += 6
            h_used = he
            last = False
            switched = True
            stats[S_EVENTS] += 1
        else:
            h_used = h
        tn = t1 if last else t + h_used
        k_end = grid_end(k_out, g0, srate, tn, y_out.shape[0])
        if k_end > k_out:
            # the quartic continuous extension, coefficients once per step (Horner)
            for i in range(m_out):
                for j in range(4):
                    acc = 0.0
                    for st in range(7):
                        acc += K[st, i] * DOPRI_P[st, j]
                    C[j, i] = h_used * acc
            th0 = ((g0 + k_out) / srate - t) / h_used
            dth = 1.0 / (srate * h_used)
            if m_out == 2:
                # the quasistatic tier's two states, written out: the per-sample cost of a
                # long stick is this loop
                a0, a1, a2, a3, ya = C[0, 0], C[1, 0], C[2, 0], C[3, 0], y[0]
                b0, b1, b2, b3, yb = C[0, 1], C[1, 1], C[2, 1], C[3, 1], y[1]
                for k in range(k_out, k_end):
                    th = th0 + (k - k_out) * dth
                    y_out[k, 0] = ya + th * (a0 + th * (a1 + th * (a2 + th * a3)))
                    y_out[k, 1] = yb + th * (b0 + th * (b1 + th * (b2 + th * b3)))
            else:
                for k in range(k_out, k_end):
                    th = th0 + (k - k_out) * dth
                    for i in range(m_out):
                        y_out[k, i] = y[i] + th * (C[0, i] + th * (C[1, i] + th * (C[2, i] + th * C[3, i])))
            k_out = k_end
        for i in range(n):
            y[i] = ynew[i]
            if not math.isfinite(y[i]):
                carry[CARRY_MODE] = mode
                return Result(NOT_FINITE, h, k_out, t)
        t = tn
        if switched:
            if mode == MODE_STICK:
                mode = MODE_FORWARD if y[0] < 0.0 else MODE_BACKWARD
            else:
                mode = MODE_STICK
            quasistatic_rhs(mode, y, p, f0)
            stats[S_RHS] += 1
            h = max(h_used, 1e-6 * h)
        else:
            for i in range(n):
                f0[i] = K[6, i]
            fac = 5.0 if e == 0.0 else min(5.0, max(0.2, 0.9 * e**-0.2))
            h = min(h * fac, hmax)
        if tau_switch > 0.0:
            vm = quasistatic_speed(y[0], y[1], p)
            if inertia_time(vm, y[1], p) > tau_switch:
                carry[CARRY_MODE] = mode
                return Result(SWITCHED, h, k_out, t)
    carry[CARRY_MODE] = mode
    return Result(OK, h, k_out, t)
