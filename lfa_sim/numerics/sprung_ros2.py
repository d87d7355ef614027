"""ROS2 on the sprung tier, written out in scalars: the instrument's tick-loop stepper.

The same method, step-size control and dense output as :mod:`ros2`, on the
same scalar sources (``kernels.sprung_f``, ``sprung_jacobian_augmented``,
``sprung_ft``; the tests hold the two steppers to round-off), specialised to the sprung tier's five
components ``(x1, x2, z, W, D)``: the state lives in registers, the 3 x 3
iteration matrix is inverted once per Jacobian and step size (cofactors) and
applied as a matrix-vector product.  In numba a loop over five array
entries costs as much as the physics it carries; written out, a step costs
about half as much.
"""

from __future__ import annotations

import math

from numba import njit

from ..physics.parameters import I_TA, I_U0, I_VS
from ..physics.systems import sprung_forces
from .kernels import drive_power, sprung_f, sprung_ft, sprung_jacobian_augmented
from .ros2 import JAC_REUSE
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
    step_guard,
)

jit_inline = njit(nogil=True, error_model="numpy", inline="always")
# not cached, as the stepper that calls it (below): both are compiled into the cached tick loop
jit = njit(nogil=True, error_model="numpy")

# slots of the cache ``wc``: J (7 nonzeros of the physical block, 5 of the quadrature rows),
# W^-1 (9), then the Jacobian's age and the h of W^-1, as ros2's jstate; then the right-hand
# side the last call ended on (its time, the piezo position its caller promised there, the
# stage speed, the state x1 x2 z, and x1' x2' z' D')
WC_J = 0
WC_JQ = 7
WC_WI = 12
WC_AGE = 21
WC_H = 22
WC_FT = 23
WC_FU = 24
WC_FVS = 25
WC_FX = 26
WC_FF = 29
N_WC = 33
#: W^-1 is reused while h stays within this fraction of the h it was made for: the stepper's
#: h at the end of a period is ``t1 - t``, which rounding moves by an ulp from period to period
H_SAME = 1e-12


@jit
def _jacobian(t, x1, x2, z, p, wc):
    """The Jacobian's nonzeros into ``wc``: J01 = 1, J10 J11 J12 J20 J21 J22, then the W/D rows."""
    j10, j11, j12, j20, j21, j22, w0, w2, d0, d1, d2 = sprung_jacobian_augmented(t, x1, x2, z, p)
    wc[WC_J + 0] = 1.0
    wc[WC_J + 1] = j10
    wc[WC_J + 2] = j11
    wc[WC_J + 3] = j12
    wc[WC_J + 4] = j20
    wc[WC_J + 5] = j21
    wc[WC_J + 6] = j22
    wc[WC_JQ + 0] = w0
    wc[WC_JQ + 1] = w2
    wc[WC_JQ + 2] = d0
    wc[WC_JQ + 3] = d1
    wc[WC_JQ + 4] = d2


@jit_inline
def _invert_w(gh, wc):
    """``W^-1`` of ``W = I - gh J`` into ``wc``; False if singular."""
    a00 = 1.0
    a01 = -gh * wc[WC_J + 0]
    a02 = 0.0
    a10 = -gh * wc[WC_J + 1]
    a11 = 1.0 - gh * wc[WC_J + 2]
    a12 = -gh * wc[WC_J + 3]
    a20 = -gh * wc[WC_J + 4]
    a21 = -gh * wc[WC_J + 5]
    a22 = 1.0 - gh * wc[WC_J + 6]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0 or not math.isfinite(det):
        return False
    inv = 1.0 / det
    wc[WC_WI + 0] = c00 * inv
    wc[WC_WI + 1] = (a02 * a21 - a01 * a22) * inv
    wc[WC_WI + 2] = (a01 * a12 - a02 * a11) * inv
    wc[WC_WI + 3] = c01 * inv
    wc[WC_WI + 4] = (a00 * a22 - a02 * a20) * inv
    wc[WC_WI + 5] = (a02 * a10 - a00 * a12) * inv
    wc[WC_WI + 6] = c02 * inv
    wc[WC_WI + 7] = (a01 * a20 - a00 * a21) * inv
    wc[WC_WI + 8] = (a00 * a11 - a01 * a10) * inv
    return True


@njit(nogil=True, error_model="numpy", _nrt=False)
def sprung_ros2(
    y, t0, t1, t_out, y_out, p, rtol, atol, h, hmax, max_steps, stats, wc, u_end=math.nan, quadratures=True
):
    """Advance ``y = (x1, x2, z, W, D)`` (in place) from ``t0`` to ``t1``; dense output of
    ``(x1, x2, z)`` at every ``t_out`` in ``(t0, t1]``.  Returns a :data:`~lfa_sim.numerics.toolbox.Result`.

    ``u_end``: the piezo position (``p[I_U0]``) the caller will start the next call from; if it
    does, at ``t1`` and on the state this call ends on, that call starts from this one's last
    right-hand side.

    ``quadratures``: False leaves ``W`` and ``D`` where they are and skips their stages (the
    tick loop, which reads neither: about 5 ns of a 95 ns step in stick); ``(x1, x2, z)``, the
    step control and the dense output are the same either way (tests).

    A function of its own, not inlined into its caller: numba's inlining copies a function's
    code block by block, which for this one cost 0.6 s of the tick loop's first compile.  Not
    cached: the tick loop is, with this compiled into it, and a callee loaded from the cache
    when its caller is compiled made the loop slower (see ``instrument._jit``).  Without
    reference counts: it only reads and writes the arrays it is given.
    """
    x1 = y[0]
    x2 = y[1]
    z = y[2]
    qw = y[3]
    qd = y[4]
    k_out = 0
    while k_out < t_out.size and t_out[k_out] <= t0:
        k_out += 1
    if t1 <= t0:
        return Result(OK, h, k_out, t0)
    t = t0
    if (
        wc[WC_FT] == t0 and wc[WC_FU] == p[I_U0] and p[I_TA] == t0 and wc[WC_FVS] == p[I_VS]
        and wc[WC_FX] == x1 and wc[WC_FX + 1] == x2 and wc[WC_FX + 2] == z
    ):  # fmt: skip
        # the last call ended here, on this state, and the piezo is where that call's caller
        # said it would be: its last right-hand side is this one's first (but for the drive's
        # work, whose piezo rate is this period's)
        f0, f1_, f2, f4 = wc[WC_FF], wc[WC_FF + 1], wc[WC_FF + 2], wc[WC_FF + 3]
        fn, fl = sprung_forces(t, x1, z, p)
        f3 = drive_power(fn, fl, p)
    else:
        f0, f1_, f2, f3, f4 = sprung_f(t, x1, x2, z, p)
        stats[S_RHS] += 1
    wc[WC_FT] = math.nan
    h = min(h, hmax, t1 - t0)
    g = ROS2_GAMMA
    a0 = atol[0]
    a1 = atol[1]
    a2 = atol[2]
    steps = 0
    while t < t1:
        status, h, last = step_guard(t, t1, h, steps, max_steps)
        if status != OK:
            y[0], y[1], y[2], y[3], y[4] = x1, x2, z, qw, qd
            return Result(status, h, k_out, t)
        gh = g * h
        if wc[WC_AGE] >= JAC_REUSE or abs(wc[WC_H] - h) > H_SAME * h:
            if wc[WC_AGE] >= JAC_REUSE or wc[WC_H] < 0.0:
                _jacobian(t, x1, x2, z, p, wc)
                stats[S_JAC] += 1
                wc[WC_AGE] = 0.0
            if not _invert_w(gh, wc):
                return Result(SINGULAR, h, k_out, t)
            wc[WC_H] = h
        wc[WC_AGE] += 1.0
        fn, _ = sprung_forces(t, x1, z, p)
        t1_, t2_, t3_, t4_ = sprung_ft(t, z, f2, fn, p)
        w0, w1, w2, w3, w4, w5, w6, w7, w8 = (
            wc[WC_WI], wc[WC_WI + 1], wc[WC_WI + 2], wc[WC_WI + 3], wc[WC_WI + 4],
            wc[WC_WI + 5], wc[WC_WI + 6], wc[WC_WI + 7], wc[WC_WI + 8],
        )  # fmt: skip
        q0, q1, q2, q3, q4 = wc[WC_JQ], wc[WC_JQ + 1], wc[WC_JQ + 2], wc[WC_JQ + 3], wc[WC_JQ + 4]
        # stage 1
        b0 = f0
        b1 = f1_ + gh * t1_
        b2 = f2 + gh * t2_
        k10 = w0 * b0 + w1 * b1 + w2 * b2
        k11 = w3 * b0 + w4 * b1 + w5 * b2
        k12 = w6 * b0 + w7 * b1 + w8 * b2
        k13 = 0.0
        k14 = 0.0
        if quadratures:
            k13 = f3 + gh * t3_ + gh * (q0 * k10 + q1 * k12)
            k14 = f4 + gh * t4_ + gh * (q2 * k10 + q3 * k11 + q4 * k12)
        # stage 2
        e0, e1, e2, e3, e4 = sprung_f(t + h, x1 + h * k10, x2 + h * k11, z + h * k12, p)
        stats[S_RHS] += 1
        b0 = e0 - 2.0 * k10
        b1 = e1 - 2.0 * k11 - gh * t1_
        b2 = e2 - 2.0 * k12 - gh * t2_
        k20 = w0 * b0 + w1 * b1 + w2 * b2
        k21 = w3 * b0 + w4 * b1 + w5 * b2
        k22 = w6 * b0 + w7 * b1 + w8 * b2
        k23 = 0.0
        k24 = 0.0
        if quadratures:
            k23 = e3 - 2.0 * k13 - gh * t3_ + gh * (q0 * k20 + q1 * k22)
            k24 = e4 - 2.0 * k14 - gh * t4_ + gh * (q2 * k20 + q3 * k21 + q4 * k22)
        n0 = x1 + h * (1.5 * k10 + 0.5 * k20)
        n1 = x2 + h * (1.5 * k11 + 0.5 * k21)
        n2 = z + h * (1.5 * k12 + 0.5 * k22)
        steps += 1
        stats[S_STEPS] += 1
        r0 = 0.5 * h * (k10 + k20) / (a0 + rtol * max(abs(x1), abs(n0)))
        r1 = 0.5 * h * (k11 + k21) / (a1 + rtol * max(abs(x2), abs(n1)))
        r2 = 0.5 * h * (k12 + k22) / (a2 + rtol * max(abs(z), abs(n2)))
        err = math.sqrt((r0 * r0 + r1 * r1 + r2 * r2) / 3.0)
        if not math.isfinite(err) or err > 1.0:
            stats[S_REJECTED] += 1
            h *= 0.2 if not math.isfinite(err) else max(0.2, 0.9 / math.sqrt(err))
            wc[WC_AGE] = 1e9
            continue
        n3 = qw
        n4 = qd
        if quadratures:
            n3 = qw + h * (1.5 * k13 + 0.5 * k23)
            n4 = qd + h * (1.5 * k14 + 0.5 * k24)
        tn = t1 if last else t + h
        g0, g1, g2, g3, g4 = sprung_f(tn, n0, n1, n2, p)
        stats[S_RHS] += 1
        if k_out < t_out.size and t_out[k_out] <= tn:
            # the cubic Hermite interpolant in powers of theta, its coefficients once a step:
            # y + theta (h f + theta (3 d - 2 h f - h g + theta (h f + h g - 2 d))), d = y_new - y
            inv_h = 1.0 / h
            c10, c11, c12 = h * f0, h * f1_, h * f2
            e0_, e1_, e2_ = h * g0, h * g1, h * g2
            d0, d1, d2 = n0 - x1, n1 - x2, n2 - z
            c20 = 3.0 * d0 - 2.0 * c10 - e0_
            c21 = 3.0 * d1 - 2.0 * c11 - e1_
            c22 = 3.0 * d2 - 2.0 * c12 - e2_
            c30 = c10 + e0_ - 2.0 * d0
            c31 = c11 + e1_ - 2.0 * d1
            c32 = c12 + e2_ - 2.0 * d2
            while k_out < t_out.size and t_out[k_out] <= tn:
                th = (t_out[k_out] - t) * inv_h
                y_out[k_out, 0] = x1 + th * (c10 + th * (c20 + th * c30))
                y_out[k_out, 1] = x2 + th * (c11 + th * (c21 + th * c31))
                y_out[k_out, 2] = z + th * (c12 + th * (c22 + th * c32))
                k_out += 1
        if not (math.isfinite(n0) and math.isfinite(n1) and math.isfinite(n2)):
            return Result(NOT_FINITE, h, k_out, t)
        x1, x2, z, qw, qd = n0, n1, n2, n3, n4
        f0, f1_, f2, f3, f4 = g0, g1, g2, g3, g4
        t = tn
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 / math.sqrt(err)))
        if 1.0 <= fac <= 1.2:
            fac = 1.0
        h = min(h * fac, hmax)
    y[0], y[1], y[2], y[3], y[4] = x1, x2, z, qw, qd
    wc[WC_FT] = t
    wc[WC_FU] = u_end
    wc[WC_FVS] = p[I_VS]
    wc[WC_FX], wc[WC_FX + 1], wc[WC_FX + 2] = x1, x2, z
    wc[WC_FF], wc[WC_FF + 1], wc[WC_FF + 2], wc[WC_FF + 3] = f0, f1_, f2, f4
    return Result(OK, h, k_out, t)


def cache():
    """A fresh Jacobian / inverse cache for :func:`sprung_ros2`."""
    import numpy as np

    wc = np.zeros(N_WC)
    wc[WC_AGE] = 1e9
    wc[WC_H] = -1.0
    wc[WC_FT] = math.nan
    return wc


__all__ = ["sprung_ros2", "cache"]
