"""Small helpers shared by the tests."""

from lfa_sim.physics.parameters import Parameters, kernel_vector


def kvec(p=None, normal_force=7.2e-3, drive_speed=28e-6, law=1, **changes):
    """Kernel parameter vector from Table I with changes (law 1 = arctan)."""
    p = p or Parameters()
    if changes:
        p = p.with_(**changes)
    return kernel_vector(p, normal_force, drive_speed, law)


def fd_jacobian(rhs, y, p, h_rel=1e-6, h_abs=None):
    """Central finite-difference Jacobian of a kernel right-hand side."""
    import numpy as np

    n = len(y)
    J = np.zeros((n, n))
    f1 = np.zeros(n)
    f2 = np.zeros(n)
    for j in range(n):
        h = h_rel * abs(y[j]) if y[j] != 0 else (h_abs[j] if h_abs is not None else 1e-12)
        yp = np.array(y, dtype=float)
        ym = np.array(y, dtype=float)
        yp[j] += h
        ym[j] -= h
        rhs(0.0, yp, p, f1)
        rhs(0.0, ym, p, f2)
        J[:, j] = (f1 - f2) / (2 * h)
    return J
