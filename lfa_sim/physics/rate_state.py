"""The classical rate-and-state friction laws (Dieterich-Ruina), beside the ploughing model.

The paper reads the penetration depth ``z`` as the state variable of rate-and-state friction;
this module is the classical law itself, so that the same springs, heads and loop can carry
either contact and a velocity step can be fitted on both.  The friction coefficient of a
contact sliding at ``v > 0`` with state variables ``theta_i`` (s) is

    mu(v, theta) = mu0 + a ln(v / v0) + sum_i b_i ln(v0 theta_i / D_c,i)

with one or two state variables (``b2 = 0`` leaves one), each evolving by

* the aging (Dieterich) law: ``theta' = 1 - v theta / D_c``,
* the slip (Ruina) law: ``theta' = -(v theta / D_c) ln(v theta / D_c)``,

and the lateral force is ``F_l = mu F_n``.  In steady state ``theta_i = D_c,i / v`` and
``mu_ss = mu0 + (a - b - b2) ln(v / v0)``.  Under a spring of stiffness ``k`` (N/m), without
inertia, steady sliding is stable for ``k > k_c = F_n (b - a) / D_c`` (one state variable).

The tiers with inertia (and the instrument, where the speed passes through zero when the
stage stops) run the law's regularised form ``mu = a asinh(v / (2 v0) exp(Psi / a))`` with
``Psi = mu0 + sum_i b_i ln(v0 theta_i / D_c,i)`` (Rice & Ben-Zion 1996): odd in ``v``,
finite at ``v = 0``, and equal to the logarithmic form to ``(v0/v)^2 exp(-2 Psi / a)``
relative (below 1e-50 for the usual ``mu0 / a``).  Its logarithm is taken in log space, so
nothing overflows however small ``a`` is.

The compiled kernels read the ``I_RS_*`` slots of the kernel vector
(:mod:`lfa_sim.physics.parameters`); the numpy functions at the end are the closed forms of
steady sliding and of the spring-slider's linear stability.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .parameters import (
    I_FN,
    I_KL,
    I_KLL,
    I_KLN,
    I_KNL,
    I_KNN,
    I_LAW,
    I_M,
    I_RS_A,
    I_RS_B,
    I_RS_B2,
    I_RS_DC,
    I_RS_DC2,
    I_RS_MU0,
    I_RS_V0,
    I_TA,
    I_U0,
    I_UDOT,
    I_VS,
    RATE_STATE_LAWS,
)

#: kernel codes of the evolution laws (beside the film's laws, BINGHAM = 0 and ARCTAN = 1)
AGING = 2
SLIP = 3
CODES = {"aging": AGING, "slip": SLIP}
#: the classical laws: one linearisation about steady sliding, and a closed-form k_c
CLASSICAL = ("aging", "slip")
assert set(CODES) == set(RATE_STATE_LAWS)

LN2 = math.log(2.0)


def is_rate_state(law: str) -> bool:
    """True for the names of the classical rate-and-state laws."""
    return law in CODES


# -- compiled kernels --------------------------------------------------------------------------
@kernel
def evolution(v, theta, dc, code):
    """``(theta', d theta'/d v, d theta'/d theta)`` of one state variable at speed ``v``."""
    av = abs(v)
    sv = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    x = av * theta / dc
    if code == AGING:
        return 1.0 - x, -sv * theta / dc, -av / dc
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    lx = math.log(x)
    g = -(lx + 1.0)
    return -x * lx, g * sv * theta / dc, g * av / dc


@kernel
def state_sum(th1, th2, p):
    """``Psi = mu0 + b ln(v0 th1 / Dc) + b2 ln(v0 th2 / Dc2)`` and its partials in ``th1, th2``."""
    v0 = p[I_RS_V0]
    b = p[I_RS_B]
    b2 = p[I_RS_B2]
    psi = p[I_RS_MU0] + b * math.log(v0 * th1 / p[I_RS_DC])
    d2 = 0.0
    if b2 != 0.0:
        psi += b2 * math.log(v0 * th2 / p[I_RS_DC2])
        d2 = b2 / th2
    return psi, b / th1, d2


@kernel
def speed_for_friction(mu, th1, th2, p):
    """The regularised law's inverse: ``(v, dv/dmu, dv/dth1, dv/dth2)`` at friction ``mu``.

    ``v = 2 v0 exp(-Psi / a) sinh(mu / a)``, taken as ``v0 exp((|mu| - Psi) / a)
    (1 - exp(-2 |mu| / a))`` so that nothing overflows before the speed itself does; for
    ``mu / a`` above about 20 it is the logarithmic law's ``v0 exp((mu - Psi) / a)`` to round-off.
    """
    a = p[I_RS_A]
    psi, p1, p2 = state_sum(th1, th2, p)
    am = abs(mu)
    e = p[I_RS_V0] * math.exp((am - psi) / a)
    r = math.exp(-2.0 * am / a)
    v = e * (1.0 - r)
    if mu < 0.0:
        v = -v
    return v, e * (1.0 + r) / a, -v * p1 / a, -v * p2 / a


@kernel
def friction_regularised(v, th1, th2, p):
    """``(mu, dmu/dv, dmu/dth1, dmu/dth2)`` of ``a asinh(v / (2 v0) exp(Psi / a))``."""
    a = p[I_RS_A]
    psi, p1, p2 = state_sum(th1, th2, p)
    if v == 0.0:
        # slope a / sqrt(v^2 + (2 v0 e^(-Psi/a))^2) at v = 0, in log space
        lslope = math.log(a) - LN2 - math.log(p[I_RS_V0]) + psi / a
        return 0.0, math.exp(min(lslope, 700.0)), 0.0, 0.0
    av = abs(v)
    sv = 1.0 if v > 0.0 else -1.0
    lu = psi / a + math.log(av / (2.0 * p[I_RS_V0]))  # ln |u|
    if lu > 18.0:
        # asinh(u) = ln(2u) + 1 / (4 u^2) + ...: the rest is below 1e-16 relative
        r = math.exp(-2.0 * lu)
        mu = a * (LN2 + lu + 0.25 * r)
        q = 1.0 / math.sqrt(1.0 + r)  # u / sqrt(1 + u^2)
    else:
        u = math.exp(lu)
        mu = a * math.asinh(u)
        q = u / math.sqrt(1.0 + u * u)
    return sv * mu, a * q / av, sv * q * p1, sv * q * p2


# -- the tiers' right-hand sides and Jacobians, in scalars -------------------------------------
# quasistatic: y = (x1, th1, th2, W, D), x1 = x - x_lp (m); the tip's force balance F_l = mu F_n
#   gives its speed; F_n is the operating point's and F_l = -k x1, or (``sprung``) both come
#   from the leaf springs, pressed against a rigid surface by the piezo (no indentation)
# inertial:    y = (x1, x2, th1, th2, W, D), x2 = x_dot - v_s, m x2' = -k x1 - mu F_n
@kernel
def spring_forces(t, x1, p, sprung):
    """``(F_n, F_l, dF_n/dx1, dF_l/dx1, dF_n/dt, dF_l/dt)`` (N, N/m, N/s) on the tip."""
    if not sprung:
        return p[I_FN], -p[I_KL] * x1, 0.0, -p[I_KL], 0.0, 0.0
    ud = p[I_UDOT]
    dz = p[I_U0] + ud * (t - p[I_TA])
    fn = p[I_KNN] * dz - p[I_KNL] * x1
    fl = p[I_KLN] * dz - p[I_KLL] * x1
    return fn, fl, -p[I_KNL], -p[I_KLL], p[I_KNN] * ud, p[I_KLN] * ud


#: the smallest normal force the quasistatic tier divides by (N): far below the LFA's range
FN_FLOOR = 1e-12


@kernel
def _friction_of_springs(t, x1, p, sprung):
    """``(mu, dmu/dx1, dmu/dt, F_n, F_l)`` of the tip's force balance ``mu = F_l / F_n``."""
    fn, fl, fnx, flx, fnt, flt = spring_forces(t, x1, p, sprung)
    if fn > FN_FLOOR:
        mu = fl / fn
        return mu, (flx - mu * fnx) / fn, (flt - mu * fnt) / fn, fn, fl
    return 0.0, 0.0, 0.0, fn, fl  # not pressed: the tip keeps its place


@kernel
def quasistatic_rates(t, x1, th1, th2, p, sprung):
    """``(x1', th1', th2', W', D')`` without inertia; the friction's work is ``F_l x_dot``."""
    code = p[I_LAW]
    mu, _, _, fn, fl = _friction_of_springs(t, x1, p, sprung)
    v, _, _, _ = speed_for_friction(mu, th1, th2, p)
    g1, _, _ = evolution(v, th1, p[I_RS_DC], code)
    g2, _, _ = evolution(v, th2, p[I_RS_DC2], code)
    w = fl * p[I_VS]
    if sprung:
        w += fn * p[I_UDOT]
    return v - p[I_VS], g1, g2, w, fl * v


@kernel
def quasistatic_jacobian(t, x1, th1, th2, p, sprung, out):
    """The Jacobian of :func:`quasistatic_rates` into ``out`` (5 x 5, quadrature columns 0)."""
    code = p[I_LAW]
    mu, mux, _, fn, fl = _friction_of_springs(t, x1, p, sprung)
    _, _, fnx, flx, _, _ = spring_forces(t, x1, p, sprung)
    v, vm, v1, v2 = speed_for_friction(mu, th1, th2, p)
    vx = vm * mux
    _, gv1, gt1 = evolution(v, th1, p[I_RS_DC], code)
    _, gv2, gt2 = evolution(v, th2, p[I_RS_DC2], code)
    out[0, 0], out[0, 1], out[0, 2] = vx, v1, v2
    out[1, 0], out[1, 1], out[1, 2] = gv1 * vx, gv1 * v1 + gt1, gv1 * v2
    out[2, 0], out[2, 1], out[2, 2] = gv2 * vx, gv2 * v1, gv2 * v2 + gt2
    out[3, 0] = flx * p[I_VS] + (fnx * p[I_UDOT] if sprung else 0.0)
    out[4, 0], out[4, 1], out[4, 2] = flx * v + fl * vx, fl * v1, fl * v2


@kernel
def quasistatic_speeds(x1, th1, th2, p, sprung, t):
    """The speeds (m/s) of the tier without inertia along states ``(x1, th1, th2)`` at times ``t``."""
    out = np.empty(x1.size)
    for i in range(x1.size):
        mu, _, _, _, _ = _friction_of_springs(t[i], x1[i], p, sprung)
        out[i], _, _, _ = speed_for_friction(mu, th1[i], th2[i], p)
    return out


@kernel
def quasistatic_time_derivative(t, x1, th1, th2, p):
    """``df/dt`` at fixed state under the leaf springs (the piezo moves): all five rates."""
    code = p[I_LAW]
    mu, _, mut, fn, fl = _friction_of_springs(t, x1, p, True)
    _, _, _, _, fnt, flt = spring_forces(t, x1, p, True)
    v, vm, _, _ = speed_for_friction(mu, th1, th2, p)
    vt = vm * mut
    _, gv1, _ = evolution(v, th1, p[I_RS_DC], code)
    _, gv2, _ = evolution(v, th2, p[I_RS_DC2], code)
    return vt, gv1 * vt, gv2 * vt, flt * p[I_VS] + fnt * p[I_UDOT], flt * v + fl * vt


@kernel
def inertial_rates(x1, x2, th1, th2, p):
    """``(x1', x2', th1', th2', W', D')`` with inertia, the regularised law."""
    code = p[I_LAW]
    v = x2 + p[I_VS]
    fn = p[I_FN]
    fl = -p[I_KL] * x1
    mu, _, _, _ = friction_regularised(v, th1, th2, p)
    g1, _, _ = evolution(v, th1, p[I_RS_DC], code)
    g2, _, _ = evolution(v, th2, p[I_RS_DC2], code)
    ff = mu * fn
    return x2, (fl - ff) / p[I_M], g1, g2, fl * p[I_VS], ff * v


@kernel
def inertial_jacobian(x1, x2, th1, th2, p, out):
    """The Jacobian of :func:`inertial_rates` into ``out`` (6 x 6, quadrature columns 0)."""
    code = p[I_LAW]
    m = p[I_M]
    k = p[I_KL]
    fn = p[I_FN]
    v = x2 + p[I_VS]
    mu, mv, m1, m2 = friction_regularised(v, th1, th2, p)
    _, gv1, gt1 = evolution(v, th1, p[I_RS_DC], code)
    _, gv2, gt2 = evolution(v, th2, p[I_RS_DC2], code)
    out[0, 1] = 1.0
    out[1, 0], out[1, 1] = -k / m, -fn * mv / m
    out[1, 2], out[1, 3] = -fn * m1 / m, -fn * m2 / m
    out[2, 1], out[2, 2] = gv1, gt1
    out[3, 1], out[3, 3] = gv2, gt2
    out[4, 0] = -k * p[I_VS]
    out[5, 1], out[5, 2], out[5, 3] = fn * (mv * v + mu), fn * m1 * v, fn * m2 * v


# -- numpy closed forms ------------------------------------------------------------------------
def steady_state(params, speed):
    """Steady sliding at ``speed`` (m/s): ``(mu_ss, theta1_ss, theta2_ss)`` (1, s, s)."""
    v = np.asarray(speed, dtype=float)
    mu = params.mu0 + (params.a - params.b - params.b2) * np.log(v / params.v_ref)
    return mu, params.d_c / v, params.d_c2 / v


def critical_stiffness(params, normal_force):
    """``k_c`` (N/m) of the spring-slider without inertia: steady sliding is stable above it.

    One state variable of a classical law: ``F_n (b - a) / D_c`` (0 where ``b <= a``: always
    stable), for either (they agree to first order about steady sliding).  Two, or another
    evolution law: the root in ``k`` of the Hurwitz condition of the linearised system
    (:func:`linear_matrix`, from the law's own partials), found by bisection.
    """
    fn = float(normal_force)
    if params.b2 == 0.0 and params.law in CLASSICAL:
        return max(fn * (params.b - params.a) / params.d_c, 0.0)

    # the margin falls with k; bracket its zero between 0 and a stiffness where it is stable
    def growth(k):
        return float(np.max(np.linalg.eigvals(linear_matrix(params, fn, k, 1.0, 0.0)).real))

    hi = fn * (params.b + params.b2) / min(params.d_c, params.d_c2) * 10.0 + 1e-300
    if growth(1e-12 * hi) <= 0.0:
        return 0.0
    lo = 1e-12 * hi
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if growth(mid) > 0.0:
            lo = mid
        else:
            hi = mid
        if hi / lo - 1.0 < 1e-13:
            break
    return hi


def _log_partials(v, dc, code):
    """``(d ln theta'/d ln v, d ln theta'/d ln theta)`` (1/s) of an evolution law at steady
    sliding at ``v``, ``theta_ss = dc / v``: from the kernel's partials."""
    th = dc / v
    _, d_v, d_th = evolution(v, th, dc, code)
    return d_v * v / th, d_th


def linear_matrix(params, normal_force, stiffness, speed, mass=0.0):
    """The Jacobian of the spring-slider about steady sliding at ``speed`` (m/s).

    Variables ``(mu, ln theta1, ln theta2)`` without inertia (``mass = 0``), and
    ``(ln v, mu_spring, ln theta1, ln theta2)`` with it; eigenvalues in 1/s.  Both classical
    laws linearise to ``d ln theta / dt = -(v / D_c) (ln v - ln v_ss + ln theta - ln theta_ss)``;
    another evolution law by its kernel's partials at ``theta_ss = D_c / v``.
    """
    v = float(speed)
    a, b, b2 = params.a, params.b, params.b2
    kf = stiffness / normal_force  # 1/m
    if params.law in CLASSICAL:
        # both linearise to d ln theta / dt = -(v / D_c) (d ln v + d ln theta)
        e1 = v / params.d_c
        e2 = v / params.d_c2
        c1v, c1t, c2v, c2t = -e1, -e1, -e2, -e2
    else:
        # the law's own partials at steady state (theta_ss = D_c / v): d ln theta'/d ln v and
        # d ln theta'/d ln theta
        code = CODES[params.law]
        (c1v, c1t), (c2v, c2t) = (_log_partials(v, dc, code) for dc in (params.d_c, params.d_c2))
    if mass == 0.0:
        # mu' = kf (v_s - v), v = v_ss exp((mu - mu_ss - b dth1 - b2 dth2) / a)
        # d mu'/d mu = -kf v / a; d mu'/d lth_i = kf v b_i / a
        # d lth_i'/d mu = c_iv / a; d lth_i'/d lth_j = c_it delta_ij - c_iv b_j / a
        if params.law in CLASSICAL:
            return np.array(
                [
                    [-kf * v / a, kf * v * b / a, kf * v * b2 / a],
                    [-e1 / a, -e1 * (1.0 - b / a), e1 * b2 / a],
                    [-e2 / a, e2 * b / a, -e2 * (1.0 - b2 / a)],
                ]
            )
        return np.array(
            [
                [-kf * v / a, kf * v * b / a, kf * v * b2 / a],
                [c1v / a, c1t - c1v * b / a, -c1v * b2 / a],
                [c2v / a, -c2v * b / a, c2t - c2v * b2 / a],
            ]
        )
    # m v' = k (x_lp - x) - F_n mu(v, theta): about steady state, with s = k (x_lp - x) / F_n,
    # d ln v/dt = (F_n / (m v)) (s - mu), mu = mu_ss + a dlnv + b dlth1 + b2 dlth2,
    # s' = kf (v_s - v) = -kf v dlnv, lth_i' = -e_i (dlnv + dlth_i)
    g = normal_force / (mass * v)
    return np.array(
        [
            [-g * a, g, -g * b, -g * b2],
            [-kf * v, 0.0, 0.0, 0.0],
            [c1v, 0.0, c1t, 0.0],
            [c2v, 0.0, 0.0, c2t],
        ]
    )


def stability(params, normal_force, stiffness, speed, mass=0.0):
    """``(stable, eigenvalues)`` of steady sliding (1/s); ``b2 = 0`` drops the second state."""
    J = linear_matrix(params, normal_force, stiffness, speed, mass)
    if params.b2 == 0.0:
        keep = [0, 1] if mass == 0.0 else [0, 1, 2]
        J = J[np.ix_(keep, keep)]
    lam = np.linalg.eigvals(J)
    return bool(np.all(lam.real < 0.0)), lam


__all__ = [
    "AGING",
    "SLIP",
    "CODES",
    "is_rate_state",
    "evolution",
    "state_sum",
    "speed_for_friction",
    "friction_regularised",
    "steady_state",
    "critical_stiffness",
    "linear_matrix",
    "stability",
    "quasistatic_rates",
    "quasistatic_jacobian",
    "spring_forces",
    "inertial_rates",
    "inertial_jacobian",
    "quasistatic_time_derivative",
    "quasistatic_speeds",
]
