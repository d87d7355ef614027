"""Radau IIA of order 5 (three-stage collocation), compiled, for the inertial tiers.

L-stable and stiffly accurate like RODAS4, but with stage order 3: on the
slip phase of a stick-slip cycle, where the depth falls to a few nm and the
speed rises a hundredfold within milliseconds, it keeps its order where the
Rosenbrock method loses it, and so needs far fewer steps at tight tolerances.

The stage equations are solved by simplified Newton iterations in the
transformed form of Hairer & Wanner: with ``A^{-1} = T L T^{-1}`` the
``3n x 3n`` system splits into one real ``n x n`` system,
``(mu/h I - J)``, and one complex one, ``((alpha + i beta)/h I - J)``, so a
step factors a 3 x 3 real and a 3 x 3 complex matrix instead of a 9 x 9 one.
The iterates are those of the untransformed system (the same linear algebra,
reordered).  The Jacobian is analytic and fresh every step.  The energy
quadratures (components ``>= n_ctrl``) do not feed back, so their stage
increments follow explicitly from the converged stages.

Error estimate and step control follow Hairer & Wanner (RADAU5): the
embedded estimate ``(mu/h I - J)^{-1} (f0 + sum_i E_i Z_i / h)``, refined
once after a rejection, the step factor ``0.9 (2k_max+1)/(2k_max+k)
err^(-1/4)`` and Gustafsson's predictive controller; a step whose stage
iteration contracted slowly does not grow by much (``THETA_GROW``), and one whose iteration
contracted at a rate above ``THETA_SHRINK`` is followed by a smaller one.  Dense output is the
collocation polynomial (uniformly of order 3 + 1 within the step).
"""

from __future__ import annotations

import math

import numpy as np
from numba import literally, njit

from ..physics.parameters import I_VS
from ..physics.systems import quasistatic_speed
from .kernels import FULL, REDUCED, RS_INERTIAL, RS_QUASISTATIC, inertia_time, jac_of, rhs_of
from .tableaus import RADAU_A, RADAU_ALPHA, RADAU_BETA, RADAU_C, RADAU_E, RADAU_MU, RADAU_P, RADAU_T, RADAU_TI
from .toolbox import (
    MAX_STEPS,
    N_STATS,
    NOT_FINITE,
    OK,
    S_JAC,
    S_REJECTED,
    S_RHS,
    S_STEPS,
    SINGULAR,
    STEP_TOO_SMALL,
    SWITCHED,
    Result,
    grid_end,
    grid_start,
    lu_factor,
    lu_solve,
    step_guard,
)

NEWTON_MAXITER = 10
# the next step grows at most to THETA_GROW_MAX * THETA_GROW / theta (and at least stays) when the
# stage iteration of the accepted step contracted at a rate theta > THETA_GROW: without it, most
# rejections on fig6 at rtol 1e-3 (518 of 526) were stage iterations that failed to converge
# after the step had grown (38% of the steps; 23% with it, 24% -> 8% at rtol 1e-4)
THETA_GROW = 0.05
THETA_GROW_MAX = 2.0
# RADAU5 abandons a stage iteration, and the step, as soon as the contraction rate so far says
# the iterations left cannot bring the increment under the Newton tolerance (the prediction
# ``dyth`` >= 1).  On fig6 at rtol 1e-3 most of the rejections left (247 of 304, the rest 51
# divergences and 6 error tests) were such predictions, and most of those iterations converge
# when let run: the rate measured on the first iterates of a slip onset is pessimistic.  The
# step is abandoned when the prediction misses by DYTH_GIVE_UP or more (or the iteration
# diverges): rejected steps 23% -> 11% on fig6 at rtol 1e-3 (fig10 20 um/s: 23% -> 9%), at
# the same work for the same error over rtol 1e-2 to 1e-6 (right-hand sides against error).
DYTH_GIVE_UP = 30.0
# and the next step shrinks to THETA_SHRINK / theta when the accepted step's iteration contracted
# at a rate theta above THETA_SHRINK (the rate grows about as the step).  On fig6 at rtol 1e-3
# most of the rejections left (150 of 166, the rest 16 error tests) were iterations that failed
# on the step after one that had converged at theta 0.3-0.45 in 6-10 iterations, at the same
# step or nearly: approaching a slip the iteration's rate worsens from step to step.  Rejected
# steps 11.8-14.2% -> 7.0-7.4% on fig6 at rtol 1e-3 (over round-off-sized changes of R), 21-23%
# -> 9-10% at 1e-2 (6-7% -> 7-8% at 1e-4), fig10 at 1e-3 9-14% -> 7-10%; a few % more steps,
# 4-9% fewer right-hand sides at 1e-2 and 1e-3, within 2% of the same at 1e-4 to 1e-6, errors
# as before (tests, bench work-precision).
THETA_SHRINK = 0.2
jit = njit(cache=True, nogil=True, error_model="numpy")
jit_inline = njit(nogil=True, error_model="numpy", inline="always")

__all__ = ["radau_integrate", "radau_run", "N_STATS", "MAX_STEPS", "STEP_TOO_SMALL", "SINGULAR"]


@jit
def _norm(v, scale, n):
    s = 0.0
    for i in range(n):
        e = v[i] / scale[i]
        s += e * e
    return math.sqrt(s / n)


@jit
def _dense_output(y_out, k_out, g0, srate, t, tn, h, y, Q, m_out, vs, ext):
    """The collocation polynomial on the grid ``(g0 + k) / srate`` up to ``tn``; next ``k_out``.

    The samples of the step are counted first (``grid_end``); within the step
    ``theta`` then advances by ``1 / (srate h)`` per sample (no division per sample).  On the
    way it keeps ``ext = (min |x2 + vs|, max z)`` over the samples written (columns 1 and 2):
    the slowest speed and the largest depth, without a second pass over the output.
    """
    k_end = grid_end(k_out, g0, srate, tn, y_out.shape[0])
    if k_end == k_out:
        return k_out
    th0 = ((g0 + k_out) / srate - t) / h
    dth = 1.0 / (srate * h)
    vmin = ext[0]
    zmax = ext[1]
    if m_out == 3:  # the reduced tier, written out
        y0, y1, y2 = y[0], y[1], y[2]
        a0, a1, a2 = Q[0, 0], Q[0, 1], Q[0, 2]
        b0, b1, b2 = Q[1, 0], Q[1, 1], Q[1, 2]
        c0, c1, c2 = Q[2, 0], Q[2, 1], Q[2, 2]
        for k in range(k_out, k_end):
            th = th0 + (k - k_out) * dth
            x2 = y1 + th * (a1 + th * (b1 + th * c1))
            z = y2 + th * (a2 + th * (b2 + th * c2))
            y_out[k, 0] = y0 + th * (a0 + th * (b0 + th * c0))
            y_out[k, 1] = x2
            y_out[k, 2] = z
            vmin = min(vmin, abs(x2 + vs))
            zmax = max(zmax, z)
    else:
        for k in range(k_out, k_end):
            th = th0 + (k - k_out) * dth
            for r in range(m_out):
                y_out[k, r] = y[r] + th * (Q[0, r] + th * (Q[1, r] + th * Q[2, r]))
            vmin = min(vmin, abs(y_out[k, 1] + vs))
            zmax = max(zmax, y_out[k, 2])
    ext[0] = vmin
    ext[1] = zmax
    return k_end


@jit_inline
def _step_factor(en, safety, h, h_old, err_old, rejected, newton_failed):
    """The next step's factor after an accepted one: RADAU5's, with Gustafsson's predictive
    controller, no growth right after a rejection, at least 0.2."""
    if en == 0.0:
        factor = 10.0
    else:
        factor = min(10.0, safety * en**-0.25)
        if h_old > 0.0 and err_old > 0.0 and not rejected:
            pred = h / h_old * (err_old / en) ** 0.25
            factor = min(factor, safety * pred * en**-0.25) if pred < 1.0 else factor
    if newton_failed or rejected:
        factor = min(factor, 1.0)  # no growth right after a rejection (as RADAU5)
    return max(factor, 0.2)


@jit_inline
def _on_manifold(y, p, tau_switch):
    """The step ended with the speed on its slow manifold (inertia time below ``tau_switch / 10``
    at the actual speed and at the manifold speed)."""
    v = y[1] + p[I_VS]
    if inertia_time(v, y[2], p) < 0.1 * tau_switch:
        vm = quasistatic_speed(y[0], y[2], p)
        return inertia_time(vm, y[2], p) < 0.1 * tau_switch
    return False


@jit
def radau_integrate(
    tier, y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext,
    tau_switch=0.0,
):  # fmt: skip
    """Advance ``y`` (augmented state, in place) from ``t0`` to ``t1``; as ``rodas_integrate``.

    With ``tau_switch > 0`` (reduced tier, arctan law) it stops early with
    status ``SWITCHED`` after the first step that ends with the speed on its
    slow manifold (inertia time below ``tau_switch / 10``).  ``ext`` (2) keeps
    ``(min |x_dot|, max z)`` over the samples written.  Returns a :data:`Result`.

    Compiled for each ``tier`` apart (``literally``): a run builds its own tier's kernels only.
    """
    literally(tier)
    n = y.size
    nc = n_ctrl
    N = 3 * nc
    m_out = min(y_out.shape[1], n)
    f0 = np.empty(n)
    u = np.empty(n)
    Z = np.zeros((3, n))
    F = np.empty((3, n))
    Q = np.zeros((3, n))  # collocation polynomial of the last accepted step
    J = np.empty((n, n))
    W = np.empty((3, nc))  # the stage increments, transformed: W = T^{-1} Z
    TF = np.empty((3, nc))
    dW = np.empty((3, nc))
    Mc = np.empty((nc, nc), dtype=np.complex128)
    pivc = np.empty(nc, dtype=np.int64)
    bc = np.empty(nc, dtype=np.complex128)
    Me = np.empty((nc, nc))
    pive = np.empty(nc, dtype=np.int64)
    G = np.empty(N)
    err = np.empty(nc)
    ZE = np.empty(nc)
    fe = np.empty(n)
    scale = np.empty(nc)
    ynew = np.empty(n)
    t = t0
    k_start = k_out
    k_out = grid_start(y, y_out, k_out, g0, srate, t0, m_out)
    if k_out > k_start and (g0 + k_out - 1) / srate == t0:  # the start was written
        ext[0] = min(ext[0], abs(y[1] + p[I_VS]))
        ext[1] = max(ext[1], y[2])
    rhs_of(tier, 2, t, y, p, f0)
    stats[S_RHS] += 1
    if t1 <= t0:
        return Result(OK, h, k_out, t)
    h = min(h, hmax, t1 - t0)
    newton_tol = max(10.0 * 2.220446049250313e-16 / rtol, min(0.03, 3.0 * math.sqrt(rtol)))
    have_q = False
    h_prev = h
    h_old = -1.0  # for the predictive controller
    err_old = -1.0
    rejected = False
    newton_failed = False  # then the next accepted step does not grow
    faccon = 1.0  # theta / (1 - theta) of the last Newton iteration, carried across steps
    steps = 0
    while t < t1:
        status, h, last = step_guard(t, t1, h, steps, max_steps)
        if status != OK:
            return Result(status, h, k_out, t)
        jac_of(tier, 2, t, y, p, J)
        stats[S_JAC] += 1
        # the two Newton matrices (physical block only): mu/h I - J and (alpha + i beta)/h I - J
        g = RADAU_MU / h
        gc = complex(RADAU_ALPHA / h, RADAU_BETA / h)
        for r in range(nc):
            for c in range(nc):
                Me[r, c] = -J[r, c]
                Mc[r, c] = -J[r, c]
            Me[r, r] += g
            Mc[r, r] += gc
        if not lu_factor(Me, pive):
            return Result(SINGULAR, h, k_out, t)
        if not lu_factor(Mc, pivc):
            return Result(SINGULAR, h, k_out, t)
        for r in range(nc):
            scale[r] = atol[r] + abs(y[r]) * rtol
        # starting guess: the previous collocation polynomial, extrapolated
        for i in range(3):
            if have_q:
                th = 1.0 + RADAU_C[i] * h / h_prev
                for r in range(n):
                    Z[i, r] = th * (Q[0, r] + th * (Q[1, r] + th * Q[2, r])) - (Q[0, r] + Q[1, r] + Q[2, r])
            else:
                for r in range(n):
                    Z[i, r] = 0.0
        for i in range(3):
            for r in range(nc):
                W[i, r] = RADAU_TI[i, 0] * Z[0, r] + RADAU_TI[i, 1] * Z[1, r] + RADAU_TI[i, 2] * Z[2, r]
        converged = False
        dn_old = -1.0
        thq_old = 1.0
        theta = 0.0
        hfail = 0.5  # the step factor after a failed iteration: halve unless the rate says more
        faccon = max(faccon, 2.220446049250313e-16) ** 0.8  # the last step's rate, relaxed
        n_iter = 0
        inv_h = 1.0 / h
        for it in range(NEWTON_MAXITER):
            n_iter = it + 1
            finite = True
            for i in range(3):
                for r in range(n):
                    u[r] = y[r] + Z[i, r]
                rhs_of(tier, 2, t + RADAU_C[i] * h, u, p, fe)
                for r in range(n):
                    F[i, r] = fe[r]
                    if not math.isfinite(fe[r]):
                        finite = False
            stats[S_RHS] += 3
            if not finite:
                break
            # (L/h (x) I - I (x) J) dW = -(L/h (x) I) W + (T^{-1} (x) I) F
            for i in range(3):
                for r in range(nc):
                    TF[i, r] = RADAU_TI[i, 0] * F[0, r] + RADAU_TI[i, 1] * F[1, r] + RADAU_TI[i, 2] * F[2, r]
            for r in range(nc):
                dW[0, r] = TF[0, r] - g * W[0, r]
                bc[r] = complex(
                    TF[1, r] - (RADAU_ALPHA * W[1, r] - RADAU_BETA * W[2, r]) * inv_h,
                    TF[2, r] - (RADAU_BETA * W[1, r] + RADAU_ALPHA * W[2, r]) * inv_h,
                )
            lu_solve(Me, pive, dW[0])
            lu_solve(Mc, pivc, bc)
            for r in range(nc):
                dW[1, r] = bc[r].real
                dW[2, r] = bc[r].imag
            s = 0.0
            for i in range(3):
                for r in range(nc):
                    dz = RADAU_T[i, 0] * dW[0, r] + RADAU_T[i, 1] * dW[1, r] + RADAU_T[i, 2] * dW[2, r]
                    G[i * nc + r] = dz
                    e = dz / scale[r]
                    s += e * e
            dn = math.sqrt(s / N)
            if not math.isfinite(dn):
                break
            if it >= 1:
                # the contraction rate (geometric mean of the last two), as RADAU5
                thq = dn / dn_old
                theta = thq if it == 1 else math.sqrt(thq * thq_old)
                thq_old = thq
                if theta >= 0.99:
                    break  # diverging
                faccon = theta / (1.0 - theta)
                dyth = faccon * dn * theta ** (NEWTON_MAXITER - 1 - n_iter) / newton_tol
                if dyth >= DYTH_GIVE_UP:
                    # too slow to converge in the iterations left: shrink by what it lacks
                    qnewt = max(1e-4, min(20.0, dyth))
                    hfail = 0.8 * qnewt ** (-1.0 / (4.0 + NEWTON_MAXITER - 1 - n_iter))
                    break
            for i in range(3):
                for r in range(nc):
                    Z[i, r] += G[i * nc + r]
                    W[i, r] += dW[i, r]
            if faccon * dn <= newton_tol:
                converged = True
                break
            dn_old = dn
        steps += 1
        stats[S_STEPS] += 1
        if not converged:
            stats[S_REJECTED] += 1
            h *= hfail  # the last accepted polynomial still gives the starting guess
            rejected = True
            newton_failed = True
            continue
        # the quadratures: explicit from the converged stages
        for i in range(3):
            for r in range(nc, n):
                acc = 0.0
                for j in range(3):
                    acc += h * RADAU_A[i, j] * F[j, r]
                Z[i, r] = acc
        for r in range(n):
            ynew[r] = y[r] + Z[2, r]
        # embedded error estimate
        for r in range(nc):
            acc = 0.0
            for i in range(3):
                acc += RADAU_E[i] * Z[i, r]
            ZE[r] = acc / h
            err[r] = f0[r] + ZE[r]
            scale[r] = atol[r] + max(abs(y[r]), abs(ynew[r])) * rtol
        lu_solve(Me, pive, err)
        en = _norm(err, scale, nc)
        if en > 1.0 and (steps == 1 or rejected):
            for r in range(n):
                u[r] = y[r]
            for r in range(nc):
                u[r] += err[r]
            rhs_of(tier, 2, t, u, p, fe)
            stats[S_RHS] += 1
            for r in range(nc):
                err[r] = fe[r] + ZE[r]
            lu_solve(Me, pive, err)
            en = _norm(err, scale, nc)
        if not math.isfinite(en):
            en = 1e10
        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
        if en > 1.0:
            stats[S_REJECTED] += 1
            h *= max(0.2, safety * en**-0.25)
            rejected = True
            continue
        # accepted: collocation polynomial, output, advance
        for k in range(3):
            for r in range(n):
                acc = 0.0
                for i in range(3):
                    acc += RADAU_P[k, i] * Z[i, r]
                Q[k, r] = acc
        tn = t1 if last else t + h
        k_out = _dense_output(y_out, k_out, g0, srate, t, tn, h, y, Q, m_out, p[I_VS], ext)
        for r in range(n):
            if not math.isfinite(ynew[r]):
                return Result(NOT_FINITE, h, k_out, t)
            y[r] = ynew[r]
        rhs_of(tier, 2, tn, y, p, f0)
        stats[S_RHS] += 1
        t = tn
        have_q = True
        h_prev = h
        factor = _step_factor(en, safety, h, h_old, err_old, rejected, newton_failed)
        if theta > THETA_GROW:
            # the stage iteration contracted slowly: a larger step would likely not converge
            # (at loose tolerances most rejections were such failures, not the error)
            factor = min(factor, max(1.0, THETA_GROW_MAX * THETA_GROW / theta))
            if theta > THETA_SHRINK:
                factor = min(factor, THETA_SHRINK / theta)  # >= 0.2: an accepted theta is < 0.99
        newton_failed = False
        h_old = h
        err_old = max(en, 1e-10)
        rejected = False
        h = min(h * factor, hmax)
        if tau_switch > 0.0 and _on_manifold(y, p, tau_switch):
            return Result(SWITCHED, h, k_out, t)
    return Result(OK, h, k_out, t)


# Entries for Python, one per tier that Python runs on Radau.  radau_integrate asks for its tier
# as a constant (literally), so a call from Python with an int compiled it again on every call,
# and its cache, keyed by the int, never matched; each entry passes its tier as a constant.


@jit
def _radau_full(y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext):
    return radau_integrate(
        FULL, y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
    )


@jit
def _radau_reduced(y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext):
    return radau_integrate(
        REDUCED, y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
    )


@jit
def _radau_rs_quasistatic(
    y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
):
    return radau_integrate(
        RS_QUASISTATIC,
        y,
        t0,
        t1,
        g0,
        srate,
        k_out,
        y_out,
        p,
        rtol,
        atol,
        n_ctrl,
        h,
        hmax,
        max_steps,
        stats,
        ext,
    )


@jit
def _radau_rs_inertial(
    y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
):
    return radau_integrate(
        RS_INERTIAL, y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
    )


_ENTRIES = {
    FULL: _radau_full, REDUCED: _radau_reduced, RS_QUASISTATIC: _radau_rs_quasistatic,
    RS_INERTIAL: _radau_rs_inertial,
}  # fmt: skip


def radau_run(
    tier, y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
):
    """:func:`radau_integrate` from Python: the compiled entry of ``tier`` (compiled once, and
    loaded from the cache after)."""
    return _ENTRIES[tier](
        y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, n_ctrl, h, hmax, max_steps, stats, ext
    )
