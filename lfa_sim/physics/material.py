"""Constitutive laws of the film: stress as a function of sliding speed, in one place.

The paper writes the ploughing stress as a function of strain rate,
``sigma_x(eps_dot)`` with ``eps_dot = x_dot / L`` (Eq. 21).  Every law here is
odd in the speed (backward sliding is the mirror image of forward sliding).
This module is the one place where laws are told apart: the compiled
dynamics call :func:`stress`, :func:`stress_slope`, :func:`speed_for_stress`,
:func:`branch_speed`, :func:`yield_stress` and :func:`is_set_valued`, which
dispatch on the law's code in the kernel vector; steady sliding and its
stability call the numpy forms through :data:`LAWS`.

* ``BINGHAM`` (Eq. 23): ``sigma0 sign(v) + eta v / L``; set-valued at ``v = 0``,
  where any stress in ``[-sigma0, sigma0]`` is carried without sliding
  (stick).  The law of the linear stability analysis and of the inertia-free
  tier, which treats stick exactly (as events).
* ``ARCTAN`` (Eq. 24): ``(2/pi) sigma0 arctan(pi v / (2 v_c)) + eta v / L``,
  smooth, parameterised by its crossover speed ``v_c``: Bingham's regularised
  form, which the tiers with inertia run.

Adding a law that depends on the speed alone (see ``docs/how-to/extending.md``):

1. here: a code, its branch in :func:`stress`, :func:`stress_slope` and
   :func:`speed_for_stress` (:func:`_invert` serves any smooth monotone law),
   its numpy ``stress`` and ``slope`` and an entry in :data:`LAWS`;
2. in :mod:`.parameters`: its name in ``LAW_CHOICES`` and, if it has
   parameters of its own, their fields (each a ``quantity``) and kernel slots.

The schema, scenes, ``--set law=...``, the engine and every tier then take it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import kernel, kernel_inline
from .parameters import I_ATAN_K, I_LAW, I_SIGMA0, I_VISC, LAW_CHOICES, RATE_STATE_LAWS

BINGHAM = 0
ARCTAN = 1


# -- the compiled kernels: one branch per law -----------------------------------------------------
@kernel_inline
def is_set_valued(p):
    """True where the law carries a range of stresses at ``v = 0`` (stick, located as events)."""
    return p[I_LAW] == BINGHAM


@kernel_inline
def yield_stress(p):
    """The largest stress a set-valued law carries without sliding (Pa); 0 for a smooth law."""
    if p[I_LAW] == BINGHAM:
        return p[I_SIGMA0]
    return 0.0


#: pi/2 less its nearest double, for :func:`atan` (Cephes' MOREBITS)
HALF_PI_LOW = 6.123233995736766e-17
#: above this |x|, :func:`atan` sums its series in 1/x (the next term, below x^-9 / 9, is under 1e-28)
ATAN_FAR = 1e3


@kernel_inline
def atan(x):
    """``math.atan(x)``; for ``|x| > ATAN_FAR`` from ``atan(x) = +-pi/2 - atan(1/x)`` and the
    series of ``atan(1/x)`` to its fourth term: one division and a few multiply-adds in line,
    where the library's call costs about 16 ns and the spills around it.  The arctan law is
    always there in the tick loop's contact (its crossover speed is 1e-11 m/s; fig6 slides at
    1e6-4e7 times it).  Within an ulp of the library's (tests)."""
    if abs(x) > ATAN_FAR:
        u = 1.0 / x
        u2 = u * u
        series = u * (1.0 - u2 * (1.0 / 3.0 - u2 * (0.2 - u2 * (1.0 / 7.0))))
        return math.copysign(0.5 * math.pi, x) - (series - math.copysign(HALF_PI_LOW, x))
    return math.atan(x)


@kernel
def stress(v, p):
    """Ploughing stress ``sigma_x`` (Pa) at sliding speed ``v`` (m/s).

    For the Bingham law at ``v == 0`` this returns 0 (the set-valued law is
    resolved by the caller, see :func:`speed_for_stress`).
    """
    sigma0 = p[I_SIGMA0]
    visc = p[I_VISC]
    law = p[I_LAW]
    if law == ARCTAN:
        # the constants' quotients off the state's path: v times them, not v over them
        return (2.0 / math.pi) * sigma0 * atan(v * p[I_ATAN_K]) + visc * v
    if law == BINGHAM:
        if v > 0.0:
            return sigma0 + visc * v
        if v < 0.0:
            return -sigma0 + visc * v
        return 0.0
    return math.nan  # no such law: the integrators stop on a non-finite rate


@kernel
def stress_slope(v, p):
    """``d sigma_x / d v`` (Pa s/m) at sliding speed ``v`` (m/s)."""
    visc = p[I_VISC]
    law = p[I_LAW]
    if law == ARCTAN:
        a = p[I_ATAN_K]
        return (2.0 / math.pi) * p[I_SIGMA0] * a / (1.0 + (a * v) ** 2) + visc
    if law == BINGHAM:
        return visc
    return math.nan


@kernel_inline
def branch_speed(s, p, direction):
    """A set-valued law's slip branch: the speed carrying stress ``s`` while sliding in
    ``direction`` (+1 or -1), unclipped (it crosses zero where the slip ends) (m/s)."""
    visc = p[I_VISC]
    if direction > 0:
        return (s - yield_stress(p)) / visc
    return (s + yield_stress(p)) / visc


@kernel_inline
def _invert(target, p, lo, hi, v):
    """The speed in ``(lo, hi)`` where a smooth increasing law carries ``target`` (Pa), by
    Newton from ``v``, safeguarded by bisection, to machine precision (m/s)."""
    for _ in range(200):
        f = stress(v, p) - target
        if f > 0.0:
            hi = v
        else:
            lo = v
        step = f / stress_slope(v, p)
        if abs(step) <= 1e-15 * abs(v):
            return v - step  # converged: test before the safeguard, which a round-off step can trip
        vn = v - step
        if not (lo < vn < hi):
            vn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * hi:
            return vn
        v = vn
    return v


@kernel
def speed_for_stress(s, p, guess=-1.0):
    """Sliding speed (m/s) at which the law carries stress ``s`` (Pa).

    The inverse of :func:`stress`.  For Bingham, ``|s| <= sigma0`` gives 0
    exactly (stick).  For a smooth law, a safeguarded Newton iteration on the
    monotone stress curve, converged to machine precision; ``guess`` (a speed
    magnitude, m/s) warm-starts it when it lies in the bracket.
    """
    sigma0 = p[I_SIGMA0]
    visc = p[I_VISC]
    law = p[I_LAW]
    if law == BINGHAM:  # the set-valued law: stick within the yield stress
        if s > sigma0:
            return (s - sigma0) / visc
        if s < -sigma0:
            return (s + sigma0) / visc
        return 0.0
    # a smooth law: odd, so solve for |s| and restore the sign
    target = abs(s)
    if target == 0.0:
        return 0.0
    if law != ARCTAN:
        v = _smooth_speed(target, p, guess)
        return v if s > 0.0 else -v
    # bracket: stress(v) >= visc v  and  stress(v) <= sigma0 + visc v
    lo = max(0.0, (target - sigma0) / visc)
    hi = target / visc
    v = 0.5 * (lo + hi)
    a = p[I_ATAN_K]
    v0 = -1.0
    if target < sigma0:
        # the best start when the yield part dominates: invert the arctan alone
        v0 = math.tan(0.5 * math.pi * target / sigma0) / a
    if lo < v0 < hi:
        v = v0
    elif lo < guess < hi:
        v = guess  # warm start: along a trajectory the previous sample's speed
    for _ in range(200):
        f = (2.0 / math.pi) * sigma0 * atan(a * v) + visc * v - target
        if f > 0.0:
            hi = v
        else:
            lo = v
        df = (2.0 / math.pi) * sigma0 * a / (1.0 + (a * v) ** 2) + visc
        step = f / df
        if abs(step) <= 1e-15 * abs(v):
            v -= step  # converged: test before the safeguard, which a round-off step can trip
            break
        vn = v - step
        if not (lo < vn < hi):
            vn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * hi:
            v = vn
            break
        v = vn
    return v if s > 0.0 else -v


@kernel_inline
def _smooth_speed(target, p, guess):
    """Any smooth increasing law: Newton within the bracket ``[(s - sigma0) / visc, s / visc]``."""
    visc = p[I_VISC]
    lo = max(0.0, (target - p[I_SIGMA0]) / visc)
    hi = target / visc
    v = guess if lo < guess < hi else 0.5 * (lo + hi)
    return _invert(target, p, lo, hi, v)


# -- the registry: names, properties, and the numpy forms for steady sliding ------------------------
def _bingham_stress(p, v):
    return np.sign(v) * p.sigma0 + p.eta * v / p.L


def _bingham_slope(p, v):
    return p.eta / p.L + 0.0 * v


def _arctan_stress(p, v):
    return (2.0 / np.pi) * p.sigma0 * np.arctan(0.5 * np.pi * v / p.crossover_speed) + p.eta * v / p.L


def _arctan_slope(p, v):
    a = 0.5 * np.pi / p.crossover_speed
    return (2.0 / np.pi) * p.sigma0 * a / (1.0 + (a * v) ** 2) + p.eta / p.L


@dataclass(frozen=True)
class Law:
    """A constitutive law: its kernel code and what the tiers need to know of it.

    ``smooth``: the law the tiers with inertia run (itself, or its regularised
    form); ``manifold``: its stiff region near ``v = 0`` is worth the
    slow-manifold phases of :mod:`lfa_sim.numerics.hybrid`; ``stress`` and
    ``slope`` are numpy functions ``(Parameters, v) -> Pa, Pa s/m`` for
    steady sliding and its stability.
    """

    name: str
    code: int
    smooth: str
    manifold: bool
    stress: object
    slope: object


LAWS: dict[str, Law] = {
    "bingham": Law("bingham", BINGHAM, "arctan", False, _bingham_stress, _bingham_slope),
    "arctan": Law("arctan", ARCTAN, "arctan", True, _arctan_stress, _arctan_slope),
}
LAW_NAMES = {law.code: name for name, law in LAWS.items()}
# the rate-and-state laws carry a state variable: their kernels are lfa_sim.physics.rate_state's
assert set(LAW_CHOICES) - set(RATE_STATE_LAWS) <= set(LAWS), "every film law has its kernels here"


def law(name: str) -> Law:
    """The law called ``name`` (a :class:`KeyError` names the known ones)."""
    try:
        return LAWS[name]
    except KeyError:
        raise KeyError(f"no friction law {name!r}: one of {', '.join(LAWS)}") from None


__all__ = [
    "BINGHAM",
    "ARCTAN",
    "LAWS",
    "LAW_NAMES",
    "Law",
    "law",
    "stress",
    "stress_slope",
    "speed_for_stress",
    "branch_speed",
    "yield_stress",
    "is_set_valued",
]
