"""Steady sliding in closed form, Eqs. (27)-(29).

Steady sliding is the critical point of Eq. (26) (and of Eq. 25, which has
the same one): ``x_dot = v_s``, ``z_dot = 0``, with the contact's law
(Bingham's, Eq. 23, by default; :data:`lfa_sim.physics.material.LAWS`).  The
depth of Eq. (27) does not depend on the law; the friction force and its
slope do.  Everything broadcasts over arrays of ``normal_force``,
``drive_speed`` and the fields of :class:`~lfa_sim.physics.parameters.Parameters`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import material
from .contact import friction_area, lateral_area, normal_area
from .parameters import Parameters


@dataclass(frozen=True)
class SteadyState:
    """Steady sliding at one or many operating points (arrays broadcast).

    Attributes
    ----------
    penetration_depth : ``x3^c`` of Eq. (27) (m).
    friction_force : ``F_f = -k_l x1^c`` of Eq. (28) (N).
    spring_extension : ``x1^c = -F_f / k_l`` (m).
    dF_dv : ``dF_f / dv_s`` of Eq. (29) (N s/m); negative is velocity weakening.
    stress : ploughing stress ``sigma_x(v_s)`` (Pa), ``sigma0 + eta v_s / L`` for Bingham.
    """

    penetration_depth: np.ndarray
    friction_force: np.ndarray
    spring_extension: np.ndarray
    dF_dv: np.ndarray
    stress: np.ndarray


def as_operands(normal_force, drive_speed):
    """``(F_n, v_s)`` as floats when both are scalars (one operating point: scalar arithmetic is
    ten times cheaper than on 0-d arrays), else as float arrays that broadcast."""
    if isinstance(normal_force, (float, int, np.floating, np.integer)) and isinstance(
        drive_speed, (float, int, np.floating, np.integer)
    ):
        return float(normal_force), float(drive_speed)
    return np.asarray(normal_force, dtype=float), np.asarray(drive_speed, dtype=float)


def steady_depth(p: Parameters, normal_force, drive_speed):
    """Eq. (27): ``x3^c = (F_n / 2 pi R + z0 eta v_s / L) / (sigma0 + eta v_s / L)`` (m)."""
    visc = p.eta * drive_speed / p.L
    return (normal_force / (2.0 * np.pi * p.R) + p.z0 * visc) / (p.sigma0 + visc)


def steady_state(p: Parameters, normal_force, drive_speed) -> SteadyState:
    """Steady sliding at drive speed ``v_s > 0`` under normal force ``F_n``.

    ``dF_f/dv_s = sigma' A + sigma A' dz/dv_s`` with ``dz/dv_s`` from Eq. (27);
    for the Bingham law it is Eq. (29) (:func:`dF_dv_eq29`).
    """
    normal_force, drive_speed = as_operands(normal_force, drive_speed)
    law = material.law(p.law)
    z = steady_depth(p, normal_force, drive_speed)
    s = law.stress(p, drive_speed)
    area = friction_area(z, p.R, p.c)
    force = s * area
    visc = p.eta * drive_speed / p.L
    dz_dv = (p.eta / p.L) * (p.z0 - z) / (p.sigma0 + visc)
    area_slope = 2.0 * np.sqrt(2.0 * p.R) * np.sqrt(z) + p.c * 2.0 * np.pi * p.R
    dF_dv = law.slope(p, drive_speed) * area + s * area_slope * dz_dv
    return SteadyState(
        penetration_depth=z,
        friction_force=force,
        spring_extension=-force / p.k_l,
        dF_dv=dF_dv,
        stress=s,
    )


def dF_dv_eq29(p: Parameters, normal_force, drive_speed):
    """Eq. (29) for the Bingham law, written with ``N/S = x3^c``, for cross-checking (N s/m)."""
    z = steady_depth(p, normal_force, drive_speed)
    rate = p.eta / p.L
    root2R = np.sqrt(2.0 * p.R)
    return (
        2.0 * np.pi * p.R * p.c * p.z0 * rate
        + 2.0 * root2R * p.z0 * rate * np.sqrt(z)
        - (2.0 / 3.0) * root2R * rate * z**1.5
    )


def friction_force_eq28(p: Parameters, normal_force, drive_speed):
    """Eq. (28) as printed, for cross-checking :func:`steady_state` (N)."""
    visc = p.eta * drive_speed / p.L
    n = normal_force / (2.0 * np.pi * p.R) + p.z0 * visc
    return (4.0 / 3.0) * np.sqrt(2.0 * p.R) * n**1.5 / np.sqrt(p.sigma0 + visc) + p.c * (
        normal_force + 2.0 * np.pi * p.R * p.z0 * visc
    )


__all__ = [
    "SteadyState",
    "steady_state",
    "steady_depth",
    "friction_force_eq28",
    "dF_dv_eq29",
    "lateral_area",
    "normal_area",
]
