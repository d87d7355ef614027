"""Reference solutions by an independent method: scipy's Radau IIA on the same kernels.

Used to measure the error of the compiled integrators (benchmark and tests).
This is the one module of ``numerics`` that imports scipy: a reference is only
independent if a different implementation computes it.
"""

from __future__ import annotations

import numpy as np

from ..errors import SolverError
from ..physics import systems


def radau_reference(k, y0, duration, t_out, rtol, atol) -> np.ndarray:
    """Reduced tier (Eq. 26) solved by scipy's Radau; returns ``(x1, x2, z)`` at ``t_out``.

    ``k`` is a kernel parameter vector, ``atol`` a vector of three absolute
    tolerances (m, m/s, m).
    """
    from scipy.integrate import solve_ivp

    o = np.zeros(3)
    J = np.zeros((3, 3))

    def f(t, y):
        systems.reduced_rhs(t, y, k, o)
        return o.copy()

    def jac(t, y):
        systems.reduced_jac(t, y, k, J)
        return J.copy()

    sol = solve_ivp(
        f,
        (0.0, duration),
        np.asarray(y0, float)[:3],
        method="Radau",
        jac=jac,
        rtol=rtol,
        atol=atol,
        dense_output=True,
    )
    if sol.status != 0:
        raise SolverError("reference solve failed: " + sol.message)
    return sol.sol(t_out)
