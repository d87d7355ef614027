"""The paper's model as an experimenter would code it from the paper, for comparing with data.

Independent of the simulator (the scripts never import it): steady sliding,
Eqs. (27)-(28), and the linear-stability boundary of Eq. (26) by the
Routh-Hurwitz criterion on its Jacobian at steady sliding.  Table I values
by default (SI units).
"""

from __future__ import annotations

import math

TABLE1 = dict(c=1.0, L=1e-6, eta=20e6, sigma0=70e6, m=1e-4, E_star=4e9, k_l=137.0, R=4e-6, z0_factor=0.5)


def z0(p):
    return p["z0_factor"] * math.pi**2 * p["sigma0"] ** 2 * p["R"] / (4 * p["E_star"] ** 2)


def steady_depth(p, fn, vs):
    visc = p["eta"] * vs / p["L"]
    return (fn / (2 * math.pi * p["R"]) + z0(p) * visc) / (p["sigma0"] + visc)


def friction_force(p, fn, vs):
    """Eq. (28) (N)."""
    visc = p["eta"] * vs / p["L"]
    n = fn / (2 * math.pi * p["R"]) + z0(p) * visc
    return (4 / 3) * math.sqrt(2 * p["R"]) * n**1.5 / math.sqrt(p["sigma0"] + visc) + p["c"] * (
        fn + 2 * math.pi * p["R"] * z0(p) * visc
    )


def hurwitz(p, fn, vs):
    """``A B - C`` of the characteristic polynomial at steady sliding: > 0 means stable."""
    z = steady_depth(p, fn, vs)
    rate = p["eta"] / p["L"]
    s = p["sigma0"] + rate * vs
    r2 = math.sqrt(2 * p["R"])
    area = (4 / 3) * r2 * z**1.5 + p["c"] * 2 * math.pi * p["R"] * z
    slope = 2 * r2 * math.sqrt(z) + p["c"] * 2 * math.pi * p["R"]
    a21 = -p["k_l"] / p["m"]
    a22 = -rate * area / p["m"]
    a23 = -s * slope / p["m"]
    a32 = z0(p) / z - 1
    a33 = -vs * z0(p) / z**2 - fn / (2 * math.pi * p["R"] * rate * z**2)
    A = -(a22 + a33)
    B = a22 * a33 - a23 * a32 - a21
    C = a21 * a33
    return (A * B - C) / C


def boundary(p, vs, lo=400e-9, hi=0.15):
    """The F_n (N) above which steady sliding is unstable at ``vs``; None if none in range."""
    import numpy as np

    f = np.geomspace(lo, hi, 600)
    h = np.array([hurwitz(p, x, vs) for x in f])
    idx = np.nonzero((h[:-1] > 0) & (h[1:] <= 0))[0]
    if idx.size == 0:
        return None
    a, b = f[idx[0]], f[idx[0] + 1]
    for _ in range(60):
        mid = math.sqrt(a * b)
        a, b = (mid, b) if hurwitz(p, mid, vs) > 0 else (a, mid)
    return math.sqrt(a * b)
