"""Steady sliding, Eqs. (27)-(29), checked by independent routes."""

import numpy as np
import pytest
from scipy.optimize import brentq

from lfa_sim.physics import material, steady, systems
from lfa_sim.physics.contact import friction_area
from lfa_sim.physics.parameters import Parameters, kernel_vector

POINTS = [(7.2e-3, 28e-6), (400e-9, 1e-3), (150e-3, 1e-6), (1e-3, 1e-8), (20e-3, 40e-6)]


@pytest.mark.parametrize("fn,vs", POINTS)
def test_depth_is_the_root_of_the_depth_equation(fn, vs):
    p = Parameters()
    k = kernel_vector(p, fn, vs, material.BINGHAM)
    root = brentq(lambda z: systems.depth_rate(vs, z, k), 1e-12, 1e-2, xtol=1e-20, rtol=1e-14)
    assert steady.steady_depth(p, fn, vs) == pytest.approx(root, rel=1e-11)


@pytest.mark.parametrize("fn,vs", POINTS)
def test_steady_state_is_a_fixed_point_of_both_inertial_tiers(fn, vs):
    p = Parameters()
    st = steady.steady_state(p, fn, vs)
    k = kernel_vector(p, fn, vs, material.BINGHAM)
    y = np.array([float(st.spring_extension), 0.0, float(st.penetration_depth), 0.0])
    out = np.zeros(4)
    systems.full_rhs(0.0, y, k, out)
    scale_x = p.k_l * abs(y[0]) / p.m
    scale_z = fn / p.m
    assert abs(out[1]) < 1e-12 * scale_x and abs(out[3]) < 1e-12 * scale_z
    out3 = np.zeros(3)
    systems.reduced_rhs(0.0, y[:3], k, out3)
    assert abs(out3[1]) < 1e-12 * scale_x
    assert abs(out3[2]) < 1e-12 * vs


@pytest.mark.parametrize("fn,vs", POINTS)
def test_friction_equals_printed_eq28(fn, vs):
    p = Parameters(c=0.6)
    st = steady.steady_state(p, fn, vs)
    assert st.friction_force == pytest.approx(steady.friction_force_eq28(p, fn, vs), rel=1e-12)


@pytest.mark.parametrize("fn,vs", POINTS)
def test_dF_dv_matches_finite_difference(fn, vs):
    p = Parameters()
    h = vs * 1e-5
    fd = (steady.friction_force_eq28(p, fn, vs + h) - steady.friction_force_eq28(p, fn, vs - h)) / (2 * h)
    assert steady.steady_state(p, fn, vs).dF_dv == pytest.approx(fd, rel=1e-6)


def test_fig7_weakening_at_low_speed_strengthening_at_high():
    p = Parameters()
    v = np.geomspace(1e-8, 1e-1, 2000)
    for fn in (1e-3, 7.2e-3, 20e-3):
        dfdv = steady.steady_state(p, fn, v).dF_dv
        assert dfdv[0] < 0 and dfdv[-1] > 0
        # exactly one change of sign: weakening, then strengthening
        assert np.count_nonzero(np.diff(np.sign(dfdv))) == 1


def test_high_speed_asymptote_is_viscous_ploughing_at_z0():
    p = Parameters()
    v = 10.0  # m/s, far into velocity strengthening
    st = steady.steady_state(p, 7.2e-3, v)
    expected = friction_area(p.z0, p.R, p.c) * p.eta * v / p.L
    assert st.friction_force == pytest.approx(expected, rel=2e-2)
    assert st.penetration_depth == pytest.approx(p.z0, rel=2e-2)


def test_broadcasts_over_parameter_families():
    p = Parameters(R=np.array([2e-6, 4e-6, 8e-6])[:, None])
    fn = np.array([1e-3, 7.2e-3])[None, :]
    st = steady.steady_state(p, fn, 28e-6)
    assert st.friction_force.shape == (3, 2)
    one = steady.steady_state(Parameters(R=8e-6), 7.2e-3, 28e-6)
    assert st.friction_force[2, 1] == pytest.approx(float(one.friction_force), rel=1e-14)
