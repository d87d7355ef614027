"""Constitutive laws: inverses, symmetry, slopes, the Bingham limit."""

import math

import numpy as np
import pytest

from lfa_sim.physics import material
from lfa_sim.physics.parameters import I_LAW, I_VC
from tests.helpers import kvec

SPEEDS = [1e-20, 1e-15, 1e-11, 3e-9, 1e-6, 28e-6, 1e-3, 1.0]


@pytest.mark.parametrize("vc", [1e-11, 1e-14, 1e-17])
@pytest.mark.parametrize("v", SPEEDS)
def test_arctan_inverse_round_trip(vc, v):
    p = kvec(law=material.ARCTAN, crossover_speed=vc)
    for sgn in (1.0, -1.0):
        s = material.stress(sgn * v, p)
        back = material.speed_for_stress(s, p)
        assert back == pytest.approx(sgn * v, rel=1e-9, abs=1e-3 * vc)


@pytest.mark.parametrize("law", [material.BINGHAM, material.ARCTAN])
def test_laws_are_odd_and_monotone(law):
    p = kvec(law=law)
    pos = np.geomspace(1e-18, 1, 60)
    v = np.concatenate([-pos[::-1], [0.0], pos])
    s = np.array([material.stress(x, p) for x in v])
    assert np.all(np.diff(s) >= 0)
    assert np.allclose(s, -s[::-1], rtol=1e-15, atol=0)


def test_bingham_stick_is_exact_and_slip_inverts():
    p = kvec(law=material.BINGHAM)
    s0 = 70e6
    for s in (0.0, 1.0, 0.5 * s0, s0, -s0, -0.99 * s0):
        assert material.speed_for_stress(s, p) == 0.0
    for v in (1e-9, 28e-6, 1e-2):
        assert material.speed_for_stress(material.stress(v, p), p) == pytest.approx(v, rel=1e-12)
        assert material.speed_for_stress(material.stress(-v, p), p) == pytest.approx(-v, rel=1e-12)


def test_arctan_approaches_bingham_away_from_crossover():
    pa = kvec(law=material.ARCTAN, crossover_speed=1e-11)
    pb = kvec(law=material.BINGHAM)
    for v in (1e-6, 28e-6, 1e-3):
        # yield part deficit: (2/pi) sigma0 (pi/2 - atan(pi v / 2 vc)) ~ (4/pi^2) sigma0 vc / v
        deficit = material.stress(v, pb) - material.stress(v, pa)
        assert deficit == pytest.approx(4 / math.pi**2 * 70e6 * 1e-11 / v, rel=1e-4)


@pytest.mark.parametrize("law", [material.BINGHAM, material.ARCTAN])
@pytest.mark.parametrize("v", [3e-12, 1e-9, 28e-6, -28e-6, 1e-2])
def test_slope_matches_finite_difference(law, v):
    p = kvec(law=law)
    # Bingham is linear on each side of 0: a wide step avoids round-off.
    h = abs(v) * (0.5 if law == material.BINGHAM else 1e-6)
    fd = (material.stress(v + h, p) - material.stress(v - h, p)) / (2 * h)
    assert material.stress_slope(v, p) == pytest.approx(fd, rel=1e-6)


def test_slot_constants_are_used():
    p = kvec(law=material.ARCTAN, crossover_speed=2e-11)
    assert p[I_LAW] == material.ARCTAN and p[I_VC] == 2e-11


def test_the_kernels_arctan_is_the_librarys_within_an_ulp():
    """``material.atan`` sums the series in 1/x above ``ATAN_FAR``: against ``math.atan`` over
    twelve decades either side and through the switch, never more than an ulp apart, and the
    same double in nearly every case."""
    from numba import njit

    f = njit(lambda x: material.atan(x))
    far = np.logspace(np.log10(material.ATAN_FAR), 15, 20001)
    xs = np.concatenate([far, -far, np.linspace(-2e3, 2e3, 4001), [0.0, 1e-300, -0.5]])
    ref = np.array([math.atan(x) for x in xs])
    got = np.array([f(x) for x in xs])
    ulps = np.abs(got - ref) / np.spacing(np.abs(ref))
    assert np.max(ulps) <= 1.0
    assert np.mean(ulps == 0.0) > 0.999
