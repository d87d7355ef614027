"""Contact geometry against independent integrals and Hertz theory."""

import numpy as np
import pytest
from scipy.integrate import quad

from lfa_sim.physics import contact
from lfa_sim.physics.parameters import minimum_depth


@pytest.mark.parametrize("R,z", [(4e-6, 4.5e-7), (1e-7, 1e-9), (1e-4, 3e-6)])
def test_areas_are_the_projections_of_the_paraboloid(R, z):
    # Cross-section of the immersed cap normal to x: depth z - y^2/2R over |y| < sqrt(2Rz).
    half = np.sqrt(2 * R * z)
    a_rx, _ = quad(lambda y: z - y * y / (2 * R), -half, half, epsabs=0, epsrel=1e-12)
    assert contact.lateral_area(z, R) == pytest.approx(a_rx, rel=1e-10)
    # Projection along the normal: the disc where the paraboloid meets the surface.
    assert contact.normal_area(z, R) == pytest.approx(np.pi * half**2, rel=1e-12)


def test_no_contact_gives_zero_areas():
    for z in (0.0, -1e-6):
        assert contact.lateral_area(z, 4e-6) == 0.0
        assert contact.normal_area(z, 4e-6) == 0.0


def test_hertz_depth_and_area_are_consistent():
    # z = a^2 / R with a^3 = 3 F R / 4 E*  (the corrected Eq. 10)
    F, R, E = 1e-3, 4e-6, 4e9
    a = (3 * F * R / (4 * E)) ** (1 / 3)
    assert contact.hertz_depth(F, R, E) == pytest.approx(a * a / R, rel=1e-13)
    assert contact.hertz_area(F, R, E) == pytest.approx(np.pi * a * a, rel=1e-13)


def test_minimum_depth_is_hertz_depth_at_yield_times_factor():
    # Find the load at which the Hertz maximum pressure 3F/(2 pi a^2) equals sigma0,
    # then z0 / factor must be the Hertz depth at that load.
    R, E, s0 = 4e-6, 4e9, 70e6
    # p0 = 2 E a / (pi R)  =>  a = pi R s0 / (2 E);  F = 4 E a^3 / (3 R)
    a = np.pi * R * s0 / (2 * E)
    F = 4 * E * a**3 / (3 * R)
    assert 3 * F / (2 * np.pi * a * a) == pytest.approx(s0, rel=1e-12)
    assert minimum_depth(s0, R, E, 1.0) == pytest.approx(contact.hertz_depth(F, R, E), rel=1e-12)
    assert minimum_depth(s0, R, E, 0.5) == pytest.approx(0.5 * contact.hertz_depth(F, R, E), rel=1e-12)


def test_kernels_match_vectorised_forms():
    from tests.helpers import kvec

    p = kvec(c=0.7)
    for z in (1e-9, 4.5e-7, 3e-6):
        assert contact.friction_area_k(z, p) == pytest.approx(contact.friction_area(z, 4e-6, 0.7), rel=1e-14)
        h = z * 1e-6
        fd = (contact.friction_area_k(z + h, p) - contact.friction_area_k(z - h, p)) / (2 * h)
        assert contact.friction_area_slope_k(z, p) == pytest.approx(fd, rel=1e-7)
    assert contact.friction_area_k(0.0, p) == 0.0
    assert contact.friction_area_slope_k(-1.0, p) == 0.0
