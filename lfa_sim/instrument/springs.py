"""The leaf-spring unit: two double leaf springs, their compliance matrix (Eq. 18).

``(dz, dx) = C (F_n, F_l)`` with ``C = [[c_n, c_nl], [c_ln, c_l]]``,
``c_n = 1/k_n`` and ``c_l = 1/k_l``; the cross terms are given relative to
the diagonal, as the paper quotes them (Fig. 6: ``c_nl/c_l = 0.004``,
``c_ln/c_n = 0.0025``; typically 1%, as low as 0.25%).

Sign conventions: ``dz = u - z`` is the compression of the normal springs
(piezo extension ``u`` minus tip depth ``z``, both positive towards the
sample), ``dx = x_base - x`` the lateral deflection (positive when the
drive leads the tip).  Positive forces press the tip into the film and pull
it along the drive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..quantity import quantity

# slots of a packed stiffness matrix (LeafSprings.pack_stiffness): K = C^-1
K_NN = 0
K_NL = 1
K_LN = 2
K_LL = 3
N_K = 4


@dataclass(frozen=True)
class LeafSprings:
    k_l: float = quantity(137.0, "N/m", 7.0, 1000.0, "lateral spring constant of the leaf-spring unit")
    k_n: float = quantity(1000.0, "N/m", 20.0, 4000.0, "normal spring constant of the leaf-spring unit")
    cross_nl: float = quantity(
        0.004, "1", 0.0, 0.1, "cross-coupling c_nl / c_l: normal deflection per lateral force, relative"
    )
    cross_ln: float = quantity(
        0.0025, "1", 0.0, 0.1, "cross-coupling c_ln / c_n: lateral deflection per normal force, relative"
    )

    def compliance(self) -> np.ndarray:
        """``C`` of Eq. (18), rows ``(dz, dx)``, columns ``(F_n, F_l)`` (m/N)."""
        c_n, c_l = 1.0 / self.k_n, 1.0 / self.k_l
        return np.array([[c_n, self.cross_nl * c_l], [self.cross_ln * c_n, c_l]])

    def stiffness(self) -> np.ndarray:
        """``K = C^-1``: forces ``(F_n, F_l)`` from deflections ``(dz, dx)`` (N/m)."""
        return np.linalg.inv(self.compliance())

    def pack_stiffness(self) -> np.ndarray:
        """``K`` in the ``K_*`` slots."""
        K = self.stiffness()
        out = np.empty(N_K)
        out[K_NN], out[K_NL], out[K_LN], out[K_LL] = K[0, 0], K[0, 1], K[1, 0], K[1, 1]
        return out

    def deflections(self, normal_force, lateral_force):
        """``(dz, dx)`` (m) under ``(F_n, F_l)`` (N)."""
        c = self.compliance()
        return (
            c[0, 0] * normal_force + c[0, 1] * lateral_force,
            c[1, 0] * normal_force + c[1, 1] * lateral_force,
        )

    def forces(self, dz, dx):
        """``(F_n, F_l)`` (N) from deflections ``(dz, dx)`` (m)."""
        K = self.stiffness()
        return K[0, 0] * dz + K[0, 1] * dx, K[1, 0] * dz + K[1, 1] * dx
