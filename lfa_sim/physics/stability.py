"""Linear stability of steady sliding, the Jacobian of Eq. (26), and stability maps.

The printed Jacobian, Eq. (30), is scrambled; here it is derived from
Eq. (26) with the contact's law (Bingham's, Eq. 23, by default), at the
critical point of Eq. (27).
With ``J = [[0, 1, 0], [a21, a22, a23], [0, a32, a33]]`` the characteristic
polynomial is ``l^3 + A l^2 + B l + C`` with

    A = -(a22 + a33),  B = a22 a33 - a23 a32 - a21,  C = a21 a33.

``a21 = -k_l/m < 0`` and ``a33 < 0`` always, so ``A > 0`` and ``C > 0``, and by
Routh-Hurwitz steady sliding is stable exactly when ``A B - C > 0``.  That
margin is what maps and boundaries evaluate: one vectorised expression,
no eigen-solver, exact sign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import material
from .parameters import Parameters
from .steady import as_operands, steady_depth, steady_state

NORMAL_FORCE_RANGE = (400e-9, 150e-3)  # N, the LFA's proven range


def steady_jacobian(p: Parameters, normal_force, drive_speed) -> np.ndarray:
    """Jacobian of Eq. (26) at steady sliding, shape ``broadcast + (3, 3)`` (1/s, ...).

    Rows and columns are ``(x1, x2, x3)``.
    """
    normal_force, drive_speed = as_operands(normal_force, drive_speed)
    z = steady_depth(p, normal_force, drive_speed)
    law = material.law(p.law)
    rate = p.eta / p.L
    s = law.stress(p, drive_speed)
    root2R = np.sqrt(2.0 * p.R)
    area = (4.0 / 3.0) * root2R * z**1.5 + p.c * 2.0 * np.pi * p.R * z
    area_slope = 2.0 * root2R * np.sqrt(z) + p.c * 2.0 * np.pi * p.R
    shape = np.broadcast(z, p.k_l, p.m).shape
    J = np.zeros(shape + (3, 3))
    J[..., 0, 1] = 1.0
    J[..., 1, 0] = -p.k_l / p.m
    J[..., 1, 1] = -law.slope(p, drive_speed) * area / p.m
    J[..., 1, 2] = -s * area_slope / p.m
    J[..., 2, 1] = p.z0 / z - 1.0
    J[..., 2, 2] = -drive_speed * p.z0 / z**2 - normal_force / (2.0 * np.pi * p.R * rate * z**2)
    return J


def characteristic_coefficients(p: Parameters, normal_force, drive_speed):
    """``(A, B, C)`` of ``l^3 + A l^2 + B l + C`` at steady sliding."""
    return coefficients_of(steady_jacobian(p, normal_force, drive_speed))


def coefficients_of(J):
    """``(A, B, C)`` of the characteristic polynomial of a Jacobian of Eq. (26)'s shape."""
    a21, a22, a23 = J[..., 1, 0], J[..., 1, 1], J[..., 1, 2]
    a32, a33 = J[..., 2, 1], J[..., 2, 2]
    return -(a22 + a33), a22 * a33 - a23 * a32 - a21, a21 * a33


def margin_of(J):
    """The Hurwitz margin ``A B / C - 1`` of a Jacobian of Eq. (26)'s shape."""
    A, B, C = coefficients_of(J)
    return A * B / C - 1.0


def hurwitz_margin(p: Parameters, normal_force, drive_speed):
    """``A B / C - 1``: positive where steady sliding is linearly stable.

    Its sign is that of the Hurwitz determinant ``A B - C`` (``C > 0``
    always); dividing by the smooth positive ``C`` makes it dimensionless
    while keeping it smooth, so that contours interpolate well.
    """
    A, B, C = characteristic_coefficients(p, normal_force, drive_speed)
    return A * B / C - 1.0


def is_stable(p: Parameters, normal_force, drive_speed):
    """Boolean array: steady sliding linearly stable (all Re(lambda) < 0)."""
    return hurwitz_margin(p, normal_force, drive_speed) > 0.0


def eigenvalues(p: Parameters, normal_force, drive_speed) -> np.ndarray:
    """Eigenvalues of the steady-sliding Jacobian (1/s), sorted by real part, descending."""
    lam = np.linalg.eigvals(steady_jacobian(p, normal_force, drive_speed))
    order = np.argsort(-lam.real, axis=-1)
    return np.take_along_axis(lam, order, axis=-1)


@dataclass(frozen=True)
class StabilityMap:
    """Stability over a grid of drive speeds (columns) and normal forces (rows)."""

    drive_speed: np.ndarray  # (nv,) m/s
    normal_force: np.ndarray  # (nf,) N
    stable: np.ndarray  # (nf, nv) bool
    velocity_strengthening: np.ndarray  # (nf, nv) bool: dF_f/dv_s > 0
    dF_dv: np.ndarray  # (nf, nv) N s/m
    margin: np.ndarray  # (nf, nv) Hurwitz margin
    penetration_depth: np.ndarray  # (nf, nv) m
    in_domain: np.ndarray  # (nf, nv) bool: depth within film and tip radius


def stability_map(p: Parameters, drive_speed, normal_force) -> StabilityMap:
    """Evaluate stability on the grid ``normal_force x drive_speed`` (vectorised)."""
    v = np.asarray(drive_speed, dtype=float)
    f = np.asarray(normal_force, dtype=float)
    F, V = np.meshgrid(f, v, indexing="ij")
    st = steady_state(p, F, V)
    margin = hurwitz_margin(p, F, V)
    z = st.penetration_depth
    return StabilityMap(
        drive_speed=v,
        normal_force=f,
        stable=margin > 0.0,
        velocity_strengthening=st.dF_dv > 0.0,
        dF_dv=st.dF_dv,
        margin=margin,
        penetration_depth=z,
        in_domain=(z <= p.film_thickness) & (z <= p.R),
    )


def stability_boundary(
    p: Parameters,
    drive_speed,
    force_range=NORMAL_FORCE_RANGE,
    points: int = 4000,
    rtol: float = 1e-6,
):
    """Lowest normal force at which steady sliding is unstable, per drive speed.

    A log-spaced scan of ``points`` forces over ``force_range`` finds the first
    unstable force; bisection in log F on the sign of the Hurwitz margin
    refines it to relative ``rtol``.  An unstable window narrower than the
    scan spacing (``ln(Fmax/Fmin)/points``, 0.3 % by default) can be missed.

    Returns
    -------
    force : array (nv,) of N; NaN where steady sliding is stable over the
        whole range.
    at_lower_limit : array (nv,) bool; True where sliding is already unstable
        at the lower end of the range (the boundary lies below it).
    """
    v = np.atleast_1d(np.asarray(drive_speed, dtype=float))
    lo_f, hi_f = force_range
    grid = np.geomspace(lo_f, hi_f, points)
    margin = hurwitz_margin(p, grid[:, None], v[None, :])  # (points, nv)
    unstable = ~(margin > 0.0)
    any_unstable = unstable.any(axis=0)
    first = np.argmax(unstable, axis=0)
    force = np.full(v.shape, np.nan)
    at_lower = any_unstable & (first == 0)
    force[at_lower] = lo_f
    todo = any_unstable & (first > 0)
    if todo.any():
        idx = first[todo]
        lo = np.log(grid[idx - 1])  # stable
        hi = np.log(grid[idx])  # unstable
        vv = v[todo]
        n_iter = int(np.ceil(np.log2(max((hi - lo).max(), 1e-300) / rtol))) + 2
        for _ in range(max(n_iter, 1)):
            mid = 0.5 * (lo + hi)
            stab = hurwitz_margin(p, np.exp(mid), vv) > 0.0
            lo = np.where(stab, mid, lo)
            hi = np.where(stab, hi, mid)
        force[todo] = np.exp(hi)
    return force, at_lower
