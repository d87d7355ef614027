"""Constitutive laws of the film: stress as a function of sliding speed.

The paper writes the ploughing stress as a function of strain rate,
``sigma_x(eps_dot)`` with ``eps_dot = x_dot / L`` (Eq. 21).  Every law here is
odd in the speed (backward sliding is the mirror image of forward sliding)
and is given by three scalar kernels that the dynamics call through
:func:`stress`, :func:`stress_slope` and :func:`speed_for_stress`:

* ``BINGHAM`` (Eq. 23): ``sigma0 sign(v) + eta v / L``; set-valued at ``v = 0``,
  where any stress in ``[-sigma0, sigma0]`` is carried without sliding
  (stick).  Used by the linear stability analysis and by the inertia-free
  tier, which treats stick exactly.
* ``ARCTAN`` (Eq. 24): ``(2/pi) sigma0 arctan(pi v / (2 v_c)) + eta v / L``,
  smooth, parameterised by its crossover speed ``v_c``.  Used by the tiers
  with inertia.

A new law is a new code, a branch in each of the three kernels below, and a
name in :data:`LAWS`; the dynamics do not change.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .parameters import I_ETA, I_L, I_LAW, I_SIGMA0, I_VC

BINGHAM = 0
ARCTAN = 1

LAWS = {"bingham": BINGHAM, "arctan": ARCTAN}
LAW_NAMES = {v: k for k, v in LAWS.items()}


@kernel
def stress(v, p):
    """Ploughing stress ``sigma_x`` (Pa) at sliding speed ``v`` (m/s).

    For the Bingham law at ``v == 0`` this returns 0 (the set-valued law is
    resolved by the caller, see :func:`speed_for_stress`).
    """
    sigma0 = p[I_SIGMA0]
    visc = p[I_ETA] / p[I_L]
    if p[I_LAW] == ARCTAN:
        return (2.0 / math.pi) * sigma0 * math.atan(0.5 * math.pi * v / p[I_VC]) + visc * v
    if v > 0.0:
        return sigma0 + visc * v
    if v < 0.0:
        return -sigma0 + visc * v
    return 0.0


@kernel
def stress_slope(v, p):
    """``d sigma_x / d v`` (Pa s/m) at sliding speed ``v`` (m/s)."""
    visc = p[I_ETA] / p[I_L]
    if p[I_LAW] == ARCTAN:
        a = 0.5 * math.pi / p[I_VC]
        return (2.0 / math.pi) * p[I_SIGMA0] * a / (1.0 + (a * v) ** 2) + visc
    return visc


@kernel
def speed_for_stress(s, p, guess=-1.0):
    """Sliding speed (m/s) at which the law carries stress ``s`` (Pa).

    The inverse of :func:`stress`.  For Bingham, ``|s| <= sigma0`` gives 0
    exactly (stick).  For the arctan law, a safeguarded Newton iteration on
    the monotone stress curve, converged to machine precision; ``guess``
    (a speed magnitude, m/s) warm-starts it when it lies in the bracket.
    """
    sigma0 = p[I_SIGMA0]
    visc = p[I_ETA] / p[I_L]
    if p[I_LAW] != ARCTAN:
        if s > sigma0:
            return (s - sigma0) / visc
        if s < -sigma0:
            return (s + sigma0) / visc
        return 0.0
    # arctan law: odd, so solve for |s| and restore the sign.
    target = abs(s)
    if target == 0.0:
        return 0.0
    # bracket: stress(v) >= visc v  and  stress(v) <= sigma0 + visc v
    lo = max(0.0, (target - sigma0) / visc)
    hi = target / visc
    a = 0.5 * math.pi / p[I_VC]
    v = 0.5 * (lo + hi)
    v0 = -1.0
    if target < sigma0:
        # the best start when the yield part dominates: invert the arctan alone
        v0 = math.tan(0.5 * math.pi * target / sigma0) / a
    if lo < v0 < hi:
        v = v0
    elif lo < guess < hi:
        v = guess  # warm start: along a trajectory the previous sample's speed
    for _ in range(200):
        f = (2.0 / math.pi) * sigma0 * math.atan(a * v) + visc * v - target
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


def stress_curve(v, p_vector):
    """Vectorised :func:`stress` over an array of speeds (for plots and tests)."""
    v = np.asarray(v, dtype=float)
    return np.vectorize(lambda x: stress(x, p_vector), otypes=[float])(v)
