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
    interpolated_speeds,
    quasistatic_rhs,
    slip_speed_signed,
    stick_margin,
)
from .tableaus import DOPRI_A, DOPRI_E, DOPRI_P
from .toolbox import (
    CARRY_MODE,
    NOT_FINITE,
    OK,
    S_EVENTS,
    S_REJECTED,
    S_RHS,
    S_STEPS,
    SWITCHED,
    Result,
    error_norm,
    grid_end,
    step_guard,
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


#: a step with fewer samples than this leaves its speeds to one bisection over the run of such
#: steps (three exact speeds per step would cost more than the step's samples)
FUSED_SPEEDS = 256
#: steps with fewer samples are written sample by sample, without column views
SHORT_STEP = 16


@jit
def _quartic(y0, C, i, th):
    return y0 + th * (C[0, i] + th * (C[1, i] + th * (C[2, i] + th * C[3, i])))


@jit
def _write_step(y_out, k0, k1, th0, dth, y, C, c_z, c_v, v_off, p, v_tol, v_hint, ext):
    """Write the samples ``k0 .. k1 - 1`` of one step from its quartic (coefficients ``C``):
    x1 to column 0, z to column ``c_z`` and, with ``c_v >= 0``, the speeds ``v - v_off``
    (m/s) to column ``c_v``.  ``ext`` keeps ``(min |v|, max z)``.  Returns the last speed
    (m/s), the next step's warm start (``v_hint`` without speeds).

    The columns are contiguous (``y_out`` is column-major), so a long step's loop
    vectorises: it is what a sample of a long stick costs.  The speeds are exact
    (the law's inverse, :func:`quasistatic_speed`) at the step's first, middle
    and last samples, and on the straight line between its ends when the middle
    one is within ``v_tol`` of it, in the same pass; else the step's speeds are
    bisected (:func:`~lfa_sim.numerics.kernels.interpolated_speeds`).  The
    largest z is at an end of the samples when the quartic is monotone over
    them (its derivative cannot change sign on ``[0, th1]``), else a pass over
    them finds it.
    """
    last = k1 - 1
    th1 = th0 + (last - k0) * dth
    ya, yb = y[0], y[1]
    a0, a1, a2, a3 = C[0, 0], C[1, 0], C[2, 0], C[3, 0]
    b0, b1, b2, b3 = C[0, 1], C[1, 1], C[2, 1], C[3, 1]
    line = False
    v_a = v_b = v_m = v_hint
    mid = (k0 + last) // 2
    if c_v >= 0:
        v_a = quasistatic_speed(_quartic(ya, C, 0, th0), _quartic(yb, C, 1, th0), p, v_hint)
        v_b = quasistatic_speed(_quartic(ya, C, 0, th1), _quartic(yb, C, 1, th1), p, v_a)
        v_m = v_a
        line = True
        if last - k0 >= 2:
            th = th0 + (mid - k0) * dth
            v_m = quasistatic_speed(_quartic(ya, C, 0, th), _quartic(yb, C, 1, th), p, v_a)
            w = (mid - k0) / (last - k0)
            line = abs(v_m - (v_a + w * (v_b - v_a))) <= v_tol
    dv = (v_b - v_a) / max(last - k0, 1)
    zmax = ext[1]
    if k1 - k0 < SHORT_STEP:
        for k in range(k0, k1):
            th = th0 + (k - k0) * dth
            y_out[k, 0] = ya + th * (a0 + th * (a1 + th * (a2 + th * a3)))
            zk = yb + th * (b0 + th * (b1 + th * (b2 + th * b3)))
            y_out[k, c_z] = zk
            zmax = max(zmax, zk)
            if line:
                y_out[k, c_v] = v_a + (k - k0) * dv - v_off
    else:
        X = y_out[k0:k1, 0]
        Z = y_out[k0:k1, c_z]
        if line:
            V = y_out[k0:k1, c_v]
            for j in range(X.size):
                th = th0 + j * dth
                X[j] = ya + th * (a0 + th * (a1 + th * (a2 + th * a3)))
                Z[j] = yb + th * (b0 + th * (b1 + th * (b2 + th * b3)))
                V[j] = v_a + j * dv - v_off
        else:
            for j in range(X.size):
                th = th0 + j * dth
                X[j] = ya + th * (a0 + th * (a1 + th * (a2 + th * a3)))
                Z[j] = yb + th * (b0 + th * (b1 + th * (b2 + th * b3)))
        T = max(abs(th0), abs(th1))
        if 2.0 * abs(b1) * T + 3.0 * abs(b2) * T * T + 4.0 * abs(b3) * T * T * T < abs(b0):
            zmax = max(zmax, Z[0], Z[Z.size - 1])
        else:
            # four independent running maxima (a single one is a chain)
            m0 = m1 = m2 = m3 = zmax
            n4 = Z.size // 4
            for i in range(n4):
                j = 4 * i
                m0 = Z[j] if Z[j] > m0 else m0
                m1 = Z[j + 1] if Z[j + 1] > m1 else m1
                m2 = Z[j + 2] if Z[j + 2] > m2 else m2
                m3 = Z[j + 3] if Z[j + 3] > m3 else m3
            for j in range(4 * n4, Z.size):
                m0 = Z[j] if Z[j] > m0 else m0
            zmax = max(max(m0, m1), max(m2, m3))
    ext[1] = zmax
    if c_v < 0:
        return v_hint
    if line:
        y_out[mid, c_v] = v_m - v_off
        y_out[last, c_v] = v_b - v_off
        vmin = min(abs(v_a), abs(v_b), abs(v_m))
        if not (v_a * v_m > 0.0 and v_m * v_b > 0.0):
            vmin = 0.0  # the line crosses zero
    else:
        vmin = interpolated_speeds(y_out[k0:k1, 0], y_out[k0:k1, c_z], y_out[k0:k1, c_v], v_off, p, v_tol)
    ext[0] = min(ext[0], vmin)
    return v_b


@jit
def dopri_integrate(
    y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, carry,
    tau_switch, c_z, c_v, v_off, v_tol, ext,
):  # fmt: skip
    """Advance the augmented quasistatic state from ``t0`` to ``t1``; returns a :data:`Result`.

    ``carry[CARRY_MODE]`` holds the stick/slip mode across calls.  With
    ``tau_switch > 0`` (the arctan law's slow manifold, see ``hybrid``) it
    stops with status ``SWITCHED`` after the first step where the inertia time
    exceeds ``tau_switch``.

    On the grid, x1 goes to column 0 of ``y_out`` and z to column ``c_z``;
    ``ext[1]`` keeps the largest z written.  With ``c_v >= 0`` the speed
    ``v - v_off`` (m/s) goes to column ``c_v`` (within ``v_tol``): in the same
    pass for a step of :data:`FUSED_SPEEDS` samples or more (see
    :func:`_write_step`), by one bisection over each run of shorter steps;
    ``ext[0]`` keeps the smallest ``|v|``.
    """
    mode = carry[CARRY_MODE]
    n = y.size
    f0 = np.empty(n)
    K = np.empty((7, n))
    ynew = np.empty(n)
    u = np.empty(n)
    tmp = np.empty(n)
    err = np.empty(n)
    C = np.empty((4, 2))
    t = t0
    v_hint = -1.0
    while k_out < y_out.shape[0] and (g0 + k_out) / srate <= t0:
        if (g0 + k_out) / srate == t0:
            y_out[k_out, 0] = y[0]
            y_out[k_out, c_z] = y[1]
            ext[1] = max(ext[1], y[1])
            if c_v >= 0:
                v_hint = quasistatic_speed(y[0], y[1], p, v_hint)
                y_out[k_out, c_v] = v_hint - v_off
                ext[0] = min(ext[0], abs(v_hint))
        k_out += 1
    if mode == MODE_AUTO and is_set_valued(p):
        mode = initial_mode(y, p)
    quasistatic_rhs(mode, y, p, f0)
    stats[S_RHS] += 1
    if t1 <= t0:
        carry[CARRY_MODE] = mode
        return Result(OK, h, k_out, t)
    h = min(h, hmax, t1 - t0)
    steps = 0
    status = OK
    k_pend = -1  # the first sample of short steps whose speeds are still to be solved for
    while t < t1:
        status, h, last = step_guard(t, t1, h, steps, max_steps)
        if status != OK:
            break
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
            for i in range(2):
                for j in range(4):
                    acc = 0.0
                    for st in range(7):
                        acc += K[st, i] * DOPRI_P[st, j]
                    C[j, i] = h_used * acc
            th0 = ((g0 + k_out) / srate - t) / h_used
            dth = 1.0 / (srate * h_used)
            # a short step's speeds wait for one bisection over the run of short steps
            c_now = c_v if k_end - k_out >= FUSED_SPEEDS else -1
            if c_v >= 0 and c_now < 0:
                if k_pend < 0:
                    k_pend = k_out
            elif k_pend >= 0:
                vmin = interpolated_speeds(
                    y_out[k_pend:k_out, 0],
                    y_out[k_pend:k_out, c_z],
                    y_out[k_pend:k_out, c_v],
                    v_off,
                    p,
                    v_tol,
                )
                ext[0] = min(ext[0], vmin)
                k_pend = -1
            v_hint = _write_step(
                y_out, k_out, k_end, th0, dth, y, C, c_z, c_now, v_off, p, v_tol, v_hint, ext
            )
            k_out = k_end
        finite = True
        for i in range(n):
            y[i] = ynew[i]
            finite = finite and math.isfinite(y[i])
        if not finite:
            status = NOT_FINITE
            break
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
                status = SWITCHED
                break
    if k_pend >= 0:
        vmin = interpolated_speeds(
            y_out[k_pend:k_out, 0], y_out[k_pend:k_out, c_z], y_out[k_pend:k_out, c_v], v_off, p, v_tol
        )
        ext[0] = min(ext[0], vmin)
    carry[CARRY_MODE] = mode
    return Result(status, h, k_out, t)
