"""The reduced tier with a regularised law: inertial phases and slow-manifold phases.

With the arctan law the speed relaxes on ``tau = m / (A dsigma/dv)``; near
stick (``|v|`` within a few ``v_c``) that time is ``~ m v_c / (sigma0 A)``,
down to 1e-20 s for ``v_c = 1e-17 m/s``.  No step-size controller can follow
a Newton iteration through a nonlinearity that sharp, and none needs to: on
that scale the speed *is* its quasistatic value, the root of the x force
balance (the slow manifold), and dropping inertia there costs a relative
error of order ``tau`` over the time scale of the motion.

So a run alternates:

* **inertial** phases: Radau IIA on Eq. (26), until a step ends with the
  inertia time below ``tau_switch / 10`` at both the actual speed and the
  manifold speed;
* **manifold** phases: DOPRI5 on the quasistatic tier with the same law,
  until the inertia time at the manifold speed exceeds ``tau_switch``; the
  speed then re-enters the inertial phase on the manifold.

On entry the kinetic energy of the (negligible) speed difference is booked
as dissipated, so the energy balance stays exact.  ``tau_switch`` defaults
to 1 ns, five orders below the 10 kHz sample period.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..physics.parameters import I_M, I_VS
from ..physics.systems import quasistatic_speed
from .dopri import dopri_integrate
from .kernels import MODE_AUTO, REDUCED, SPEED_TOL
from .radau import radau_integrate
from .toolbox import CARRY_MODE, CARRY_PHASE, OK, SWITCHED, Result

INERTIAL = 0
MANIFOLD = 1
TAU_SWITCH = 1e-9  # s
YQ_H = 4  # slot of the manifold phase's step size in ``yq`` (after its state x1, z, W, D)
N_YQ = 5

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def reduced_hybrid(
    y, t0, t1, g0, srate, k_out, y_out, p, rtol, atol, h, hmax, max_steps, stats, carry, tau_switch,
    yq, ext,
):  # fmt: skip
    """Advance the augmented reduced state ``y = (x1, x2, z, W, D)`` from ``t0`` to ``t1``.

    ``carry[CARRY_PHASE]`` is the phase across calls; ``yq`` (5) holds the manifold state
    ``(x1, z, W, D)`` while the phase is ``MANIFOLD``, and in ``yq[YQ_H]`` its step size;
    ``h`` is the inertial phase's.  Returns a :data:`Result`; ``y_out`` gets ``(x1, x2, z)`` and
    ``ext`` keeps ``(min |x_dot|, max z)`` over them.
    """
    vs = p[I_VS]
    m = p[I_M]
    atol_q = np.empty(2)
    atol_q[0] = atol[0]
    atol_q[1] = atol[2]
    t = t0
    phase = carry[CARRY_PHASE]
    while True:
        if phase == INERTIAL:
            r = radau_integrate(
                REDUCED, y, t, t1, g0, srate, k_out, y_out, p, rtol, atol, 3, h, hmax, max_steps, stats,
                ext, tau_switch,
            )  # fmt: skip
            status, h, k_out, t = r.status, r.h, r.k_out, r.t
            if status != SWITCHED:
                carry[CARRY_PHASE] = phase
                return Result(status, h, k_out, t)
            v = y[1] + vs
            vm = quasistatic_speed(y[0], y[2], p)
            yq[0] = y[0]
            yq[1] = y[2]
            yq[2] = y[3]
            yq[3] = y[4] + 0.5 * m * (v * v - vm * vm)
            phase = MANIFOLD
        else:
            carry[CARRY_MODE] = MODE_AUTO
            # the manifold phase writes x1, its speeds (x2 = v - v_s) and z into y_out's columns
            # 0, 1 and 2; the columns are given from y_out's width, not as literals, so that
            # dopri_integrate has the quasistatic tier's signature and compiles once
            c3 = y_out.shape[1]
            r = dopri_integrate(
                yq[:YQ_H], t, t1, g0, srate, k_out, y_out, p, rtol, atol_q, atol_q.size, yq[YQ_H], hmax,
                max_steps, stats, carry, tau_switch, c3 - 1, c3 - 2, vs, SPEED_TOL * atol[1], ext,
            )  # fmt: skip
            status, k_out, t = r.status, r.k_out, r.t
            yq[YQ_H] = r.h
            vm = quasistatic_speed(yq[0], yq[1], p)
            y[0] = yq[0]
            y[1] = vm - vs
            y[2] = yq[1]
            y[3] = yq[2]
            y[4] = yq[3] - 0.5 * m * vm * vm
            if status != SWITCHED:
                carry[CARRY_PHASE] = phase
                return Result(status, h, k_out, t)
            phase = INERTIAL
            h = tau_switch  # restart the inertial phase on the scale it resolves


__all__ = ["reduced_hybrid", "INERTIAL", "MANIFOLD", "TAU_SWITCH", "YQ_H", "N_YQ", "OK"]
