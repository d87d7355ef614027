"""The tiers behind one compiled interface, with the energy quadratures appended.

A tier's state ``y`` of size ``n`` (4, 3 or 2) is augmented by two
quadratures that integrate the power balance of Eqs. (2)-(3):

* ``W``: work done by the drive, ``W' = F_l v_s`` (J);
* ``D``: energy dissipated in the substrate, ``D' = F_f x_dot`` (J).

so that ``W - D - (change of spring and kinetic energy)`` is a residual that
measures the integration error on every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..physics import rate_state as rs
from ..physics.contact import friction_area_k, friction_area_slope_k
from ..physics.material import branch_speed, stress, stress_slope, yield_stress
from ..physics.parameters import (
    I_KL,
    I_KLL,
    I_KLN,
    I_KNL,
    I_KNN,
    I_M,
    I_TA,
    I_U0,
    I_UDOT,
    I_VS,
)
from ..physics.systems import (
    Z_FLOOR,
    depth_rate,
    depth_rate_at,
    full_jac,
    full_rates,
    quasistatic_jac,
    quasistatic_speed,
    reduced_jac,
    reduced_rates,
    sprung_forces,
    sprung_jacobian,
    sprung_rates,
    sprung_time_derivative,
)

FULL = 0
REDUCED = 1
QUASISTATIC = 2
SPRUNG = 3  # the reduced tier loaded through the leaf springs (the instrument's)
# the classical rate-and-state contact (lfa_sim.physics.rate_state): without inertia, with it,
# and without it under the leaf springs (the instrument's)
RS_QUASISTATIC = 4
RS_INERTIAL = 5
RS_SPRUNG = 6


@dataclass(frozen=True)
class Tier:
    """One tier of the contact's model: its name (as ``simulate --model`` and ``explain`` say
    it), its code (what :func:`rhs` and :func:`jac` dispatch on), the columns of its state
    (SI: ``x1`` the spring's extension, m; ``x2`` the tip's speed relative to the stage, m/s;
    ``z`` the depth, m; ``zd`` its rate, m/s; ``theta1``, ``theta2`` the state variables, s)
    and its family (the ploughing film's, or rate-and-state)."""

    name: str
    code: int
    columns: tuple[str, ...]
    rate_state: bool = False

    @property
    def size(self) -> int:
        return len(self.columns)


#: every tier, declared once: the codes, the sizes and the dicts below come from here
TIERS = (
    Tier("full", FULL, ("x1", "x2", "z", "zd")),
    Tier("reduced", REDUCED, ("x1", "x2", "z")),
    Tier("quasistatic", QUASISTATIC, ("x1", "z")),
    Tier("sprung", SPRUNG, ("x1", "x2", "z")),
    Tier("quasistatic", RS_QUASISTATIC, ("x1", "theta1", "theta2"), rate_state=True),
    Tier("inertial", RS_INERTIAL, ("x1", "x2", "theta1", "theta2"), rate_state=True),
    Tier("sprung", RS_SPRUNG, ("x1", "theta1", "theta2"), rate_state=True),
)
assert [t.code for t in TIERS] == list(range(len(TIERS))), "a tier's code is its place in TIERS"
TIER_CODES = {t.name: t.code for t in TIERS if not t.rate_state}
RATE_STATE_TIERS = {t.name: t.code for t in TIERS if t.rate_state}
SIZE = tuple(t.size for t in TIERS)


def column(code: int, name: str) -> int:
    """Where the tier ``code`` keeps the column ``name`` of its state (KeyError if it has none):
    column 2 is the depth of a ploughing tier and the second state variable of a rate-and-state
    one."""
    cols = TIERS[code].columns
    if name not in cols:
        raise KeyError(f"the {TIERS[code].name} tier has no column {name!r}: it has {', '.join(cols)}")
    return cols.index(name)


# Modes of the quasistatic tier with the Bingham law (events switch them).
MODE_AUTO = 2  # speed from the law's inverse, whatever it is
MODE_STICK = 0
MODE_FORWARD = 1
MODE_BACKWARD = -1

jit = njit(cache=True, nogil=True, error_model="numpy")
jit_inline = njit(nogil=True, error_model="numpy", inline="always")  # the tick loop's hot path


@jit
def inertia_time(v, z, p):
    """Relaxation time of the sliding speed at ``(v, z)``: ``m / (A dsigma/dv)`` (s).

    Tiny where the regularised law is steep (``|v|`` near ``v_c``): there the
    speed sits on its slow manifold and inertia can be dropped exactly.
    """
    a = friction_area_k(z, p) if z > Z_FLOOR else 0.0
    s = stress_slope(v, p)
    if a <= 0.0 or s <= 0.0:
        return np.inf
    return p[I_M] / (a * s)


@jit
def qs_speed_mode(x1, z, p, mode):
    """Quasistatic sliding speed in a given mode (the slip branches unclipped)."""
    if mode == MODE_AUTO:
        return quasistatic_speed(x1, z, p)
    if mode == MODE_STICK or z <= Z_FLOOR:
        return 0.0 if z > Z_FLOOR else p[I_VS]
    s = -p[I_KL] * x1 / friction_area_k(z, p)
    return branch_speed(s, p, 1 if mode == MODE_FORWARD else -1)


@jit
def quasistatic_speeds(x1, z, p):
    """Sliding speeds of the quasistatic tier along a trajectory (m/s)."""
    out = np.empty(x1.size)
    v = -1.0
    for i in range(x1.size):
        v = quasistatic_speed(x1[i], z[i], p, v)
        out[i] = v
    return out


#: speeds on the slow manifold are interpolated linearly where that is within this fraction of
#: the speed's absolute tolerance (checked at the midpoint of every interval filled)
SPEED_TOL = 1e-3
_MAX_DEPTH = 64


@jit
def interpolated_speeds(x1, z, out, offset, p, tol):
    """``out[k] = v(x1[k], z[k]) - offset`` along a trajectory without inertia; returns min ``|v|``.

    ``v`` is the law's inverse of the force balance (:func:`quasistatic_speed`): exact at the
    ends and at midpoints, halving each interval until its midpoint's speed is within ``tol``
    (m/s) of the straight line between its ends; the samples of an interval that passes are
    filled from that line.  Where the speed hardly changes (a long stick) 10^5 samples take a
    few dozen inversions instead of 10^5; where it does, every sample is exact.
    """
    n = x1.size
    if n == 0:
        return math.inf
    v0 = quasistatic_speed(x1[0], z[0], p, -1.0)
    out[0] = v0 - offset
    vmin = abs(v0)
    if n > 1:
        v1 = quasistatic_speed(x1[n - 1], z[n - 1], p, v0)
        out[n - 1] = v1 - offset
        vmin = min(vmin, abs(v1))
    st_lo = np.empty(_MAX_DEPTH, np.int64)
    st_hi = np.empty(_MAX_DEPTH, np.int64)
    st_lo[0] = 0
    st_hi[0] = n - 1
    top = 1
    while top > 0:
        top -= 1
        lo = st_lo[top]
        hi = st_hi[top]
        if hi - lo <= 1:
            continue
        vlo = out[lo] + offset
        vhi = out[hi] + offset
        mid = (lo + hi) // 2
        vm = quasistatic_speed(x1[mid], z[mid], p, vlo)
        out[mid] = vm - offset
        vmin = min(vmin, abs(vm))
        w = (mid - lo) / (hi - lo)
        if abs(vm - (vlo + w * (vhi - vlo))) <= tol or top + 2 > _MAX_DEPTH:
            if not (vlo * vm > 0.0 and vm * vhi > 0.0):
                vmin = 0.0  # the line crosses zero
            dl = (vm - vlo) / (mid - lo)
            for k in range(lo + 1, mid):
                out[k] = vlo + (k - lo) * dl - offset
            dh = (vhi - vm) / (hi - mid)
            for k in range(mid + 1, hi):
                out[k] = vm + (k - mid) * dh - offset
        else:
            st_lo[top] = lo
            st_hi[top] = mid
            st_lo[top + 1] = mid
            st_hi[top + 1] = hi
            top += 2
    return vmin


@jit
def extremes(y_out, iz, vs, has_speed):
    """``(min |x_dot|, max z)`` over a block of states on the grid; x_dot = y[:, 1] + vs."""
    vmin = np.inf
    zmax = -np.inf
    for k in range(y_out.shape[0]):
        if has_speed:
            a = abs(y_out[k, 1] + vs)
            if a < vmin:
                vmin = a
        if y_out[k, iz] > zmax:
            zmax = y_out[k, iz]
    return vmin, zmax


# -- the right-hand side and the Jacobian of each tier, augmented (state + W + D): inlined into
# rhs and jac (as their branches were) and into the one-tier rhs_of and jac_of -----------------
@jit_inline
def _rhs_full(mode, t, y, p, out):
    out[0], out[1], out[2], out[3], out[4], out[5] = full_rates(y[0], y[1], y[2], y[3], p)


@jit_inline
def _rhs_reduced(mode, t, y, p, out):
    out[0], out[1], out[2], out[3], out[4] = reduced_rates(y[0], y[1], y[2], p)


@jit_inline
def _rhs_sprung(mode, t, y, p, out):
    out[0], out[1], out[2], out[3], out[4] = sprung_f(t, y[0], y[1], y[2], p)


@jit_inline
def _rhs_rs_quasistatic(mode, t, y, p, out):
    out[0], out[1], out[2], out[3], out[4] = rs.quasistatic_rates(t, y[0], y[1], y[2], p, False)


@jit_inline
def _rhs_rs_sprung(mode, t, y, p, out):
    out[0], out[1], out[2], out[3], out[4] = rs.quasistatic_rates(t, y[0], y[1], y[2], p, True)


@jit_inline
def _rhs_rs_inertial(mode, t, y, p, out):
    out[0], out[1], out[2], out[3], out[4], out[5] = rs.inertial_rates(y[0], y[1], y[2], y[3], p)


@jit
def quasistatic_rhs(mode, y, p, out):
    """The quasistatic tier's right-hand side (DOPRI5 calls it alone: it compiles no other
    tier's kernels)."""
    vs = p[I_VS]
    v = qs_speed_mode(y[0], y[1], p, mode)
    out[0] = v - vs
    out[1] = depth_rate(v, y[1], p)
    out[2] = -p[I_KL] * y[0] * vs
    out[3] = -p[I_KL] * y[0] * v  # F_f x_dot = F_l x_dot by the force balance


@jit_inline
def _rhs_quasistatic(mode, t, y, p, out):
    quasistatic_rhs(mode, y, p, out)


@jit_inline
def _zero(out):
    n = out.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0


@jit_inline
def _jac_sprung(mode, t, y, p, out):
    _zero(out)
    j10, j11, j12, j20, j21, j22, w0, w2, d0, d1, d2 = sprung_jacobian_augmented(t, y[0], y[1], y[2], p)
    out[0, 1] = 1.0
    out[1, 0], out[1, 1], out[1, 2] = j10, j11, j12
    out[2, 0], out[2, 1], out[2, 2] = j20, j21, j22
    out[3, 0], out[3, 2] = w0, w2
    out[4, 0], out[4, 1], out[4, 2] = d0, d1, d2


@jit_inline
def _jac_rs_quasistatic(mode, t, y, p, out):
    _zero(out)
    rs.quasistatic_jacobian(t, y[0], y[1], y[2], p, False, out)


@jit_inline
def _jac_rs_sprung(mode, t, y, p, out):
    _zero(out)
    rs.quasistatic_jacobian(t, y[0], y[1], y[2], p, True, out)


@jit_inline
def _jac_rs_inertial(mode, t, y, p, out):
    _zero(out)
    rs.inertial_jacobian(y[0], y[1], y[2], y[3], p, out)


@jit_inline
def _jac_quadrature_rows(k, y, p, out):
    """The W and D rows of the full and reduced tiers (rows ``k``, ``k + 1``)."""
    vs = p[I_VS]
    v = y[1] + vs
    z = y[2]
    area = friction_area_k(z, p)
    out[k, 0] = -p[I_KL] * vs
    out[k + 1, 1] = (stress_slope(v, p) * v + stress(v, p)) * area
    out[k + 1, 2] = stress(v, p) * v * friction_area_slope_k(z, p)


@jit_inline
def _jac_full(mode, t, y, p, out):
    _zero(out)
    full_jac(t, y, p, out[:4, :4])
    _jac_quadrature_rows(4, y, p, out)


@jit_inline
def _jac_reduced(mode, t, y, p, out):
    _zero(out)
    reduced_jac(t, y, p, out[:3, :3])
    _jac_quadrature_rows(3, y, p, out)


@jit_inline
def _jac_quasistatic(mode, t, y, p, out):
    _zero(out)
    quasistatic_jac(t, y, p, out[:2, :2])
    out[2, 0] = -p[I_KL] * p[I_VS]
    # d(F_l v)/dy = v dF_l/dy + F_l dv/dy, with dv/dy = row 0 of the Jacobian
    v = quasistatic_speed(y[0], y[1], p)
    fl = -p[I_KL] * y[0]
    out[3, 0] = -p[I_KL] * v + fl * out[0, 0]
    out[3, 1] = fl * out[0, 1]


@jit
def rhs(tier, mode, t, y, p, out):
    """Right-hand side of the augmented system (state + W + D) of ``tier``."""
    if tier == FULL:
        _rhs_full(mode, t, y, p, out)
    elif tier == REDUCED:
        _rhs_reduced(mode, t, y, p, out)
    elif tier == SPRUNG:
        _rhs_sprung(mode, t, y, p, out)
    elif tier == RS_QUASISTATIC:
        _rhs_rs_quasistatic(mode, t, y, p, out)
    elif tier == RS_SPRUNG:
        _rhs_rs_sprung(mode, t, y, p, out)
    elif tier == RS_INERTIAL:
        _rhs_rs_inertial(mode, t, y, p, out)
    else:
        _rhs_quasistatic(mode, t, y, p, out)


@jit
def jac(tier, mode, t, y, p, out):
    """Jacobian of the augmented system of ``tier``; quadrature columns are zero."""
    if tier == SPRUNG:
        _jac_sprung(mode, t, y, p, out)
    elif tier == RS_QUASISTATIC:
        _jac_rs_quasistatic(mode, t, y, p, out)
    elif tier == RS_SPRUNG:
        _jac_rs_sprung(mode, t, y, p, out)
    elif tier == RS_INERTIAL:
        _jac_rs_inertial(mode, t, y, p, out)
    elif tier == FULL:
        _jac_full(mode, t, y, p, out)
    elif tier == REDUCED:
        _jac_reduced(mode, t, y, p, out)
    else:
        _jac_quasistatic(mode, t, y, p, out)


# the same, compiled for one tier only where the tier is a constant when the caller compiles
# (Radau on the reduced tier in the hybrid, or called from Python with literally(tier)):
# a first ``simulate`` then builds the kernels of the tiers it runs, not of all seven
_RHS = {
    FULL: _rhs_full, REDUCED: _rhs_reduced, SPRUNG: _rhs_sprung, RS_QUASISTATIC: _rhs_rs_quasistatic,
    RS_SPRUNG: _rhs_rs_sprung, RS_INERTIAL: _rhs_rs_inertial, QUASISTATIC: _rhs_quasistatic,
}  # fmt: skip
_JAC = {
    FULL: _jac_full, REDUCED: _jac_reduced, SPRUNG: _jac_sprung, RS_QUASISTATIC: _jac_rs_quasistatic,
    RS_SPRUNG: _jac_rs_sprung, RS_INERTIAL: _jac_rs_inertial, QUASISTATIC: _jac_quasistatic,
}  # fmt: skip


def rhs_of(tier, mode, t, y, p, out):
    """:func:`rhs`; in compiled code, of ``tier``'s kernels only when ``tier`` is a constant."""
    rhs(tier, mode, t, y, p, out)


def jac_of(tier, mode, t, y, p, out):
    """:func:`jac`; in compiled code, of ``tier``'s kernels only when ``tier`` is a constant."""
    jac(tier, mode, t, y, p, out)


def _one_tier(table, generic):
    def typer(tier, mode, t, y, p, out):
        f = table.get(tier.literal_value) if isinstance(tier, types.IntegerLiteral) else None
        if f is None:

            def every_tier(tier, mode, t, y, p, out):
                generic(tier, mode, t, y, p, out)

            return every_tier

        def one_tier(tier, mode, t, y, p, out):
            f(mode, t, y, p, out)

        return one_tier

    return typer


overload(rhs_of, prefer_literal=True)(_one_tier(_RHS, rhs))
overload(jac_of, prefer_literal=True)(_one_tier(_JAC, jac))


# -- the sprung tier with its quadratures, in scalars: the one source for the array
# kernels above and for the tick-loop stepper (numerics.sprung_ros2)
@jit_inline
def sprung_f(t, x1, x2, z, p):
    """``(x1', x2', z', W', D')``: work of the drive and the piezo, dissipation by sliding
    and by indentation."""
    dx1, dx2, zd, fn, fl, ff = sprung_rates(t, x1, x2, z, p)
    v = x2 + p[I_VS]
    return dx1, dx2, zd, drive_power(fn, fl, p), ff * v + fn * zd


@jit_inline
def drive_power(fn, fl, p):
    """``W'``: the power the stage drive and the piezo put into the unit under the forces
    ``(F_n, F_l)`` (W)."""
    return fl * p[I_VS] + fn * p[I_UDOT]


@jit_inline
def sprung_jacobian_augmented(t, x1, x2, z, p):
    """The physical nonzeros ``J10 J11 J12 J20 J21 J22`` and the quadrature rows
    ``dW'/dx1, dW'/dz, dD'/dx1, dD'/dx2, dD'/dz``."""
    j10, j11, j12, j20, j21, j22 = sprung_jacobian(t, x1, x2, z, p)
    v = x2 + p[I_VS]
    vs = p[I_VS]
    ud = p[I_UDOT]
    fn, _ = sprung_forces(t, x1, z, p)
    zd = depth_rate_at(v, z, fn, p)
    area = friction_area_k(z, p)
    s = stress(v, p)
    w0 = -p[I_KLL] * vs - p[I_KNL] * ud
    w2 = -p[I_KLN] * vs - p[I_KNN] * ud
    d0 = -p[I_KNL] * zd + fn * j20
    d1 = (stress_slope(v, p) * v + s) * area + fn * j21
    d2 = s * v * friction_area_slope_k(z, p) - p[I_KNN] * zd + fn * j22
    return j10, j11, j12, j20, j21, j22, w0, w2, d0, d1, d2


@jit_inline
def sprung_ft(t, z, zd, fn, p):
    """``df/dt`` at fixed state (the piezo moves) of ``(x2', z', W', D')``; ``x1'`` has none."""
    ud = p[I_UDOT]
    f1, f2 = sprung_time_derivative(z, p)
    return f1, f2, p[I_KLN] * ud * p[I_VS] + p[I_KNN] * ud * ud, p[I_KNN] * ud * zd + fn * f2


@jit
def sprung_energy(t, y, p):
    """Energy in the unit (symmetric part of K) plus kinetic energy, at time ``t`` (J)."""
    dz = p[I_U0] + p[I_UDOT] * (t - p[I_TA]) - y[2]
    dx = -y[0]
    knl = 0.5 * (p[I_KNL] + p[I_KLN])
    v = y[1] + p[I_VS]
    return 0.5 * p[I_KNN] * dz * dz + knl * dz * dx + 0.5 * p[I_KLL] * dx * dx + 0.5 * p[I_M] * v * v


@jit
def mechanical_energy(tier, y, p):
    """Spring plus kinetic energy of the x motion (J)."""
    e = 0.5 * p[I_KL] * y[0] * y[0]
    if tier == FULL or tier == REDUCED or tier == SPRUNG or tier == RS_INERTIAL:
        v = y[1] + p[I_VS]
        e += 0.5 * p[I_M] * v * v
    return e


@jit
def stick_margin(y, p):
    """``|F_l| - sigma_yield (A_rx + c A_rz)``: positive when stick must end (N)."""
    return abs(p[I_KL] * y[0]) - yield_stress(p) * friction_area_k(y[1], p)


@jit
def slip_speed_signed(y, p, mode):
    """Slip speed along the mode's direction; crossing zero ends the slip (m/s)."""
    v = qs_speed_mode(y[0], y[1], p, mode)
    return v if mode == MODE_FORWARD else -v
