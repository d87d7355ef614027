"""The three tiers: analytic Jacobians against finite differences, limits, no NaN."""

import itertools

import numpy as np
import pytest

from lfa_sim.physics import material, systems
from lfa_sim.physics.parameters import I_FN, I_KL, I_VS
from tests.helpers import fd_jacobian, kvec

# States around the Fig. 6 operating point: forward, backward, slow, out of contact.
FULL_STATES = [
    (-5.8e-5, 0.0, 4.6e-7, 0.0),
    (-6.5e-5, -27.9e-6, 6.0e-7, 1e-6),  # nearly stuck, sinking
    (-4.0e-5, 2e-4, 3.0e-7, -5e-6),  # slipping, rising
    (3.0e-5, -60e-6, 2.0e-7, 0.0),  # sliding backwards
]
RED_STATES = [s[:3] for s in FULL_STATES]


@pytest.mark.parametrize("law", [material.ARCTAN])
@pytest.mark.parametrize("y", FULL_STATES)
def test_full_jacobian_matches_finite_difference(law, y):
    p = kvec(law=law, crossover_speed=1e-9)
    J = np.zeros((4, 4))
    systems.full_jac(0.0, np.array(y), p, J)
    fd = fd_jacobian(systems.full_rhs, y, p, h_rel=1e-7, h_abs=[1e-12, 1e-12, 1e-13, 1e-12])
    np.testing.assert_allclose(J, fd, rtol=2e-5, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("y", RED_STATES)
def test_reduced_jacobian_matches_finite_difference(y):
    p = kvec(law=material.ARCTAN, crossover_speed=1e-9)
    J = np.zeros((3, 3))
    systems.reduced_jac(0.0, np.array(y), p, J)
    fd = fd_jacobian(systems.reduced_rhs, y, p, h_rel=1e-7, h_abs=[1e-12, 1e-12, 1e-13])
    np.testing.assert_allclose(J, fd, rtol=2e-5, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("law", [material.BINGHAM, material.ARCTAN])
@pytest.mark.parametrize("y", [(-5.8e-5, 4.6e-7), (-8e-5, 4.0e-7), (-2e-5, 6e-7), (4e-5, 3e-7)])
def test_quasistatic_jacobian_matches_finite_difference(law, y):
    p = kvec(law=law)
    J = np.zeros((2, 2))
    systems.quasistatic_jac(0.0, np.array(y), p, J)
    fd = fd_jacobian(systems.quasistatic_rhs, y, p, h_rel=1e-7)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())


def test_quasistatic_speed_balances_the_spring():
    for law in (material.BINGHAM, material.ARCTAN):
        p = kvec(law=law)
        for x1, z in [(-5.8e-5, 4.6e-7), (-9e-5, 3e-7), (5e-5, 4e-7)]:
            v = systems.quasistatic_speed(x1, z, p)
            fl = -p[I_KL] * x1
            from lfa_sim.physics.contact import friction_area_k

            area = friction_area_k(z, p)
            if v != 0.0:
                assert material.stress(v, p) * area == pytest.approx(fl, rel=1e-10)
            else:  # Bingham stick: the spring force is within the yield envelope
                assert law == material.BINGHAM and abs(fl) <= 70e6 * area


def test_bingham_stick_is_exact_in_quasistatic_tier():
    p = kvec(law=material.BINGHAM)
    z = 4e-6  # deep: yield envelope sigma0 * area is large
    from lfa_sim.physics.contact import friction_area_k

    x1 = -0.5 * 70e6 * friction_area_k(z, p) / p[I_KL]
    out = np.zeros(2)
    systems.quasistatic_rhs(0.0, np.array([x1, z]), p, out)
    assert out[0] == -p[I_VS]  # x_dot = 0 exactly: x1 falls at the drive speed


def test_quasistatic_is_the_slow_manifold_of_the_reduced_tier():
    # With the x force balanced (x2 chosen so that x2_dot = 0), the reduced
    # tier's x1 and z rates equal the quasistatic ones.
    p = kvec(law=material.ARCTAN)
    for x1, z in [(-5.8e-5, 4.6e-7), (-7e-5, 5e-7)]:
        v = systems.quasistatic_speed(x1, z, p)
        red = np.zeros(3)
        systems.reduced_rhs(0.0, np.array([x1, v - p[I_VS], z]), p, red)
        qs = np.zeros(2)
        systems.quasistatic_rhs(0.0, np.array([x1, z]), p, qs)
        assert abs(red[1]) < 1e-6 * p[I_KL] * abs(x1) / 1e-4  # force balance residual
        assert red[0] == pytest.approx(qs[0], rel=1e-12)
        assert red[2] == pytest.approx(qs[1], rel=1e-12)


def test_backward_sliding_mirrors_forward():
    p = kvec(law=material.ARCTAN)
    fwd = np.zeros(3)
    bwd = np.zeros(3)
    # x1 -> -x1 and x_dot -> -x_dot (the drive speed enters through x2 + v_s).
    vs = p[I_VS]
    systems.reduced_rhs(0.0, np.array([-5e-5, 10e-6 - vs, 4e-7]), p, fwd)
    systems.reduced_rhs(0.0, np.array([5e-5, -10e-6 - vs, 4e-7]), p, bwd)
    assert bwd[1] == pytest.approx(-fwd[1], rel=1e-12)  # acceleration mirrors
    assert bwd[2] == pytest.approx(fwd[2], rel=1e-12)  # the tip rises the same way


def test_out_of_contact_has_no_friction_and_no_nan():
    p = kvec(law=material.ARCTAN)
    values = [0.0, -1e-9, 1e-300, 1e-16, 1e-12, 5e-3]
    speeds = [0.0, -28e-6, 1e-3, -1.0]
    for z, x2 in itertools.product(values, speeds):
        for rhs, jac, y in (
            (systems.full_rhs, systems.full_jac, [1e-5, x2, z, -1e-3]),
            (systems.reduced_rhs, systems.reduced_jac, [1e-5, x2, z]),
            (systems.quasistatic_rhs, systems.quasistatic_jac, [1e-5, z]),
        ):
            y = np.array(y)
            out = np.zeros(len(y))
            J = np.zeros((len(y), len(y)))
            rhs(0.0, y, p, out)
            jac(0.0, y, p, J)
            assert np.all(np.isfinite(out)) and np.all(np.isfinite(J))
    out = np.zeros(3)
    systems.reduced_rhs(0.0, np.array([1e-5, 0.0, 0.0]), p, out)
    assert out[1] == -p[I_KL] * 1e-5 / 1e-4 and out[2] == 0.0  # spring only, depth held


def test_landing_drive_sign_decides_contact():
    # z * z_dot -> landing_drive as z -> 0+
    p = kvec(law=material.ARCTAN).copy()
    for fn in (1e-3, 0.0, -1e-3):
        p[I_FN] = fn
        v = 28e-6
        z = 1e-14
        rate = systems.depth_rate(v, z, p)
        assert z * rate == pytest.approx(systems.landing_drive(v, p), rel=1e-4)
    p[I_FN] = -1e-3
    assert systems.landing_drive(28e-6, p) < 0
