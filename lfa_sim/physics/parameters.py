"""Model parameters of the ploughing contact, as plain data in SI units.

The container holds no validation: each field declares its unit, limits
and help (:func:`lfa_sim.quantity.quantity`), and values enter through
:mod:`lfa_sim.config.schema`, which checks them.  Fields may be floats or numpy arrays; every physics
function broadcasts over them, so a parameter family is one call.

The compiled kernels take the same numbers packed into a flat float64 vector
(:func:`kernel_vector`); the ``I_*`` constants name its slots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from ..quantity import quantity

#: the classical rate-and-state laws (their kernels: lfa_sim.physics.rate_state)
RATE_STATE_LAWS = ("aging", "slip")
#: the laws a contact may choose: the film's (lfa_sim.physics.material), then rate-and-state
LAW_CHOICES = ("bingham", "arctan") + RATE_STATE_LAWS
#: the film's laws (the rest are rate-and-state)
FILM_LAWS = tuple(c for c in LAW_CHOICES if c not in RATE_STATE_LAWS)

# Slots of the kernel parameter vector.
I_C = 0  # ratio tau_eff / sigma_x (1)
I_L = 1  # strain-rate length (m)
I_ETA = 2  # viscosity (Pa s)
I_SIGMA0 = 3  # yield stress (Pa)
I_M = 4  # moving mass (kg)
I_R = 5  # tip radius (m)
I_KL = 6  # lateral spring constant (N/m)
I_Z0 = 7  # minimum sliding depth, Eq. (13) (m)
I_VS = 8  # drive speed (m/s)
I_FN = 9  # normal force (N)
I_VC = 10  # crossover speed of the regularised Bingham law (m/s)
I_LAW = 11  # constitutive law code, see lfa_sim.physics.material
# the sprung tier (normal load through the leaf springs, see systems.sprung_rates)
I_KNN = 12  # dF_n / d(dz) (N/m)
I_KNL = 13  # dF_n / d(dx) (N/m)
I_KLN = 14  # dF_l / d(dz) (N/m)
I_KLL = 15  # dF_l / d(dx) (N/m)
I_U0 = 16  # piezo position at time I_TA, relative to the surface contact (m)
I_UDOT = 17  # its rate over the step (m/s)
I_TA = 18  # time of I_U0 (s)
# the classical rate-and-state contact (lfa_sim.physics.rate_state)
I_RS_MU0 = 19  # friction coefficient at the reference speed (1)
I_RS_A = 20  # direct effect a (1)
I_RS_B = 21  # evolution effect b of the first state variable (1)
I_RS_DC = 22  # its critical slip distance (m)
I_RS_B2 = 23  # b of the second state variable (1; 0: one state variable)
I_RS_DC2 = 24  # its critical slip distance (m)
I_RS_V0 = 25  # reference speed (m/s)
# quotients of the parameters above, which the kernels' right-hand sides would otherwise divide
# out at every evaluation (a division or a square root each, five to a right-hand side), each
# the same expression as it was in line, so that every result is the same to the bit
I_VISC = 26  # eta / L, the film's viscous stress per speed (Pa s/m)
I_FLUIDITY = 27  # L / eta (m/(Pa s))
I_ATAN_K = 28  # 0.5 pi / v_c, the arctan law's argument per speed (s/m)
I_SQRT_2R = 29  # sqrt(2 R) (m^0.5)
I_INV_2PIR = 30  # 1 / (2 pi R) (1/m)
I_INV_M = 31  # 1 / m (1/kg)
N_KERNEL = 32


@dataclass(frozen=True)
class Parameters:
    """Material, geometry and loading-spring parameters (Table I and extensions).

    Attributes
    ----------
    c : ratio of the effective shear stress to the ploughing stress,
        ``tau_eff = c * sigma_x`` (dimensionless).
    L : length converting sliding speed into strain rate, ``eps_dot = x_dot / L`` (m).
    eta : viscosity of the Bingham medium (Pa s).
    sigma0 : yield stress (Pa).
    m : moving mass of the probe (kg).
    E_star : reduced elastic modulus (Pa).
    k_l : lateral (driving) spring constant (N/m).
    R : tip radius of the paraboloid (m).
    z0_factor : prefactor of Eq. (13); the paper prints 1/2 (dimensionless).
    film_thickness : thickness of the polymer film (m); a depth beyond it
        leaves the model's domain.
    law : the constitutive law of the film, a name in ``LAW_CHOICES``
        (Bingham, Eq. 23, by default; the tiers with inertia run its smooth
        form, the arctan law of Eq. 24), or a classical rate-and-state law,
        ``aging`` or ``slip`` (:mod:`lfa_sim.physics.rate_state`), whose parameters are
        ``mu0, a, b, d_c, b2, d_c2, v_ref``; each family ignores the other's fields.
    crossover_speed : sliding speed ``v_c`` of the regularised Bingham law,
        Eq. (24), at which its arctan argument reaches pi/2, so that the
        yield part of the stress is ``(2/pi) arctan(pi/2) = 0.64`` of sigma0;
        the paper's ``L pi / (2 eta c_sigma)`` (m/s).
    """

    c: float = quantity(1.0, "1", 0.0, 10.0, "tau_eff / sigma_x, shear against ploughing stress")
    L: float = quantity(1e-6, "m", 1e-9, 1e-3, "length turning sliding speed into strain rate (Eq. 21)")
    eta: float = quantity(20e6, "Pa s", 1e3, 1e12, "viscosity of the Bingham film (Eq. 23)")
    sigma0: float = quantity(70e6, "Pa", 1e3, 1e10, "yield stress of the film (Eq. 23)")
    m: float = quantity(1e-4, "kg", 1e-9, 10.0, "moving mass of the probe")
    E_star: float = quantity(4e9, "Pa", 1e5, 1e12, "reduced elastic modulus (Eq. 10)")
    k_l: float = quantity(137.0, "N/m", 7.0, 1000.0, "lateral (driving) spring constant")
    R: float = quantity(4e-6, "m", 1e-8, 1e-3, "tip radius")
    z0_factor: float = quantity(
        0.5, "1", 0.0, 10.0, "prefactor of the minimum depth z0, Eq. (13)", low_open=True
    )
    film_thickness: float = quantity(20e-6, "m", 1e-8, 1e-2, "thickness of the polymer film")
    crossover_speed: float = quantity(
        1e-11, "m/s", 1e-20, 1e-6, "speed at which the regularised yield stress (Eq. 24) sets in"
    )
    law: str = quantity(
        "bingham",
        "",
        help=f"the contact's law: the film's ({', '.join(FILM_LAWS)}) "
        f"or rate-and-state ({', '.join(RATE_STATE_LAWS)})",
        choices=LAW_CHOICES,
    )
    mu0: float = quantity(0.6, "1", 0.0, 5.0, "rate-and-state: friction coefficient at v_ref")
    a: float = quantity(0.01, "1", 1e-5, 1.0, "rate-and-state: direct effect a")
    b: float = quantity(0.015, "1", 0.0, 1.0, "rate-and-state: evolution effect b")
    d_c: float = quantity(1e-6, "m", 1e-9, 1e-2, "rate-and-state: critical slip distance D_c")
    b2: float = quantity(0.0, "1", 0.0, 1.0, "rate-and-state: b of a second state variable (0: none)")
    d_c2: float = quantity(1e-5, "m", 1e-9, 1e-2, "rate-and-state: D_c of the second state variable")
    v_ref: float = quantity(1e-6, "m/s", 1e-12, 1.0, "rate-and-state: reference speed v0")

    @property
    def z0(self):
        """Minimum sliding depth of Eq. (13) (m)."""
        return minimum_depth(self.sigma0, self.R, self.E_star, self.z0_factor)

    def with_(self, **changes) -> Parameters:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def minimum_depth(sigma0, R, E_star, factor=0.5):
    """Eq. (13): ``z0 = factor * pi^2 sigma0^2 R / (4 E*^2)`` (m).

    Without the factor this is the Hertz depth at which the maximum contact
    pressure reaches ``sigma0``; the paper prints ``factor = 1/2``.
    """
    return factor * np.pi**2 * sigma0**2 * R / (4.0 * E_star**2)


def kernel_vector(p: Parameters, normal_force: float, drive_speed: float, law: int) -> np.ndarray:
    """Pack scalar parameters and an operating point for the compiled kernels."""
    v = np.zeros(N_KERNEL)  # the sprung tier's slots (I_KNN ..) stay 0 unless the engine sets them
    v[I_C] = p.c
    v[I_L] = p.L
    v[I_ETA] = p.eta
    v[I_SIGMA0] = p.sigma0
    v[I_M] = p.m
    v[I_R] = p.R
    v[I_KL] = p.k_l
    v[I_Z0] = float(p.z0)
    v[I_VS] = drive_speed
    v[I_FN] = normal_force
    v[I_VC] = p.crossover_speed
    v[I_LAW] = law
    v[I_RS_MU0] = p.mu0
    v[I_RS_A] = p.a
    v[I_RS_B] = p.b
    v[I_RS_DC] = p.d_c
    v[I_RS_B2] = p.b2
    v[I_RS_DC2] = p.d_c2
    v[I_RS_V0] = p.v_ref
    v[I_VISC] = v[I_ETA] / v[I_L]
    v[I_FLUIDITY] = v[I_L] / v[I_ETA]
    v[I_ATAN_K] = 0.5 * math.pi / v[I_VC]
    v[I_SQRT_2R] = math.sqrt(2.0 * v[I_R])
    v[I_INV_2PIR] = 1.0 / (2.0 * math.pi * v[I_R])
    v[I_INV_M] = 1.0 / v[I_M]
    if not np.all(np.isfinite(v)):
        raise ValueError("kernel parameters must be finite")
    return v


def domain_warnings(p: Parameters, depth: float, *, what: str = "penetration depth") -> list[str]:
    """Where a depth leaves the model's domain, say so (empty list: inside)."""
    out = []
    if depth > p.film_thickness:
        out.append(
            f"{what} {depth:.3g} m exceeds the film thickness {p.film_thickness:.3g} m: "
            "the substrate would be reached, outside the model"
        )
    if depth > p.R:
        out.append(
            f"{what} {depth:.3g} m exceeds the tip radius {p.R:.3g} m: "
            "the paraboloid areas of Eq. (22) no longer hold"
        )
    return out
