"""The dynamical systems of the paper, as scalar kernels with analytic Jacobians.

State variables follow Eq. (25): ``x1 = x - v_s t`` (m), ``x2 = x_dot - v_s``
(m/s), ``x3 = z`` (m, positive into the film), ``x4 = z_dot`` (m/s).  The
lateral spring force on the tip is ``F_l = -k_l x1``; the friction force is
``F_f = sigma_x(x_dot) (A_rx + c A_rz)`` with ``tau_eff = c sigma_x``.

Three tiers, each a right-hand side ``rhs(t, y, p, out)`` and a Jacobian
``jac(t, y, p, out)`` writing into preallocated arrays:

* **full**, Eq. (25): inertia in x and z, ``y = (x1, x2, x3, x4)``;
* **reduced**, Eq. (26): the feedback loop holds ``F_n`` and the normal
  inertia is carried by the piezo, ``y = (x1, x2, x3)``;
* **quasistatic**: the limit ``m -> 0`` of (b), ``y = (x1, x3)``.  The x
  force balance gives the sliding speed in closed form through the inverse
  of the constitutive law; for the Bingham law, stick
  (``|F_l| <= sigma0 (A_rx + c A_rz)``) gives ``x_dot = 0`` exactly.

Choices where the paper is silent, made explicit:

* **Backward sliding.** The constitutive laws are odd in the speed, and the
  normal coupling (the ``sigma_xz`` term and the ``z0`` correction) depends on
  ``|x_dot|``: ploughing pushes the tip up whichever way it moves.
* **Contact lost** (``z <= 0``): every contact force and area is zero.  In
  the full tier the tip then moves under ``F_n`` and the spring alone; in
  the reduced and quasistatic tiers the depth is held at the surface
  (``z_dot = 0``) and the integrator re-lands the tip when
  :func:`landing_drive` turns positive.  The ``1/z`` terms use
  ``max(z, Z_FLOOR)``, so every kernel stays finite for finite input.

The ``z0`` term of the normal balance is as printed: in Eq. (25)
``-2 pi R (eta/L) x_dot (z - z0)``, which in Eq. (26) becomes
``-x_dot (1 - z0 / z)``.
"""

from __future__ import annotations

import math

from ._jit import kernel, kernel_inline
from .contact import friction_area_k, friction_area_slope_k
from .material import speed_for_stress, stress, stress_slope
from .parameters import (
    I_FLUIDITY,
    I_FN,
    I_INV_2PIR,
    I_INV_M,
    I_KL,
    I_KLL,
    I_KLN,
    I_KNL,
    I_KNN,
    I_M,
    I_R,
    I_SIGMA0,
    I_TA,
    I_U0,
    I_UDOT,
    I_VISC,
    I_VS,
    I_Z0,
)

#: Depths below this (m) are floored in the 1/z terms of Eq. (26): a
#: femtometre, far below any physical depth, keeps every rate finite.
Z_FLOOR = 1e-15


@kernel
def sign(v):
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return 0.0


# ----------------------------------------------------------------------------
# (a) full system, Eq. (25)
# ----------------------------------------------------------------------------
@kernel
def full_rates(x1, x2, z, zd, p):
    """Eq. (25) and the power balance: ``(x1', x2', z', zd', drive power, dissipation)``.

    Drive power ``-k_l x1 v_s`` and the power ``sigma_x (A_rx + c A_rz) x_dot``
    dissipated in ploughing (W), from one evaluation of the laws.
    """
    v = x2 + p[I_VS]
    m = p[I_M]
    area = friction_area_k(z, p)
    s = stress(v, p)
    fz = 0.0
    if z > 0.0:
        R2 = 2.0 * math.pi * p[I_R]
        visc = p[I_VISC]
        fz = R2 * ((p[I_SIGMA0] + visc * zd) * z + visc * abs(v) * (z - p[I_Z0]))
    return x2, (-p[I_KL] * x1 - s * area) / m, zd, (p[I_FN] - fz) / m, -p[I_KL] * x1 * p[I_VS], s * area * v


@kernel
def full_rhs(t, y, p, out):
    out[0], out[1], out[2], out[3], _, _ = full_rates(y[0], y[1], y[2], y[3], p)


@kernel
def full_jac(t, y, p, out):
    x2 = y[1]
    z = y[2]
    zd = y[3]
    v = x2 + p[I_VS]
    m = p[I_M]
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0
    out[0, 1] = 1.0
    out[1, 0] = -p[I_KL] / m
    out[1, 1] = -stress_slope(v, p) * friction_area_k(z, p) / m
    out[1, 2] = -stress(v, p) * friction_area_slope_k(z, p) / m
    out[2, 3] = 1.0
    if z > 0.0:
        R2 = 2.0 * math.pi * p[I_R]
        visc = p[I_VISC]
        out[3, 1] = -R2 * visc * sign(v) * (z - p[I_Z0]) / m
        out[3, 2] = -R2 * (p[I_SIGMA0] + visc * zd + visc * abs(v)) / m
        out[3, 3] = -R2 * visc * z / m


# ----------------------------------------------------------------------------
# (b) reduced system, Eq. (26)
# ----------------------------------------------------------------------------
@kernel
def depth_rate_at(v, z, fn, p):
    """``z_dot`` of Eq. (26) under normal force ``fn`` (m/s); 0 out of contact."""
    if z <= 0.0:
        return 0.0
    z = max(z, Z_FLOOR)
    iz = 1.0 / z  # one quotient on the state's path, not two
    plastic = p[I_FLUIDITY] * (fn * p[I_INV_2PIR] * iz - p[I_SIGMA0])
    return -abs(v) * (1.0 - p[I_Z0] * iz) + plastic


@kernel
def depth_rate(v, z, p):
    """``z_dot`` of Eq. (26) at sliding speed ``v`` and depth ``z`` (m/s)."""
    return depth_rate_at(v, z, p[I_FN], p)


@kernel
def landing_drive(v, p):
    """``lim_{z->0+} z * z_dot`` of Eq. (26) (m^2/s).

    Positive: a tip at the surface is drawn into the film (landing);
    negative or zero: a tip at the surface stays out of contact.
    """
    return abs(v) * p[I_Z0] + p[I_FLUIDITY] * p[I_FN] / (2.0 * math.pi * p[I_R])


@kernel
def reduced_rates(x1, x2, z, p):
    """Eq. (26) and the power balance: ``(x1', x2', z', drive power, dissipation)``."""
    v = x2 + p[I_VS]
    ploughing = stress(v, p) * friction_area_k(z, p)
    return (
        x2,
        (-p[I_KL] * x1 - ploughing) / p[I_M],
        depth_rate(v, z, p),
        -p[I_KL] * x1 * p[I_VS],
        ploughing * v,
    )


@kernel
def reduced_rhs(t, y, p, out):
    out[0], out[1], out[2], _, _ = reduced_rates(y[0], y[1], y[2], p)


@kernel
def reduced_jac(t, y, p, out):
    x2 = y[1]
    z = y[2]
    v = x2 + p[I_VS]
    m = p[I_M]
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    out[0, 1] = 1.0
    out[1, 0] = -p[I_KL] / m
    out[1, 1] = -stress_slope(v, p) * friction_area_k(z, p) / m
    out[1, 2] = -stress(v, p) * friction_area_slope_k(z, p) / m
    if z > 0.0:
        out[2, 1] = -sign(v) * (1.0 - p[I_Z0] / max(z, Z_FLOOR))
    if z > Z_FLOOR:
        out[2, 2] = -abs(v) * p[I_Z0] / (z * z) - p[I_FLUIDITY] * p[I_FN] / (2.0 * math.pi * p[I_R] * z * z)


# ----------------------------------------------------------------------------
# (c) quasistatic: m -> 0 of (b)
# ----------------------------------------------------------------------------
@kernel
def quasistatic_speed(x1, z, p, guess=-1.0):
    """Sliding speed ``x_dot`` (m/s) from the x force balance with ``m = 0``.

    ``k_l (v_s t - x) = sigma_x(x_dot) (A_rx + c A_rz)``, solved through the
    inverse of the constitutive law; exactly 0 in Bingham stick.  Out of
    contact (``z <= Z_FLOOR``) there is nothing to balance: returns the
    drive speed (the spring is relaxed, see the module notes).  ``guess``:
    a nearby speed (m/s) to warm-start the arctan inversion.
    """
    if z <= Z_FLOOR:
        return p[I_VS]
    return speed_for_stress(-p[I_KL] * x1 / friction_area_k(z, p), p, abs(guess))


@kernel
def quasistatic_rhs(t, y, p, out):
    v = quasistatic_speed(y[0], y[1], p)
    out[0] = v - p[I_VS]
    out[1] = depth_rate(v, y[1], p)


@kernel
def quasistatic_jac(t, y, p, out):
    """Jacobian of the quasistatic tier; in Bingham stick ``dv/dy = 0``."""
    x1 = y[0]
    z = y[1]
    for i in range(2):
        for j in range(2):
            out[i, j] = 0.0
    if z <= Z_FLOOR:
        return
    area = friction_area_k(z, p)
    v = quasistatic_speed(x1, z, p)
    # dv/ds with s = F_l / area, from the law's slope; zero in Bingham stick.
    dv_ds = 0.0
    if v != 0.0:
        dv_ds = 1.0 / stress_slope(v, p)
    elif stress_slope(0.0, p) > p[I_VISC]:
        # smooth law: finite slope through zero
        dv_ds = 1.0 / stress_slope(0.0, p)
    fl = -p[I_KL] * x1
    dv_dx1 = dv_ds * (-p[I_KL] / area)
    dv_dz = dv_ds * (-fl * friction_area_slope_k(z, p) / (area * area))
    dz_dv = -sign(v) * (1.0 - p[I_Z0] / max(z, Z_FLOOR))
    dz_dz = 0.0
    if z > Z_FLOOR:
        dz_dz = -abs(v) * p[I_Z0] / (z * z) - p[I_FLUIDITY] * p[I_FN] / (2.0 * math.pi * p[I_R] * z * z)
    out[0, 0] = dv_dx1
    out[0, 1] = dv_dz
    out[1, 0] = dz_dv * dv_dx1
    out[1, 1] = dz_dv * dv_dz + dz_dz


# ----------------------------------------------------------------------------
# (d) sprung: Eq. (26) with the load applied through a compliant unit
# ----------------------------------------------------------------------------
# "This set of equations may be adapted to the type of loading" (Sec. IV): here
# the tip hangs in a unit of stiffness K (forces from deflections), whose base
# is at x_b = v_s t laterally and at the piezo position u(t) normally.  With
# dz = u - z and dx = -x1:  F_n = K_nn dz + K_nl dx,  F_l = K_ln dz + K_ll dx.
# u(t) = u0 + u_dot (t - t_a) over a step.  Same states as the reduced tier.


@kernel
def sprung_forces(t, x1, z, p):
    """``(F_n, F_l)`` (N) the unit applies to the tip."""
    dz = p[I_U0] + p[I_UDOT] * (t - p[I_TA]) - z
    dx = -x1
    return p[I_KNN] * dz + p[I_KNL] * dx, p[I_KLN] * dz + p[I_KLL] * dx


@kernel_inline
def sprung_rates(t, x1, x2, z, p):
    """``(x1', x2', z', F_n, F_l, F_f)``: the sprung tier's rates and the forces behind them.

    Scalars in and out, so that the tick-loop stepper keeps its state in registers;
    the array kernels of :mod:`lfa_sim.numerics.kernels` call this too.
    """
    v = x2 + p[I_VS]
    fn, fl = sprung_forces(t, x1, z, p)
    ff = stress(v, p) * friction_area_k(z, p)
    return x2, (fl - ff) * p[I_INV_M], depth_rate_at(v, z, fn, p), fn, fl, ff


@kernel_inline
def sprung_jacobian(t, x1, x2, z, p):
    """Nonzeros of the sprung tier's Jacobian ``(J10, J11, J12, J20, J21, J22)``; ``J01 = 1``."""
    v = x2 + p[I_VS]
    m = p[I_M]
    j10 = -p[I_KLL] / m
    j11 = -stress_slope(v, p) * friction_area_k(z, p) / m
    j12 = (-p[I_KLN] - stress(v, p) * friction_area_slope_k(z, p)) / m
    j20 = 0.0
    j21 = 0.0
    j22 = 0.0
    if z > 0.0:
        j21 = -sign(v) * (1.0 - p[I_Z0] / max(z, Z_FLOOR))
    if z > Z_FLOOR:
        fn, _ = sprung_forces(t, x1, z, p)
        c = p[I_FLUIDITY] / (2.0 * math.pi * p[I_R] * z)
        j20 = -c * p[I_KNL]
        j22 = -abs(v) * p[I_Z0] / (z * z) - c * p[I_KNN] - c * fn / z
    return j10, j11, j12, j20, j21, j22


@kernel_inline
def sprung_time_derivative(z, p):
    """``(d x2'/dt, d z'/dt)`` at fixed state: what the piezo's motion alone changes."""
    udot = p[I_UDOT]
    dz = 0.0
    if z > Z_FLOOR:
        dz = p[I_FLUIDITY] * p[I_KNN] * udot / (2.0 * math.pi * p[I_R] * z)
    return p[I_KLN] * udot / p[I_M], dz
