"""Contact geometry of a rigid paraboloid tip in a soft film (Eqs. 10-13, 22).

All functions are SI and broadcast over numpy arrays.  ``z`` is the
penetration depth, positive into the film; ``z <= 0`` means no contact and
gives zero areas.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .parameters import I_C, I_R, I_SQRT_2R


def hertz_depth(normal_force, R, E_star):
    """Elastic (Hertz) penetration depth of a paraboloid, Eq. (10) (m).

    ``z = R^(-1/3) (3 F_n / 4 E*)^(2/3)``; the paper prints ``pi R^(1/3)``,
    a misprint (``z = a^2 / R`` with ``a^3 = 3 F_n R / 4 E*``).
    """
    return np.cbrt(1.0 / R) * (3.0 * normal_force / (4.0 * E_star)) ** (2.0 / 3.0)


def hertz_area(normal_force, R, E_star):
    """Projected Hertz contact area ``A_rz = pi a^2``, Eq. (10) (m^2)."""
    return np.pi * (3.0 * normal_force * R / (4.0 * E_star)) ** (2.0 / 3.0)


def plastic_depth(normal_force, R, sigma0):
    """Depth of a rigid-plastic indentation, Eq. (12): ``F_n / (2 pi R sigma0)`` (m)."""
    return normal_force / (2.0 * np.pi * R * sigma0)


def normal_area(z, R):
    """``A_rz = 2 pi R z``, area projected along the surface normal, Eq. (22) (m^2)."""
    z = np.maximum(z, 0.0)
    return 2.0 * np.pi * R * z


def lateral_area(z, R):
    """``A_rx = (4/3) sqrt(2R) z^(3/2)``, area projected along the sliding direction (m^2)."""
    z = np.maximum(z, 0.0)
    return (4.0 / 3.0) * np.sqrt(2.0 * R) * z**1.5


def friction_area(z, R, c):
    """``A_rx + c A_rz``: the area the ploughing stress acts on, Eq. (16) with
    ``tau_eff = c sigma_x`` (m^2)."""
    return lateral_area(z, R) + c * normal_area(z, R)


@kernel
def friction_area_k(z, p):
    """Scalar kernel of :func:`friction_area` (m^2); 0 out of contact."""
    if z <= 0.0:
        return 0.0
    R = p[I_R]
    return (4.0 / 3.0) * p[I_SQRT_2R] * z * math.sqrt(z) + p[I_C] * 2.0 * math.pi * R * z


@kernel
def friction_area_slope_k(z, p):
    """``d(A_rx + c A_rz)/dz`` (m); 0 out of contact."""
    if z <= 0.0:
        return 0.0
    R = p[I_R]
    return 2.0 * p[I_SQRT_2R] * math.sqrt(z) + p[I_C] * 2.0 * math.pi * R
