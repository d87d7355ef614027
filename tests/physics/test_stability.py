"""Linear stability of steady sliding, and the claims of Sec. IV B 2 (Fig. 8)."""

import numpy as np
import pytest
from scipy.optimize import brentq

from lfa_sim.physics import material, stability, steady, systems
from lfa_sim.physics.parameters import Parameters, kernel_vector

V_GRID = np.geomspace(1e-8, 1e-3, 41)


def boundary(p, v=V_GRID):
    """Boundary load per speed; +inf where stable over the whole 400 nN-150 mN range."""
    f, low = stability.stability_boundary(p, v)
    assert not low.any()
    return np.where(np.isnan(f), np.inf, f)


@pytest.mark.parametrize("fn,vs", [(7.2e-3, 28e-6), (1e-3, 1e-6), (50e-3, 3e-4), (1e-6, 1e-8)])
def test_steady_jacobian_is_the_kernel_jacobian_at_the_critical_point(fn, vs):
    # Two routes: the closed-form Jacobian at steady state, and the reduced
    # tier's kernel Jacobian (itself checked against finite differences)
    # evaluated at the steady state, with the Bingham law.
    p = Parameters()
    st = steady.steady_state(p, fn, vs)
    k = kernel_vector(p, fn, vs, material.BINGHAM)
    J = np.zeros((3, 3))
    y = np.array([float(st.spring_extension), 0.0, float(st.penetration_depth)])
    systems.reduced_jac(0.0, y, k, J)
    np.testing.assert_allclose(stability.steady_jacobian(p, fn, vs), J, rtol=1e-12, atol=0)


def test_eigenvalues_at_fig6_point_match_the_issue_statement():
    # "an eigenvalue near -2.5e6 1/s beside a slow unstable pair near 1.2 +- 6.0i 1/s"
    lam = stability.eigenvalues(Parameters(), 7.2e-3, 28e-6)
    assert lam[0].real == pytest.approx(1.2, abs=0.05) and abs(lam[0].imag) == pytest.approx(6.0, abs=0.05)
    assert lam[2].real == pytest.approx(-2.5e6, rel=0.02)
    assert not stability.is_stable(Parameters(), 7.2e-3, 28e-6)


def test_hurwitz_criterion_agrees_with_eigenvalues(rng):
    p = Parameters()
    fn = 10 ** rng.uniform(np.log10(400e-9), np.log10(150e-3), 4000)
    vs = 10 ** rng.uniform(-9, -2, 4000)
    by_eig = np.all(stability.eigenvalues(p, fn, vs).real < 0, axis=-1)
    by_hurwitz = stability.is_stable(p, fn, vs)
    margin = np.abs(stability.hurwitz_margin(p, fn, vs))
    clear = margin > 1e-9  # away from the boundary, where eigen-solvers round
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(by_eig[clear], by_hurwitz[clear])
    # and the coefficients are those of the characteristic polynomial
    A, B, C = stability.characteristic_coefficients(p, fn[:50], vs[:50])
    lam = stability.eigenvalues(p, fn[:50], vs[:50])
    np.testing.assert_allclose(-lam.sum(axis=-1).real, A, rtol=1e-8)
    np.testing.assert_allclose(-np.prod(lam, axis=-1).real, C, rtol=1e-6)


def test_boundary_is_refined_to_the_requested_precision():
    p = Parameters()
    v = np.array([1e-6, 1e-5, 2.8e-5, 3e-4])
    f, low = stability.stability_boundary(p, v, rtol=1e-6)
    assert np.all(np.isfinite(f)) and not low.any()
    assert np.all(stability.is_stable(p, f * (1 - 2e-6), v))
    assert not np.any(stability.is_stable(p, f * (1 + 1e-9), v))


def test_boundary_reports_null_and_lower_limit():
    # k_l = 1000 at very low speed: stable over the whole LFA force range
    f, low = stability.stability_boundary(Parameters(k_l=1000.0), [1e-8], force_range=(400e-9, 50e-3))
    assert np.isnan(f[0]) and not low[0]
    # soft spring, small tip, low yield stress: unstable already at 400 nN
    p = Parameters(k_l=7.0, R=0.1e-6, sigma0=1e6)
    f, low = stability.stability_boundary(p, [1e-5])
    assert low[0] and f[0] == 400e-9 and not stability.is_stable(p, 400e-9, 1e-5)


# ----------------------------------------------------------------------------
# The paper's claims, each computed, none hard-coded.
# ----------------------------------------------------------------------------
def test_fig6_operating_point_is_unstable():
    assert not stability.is_stable(Parameters(), 7.2e-3, 28e-6)


def test_above_10um_s_instability_with_load_lower_speed_smaller_tip():
    v = np.geomspace(10e-6, 1e-3, 30)
    fb = boundary(Parameters(), v)
    assert np.all(np.diff(fb) > 0)  # lower speed -> lower unstable load
    for R_small, R_large in [(2e-6, 4e-6), (4e-6, 8e-6), (8e-6, 16e-6)]:
        small, large = boundary(Parameters(R=R_small), v), boundary(Parameters(R=R_large), v)
        assert np.all((small < large) | np.isinf(large))
        assert np.isfinite(large).any()
    # and above the boundary it stays unstable: instability comes with increasing F_n
    p = Parameters()
    F = np.geomspace(1, 150e-3 / fb.max(), 25)[:, None] * fb[None, :]
    F = np.minimum(F, 150e-3)
    assert not stability.is_stable(p, F[1:], v[None, :]).any()


def test_increasing_k_l_stabilises():
    v = np.geomspace(1e-8, 1e-3, 120)
    F = np.geomspace(400e-9, 150e-3, 120)
    unstable = [~stability.stability_map(Parameters(k_l=k), v, F).stable for k in (7, 8, 137, 400, 1000)]
    for softer, stiffer in zip(unstable, unstable[1:]):
        assert np.all(softer[stiffer])  # every point unstable when stiff is unstable when soft
        assert softer.sum() > stiffer.sum()


def weakening_onset(p, vs):
    """Normal force at which dF_f/dv_s changes sign (closed form root, bisection)."""
    return brentq(lambda F: float(steady.steady_state(p, F, vs).dF_dv), 1e-12, 10.0, rtol=1e-12)


def test_soft_spring_boundary_nearly_coincides_with_weakening_onset():
    v = np.geomspace(1e-8, 1e-3, 11)
    onset = np.array([weakening_onset(Parameters(k_l=8.0), x) for x in v])
    ratio8 = boundary(Parameters(k_l=8.0), v) / onset
    ratio137 = boundary(Parameters(), v) / onset
    assert np.all(ratio8 >= 1.0)  # never unstable where velocity strengthening
    assert ratio8.max() < 1.2  # within 20 % over five decades of speed
    assert ratio137.max() > 5.0  # while the Table I spring is far from it
    # softer still hardly destabilises further
    assert np.all(boundary(Parameters(k_l=7.0), v) / boundary(Parameters(k_l=8.0), v) > 0.97)


def test_low_speed_restabilisation_more_so_at_high_k_l():
    rises = {}
    for k in (137.0, 400.0):
        fb = boundary(Parameters(k_l=k))
        i = int(np.nanargmin(fb))
        assert 0 < i < len(V_GRID) - 1  # an interior minimum ...
        assert np.all(np.diff(fb[: i + 1]) < 0)  # ... below which decreasing v_s stabilises
        rises[k] = fb[0] / fb[i]
    assert rises[400.0] > rises[137.0] > 1.2
    # and for the softest spring there is hardly any
    fb8 = boundary(Parameters(k_l=8.0))
    assert fb8[0] / np.nanmin(fb8) < 1.0001


def nose(p):
    """Drive speed and load of the boundary's minimum (the tip of the unstable region)."""
    v = np.geomspace(1e-8, 1e-3, 400)
    fb = boundary(p, v)
    i = int(np.nanargmin(fb))
    return v[i], fb[i]


@pytest.mark.parametrize("name,values", [("sigma0", [35e6, 70e6, 140e6]), ("eta", [10e6, 20e6, 40e6])])
def test_material_parameters_move_the_unstable_region(name, values):
    noses = [nose(Parameters(**{name: x})) for x in values]
    speeds = [n[0] for n in noses]
    loads = [n[1] for n in noses]
    assert speeds[0] > speeds[1] > speeds[2]  # to lower v_s ...
    assert loads[0] < loads[1] < loads[2]  # ... and higher F_n
    # at high speed the boundary moves up with the parameter
    hi = np.geomspace(1e-4, 1e-3, 5)
    assert np.all(
        boundary(Parameters(**{name: values[0]}), hi) < boundary(Parameters(**{name: values[2]}), hi)
    )


def test_velocity_strengthening_is_stable_for_every_spring():
    v = np.geomspace(1e-9, 1e-2, 200)
    F = np.geomspace(400e-9, 150e-3, 200)
    for k in (7.0, 8.0, 30.0, 137.0, 1000.0):
        m = stability.stability_map(Parameters(k_l=k), v, F)
        assert m.velocity_strengthening.any()
        assert np.all(m.stable[m.velocity_strengthening])


def test_map_marks_depths_outside_the_model():
    m = stability.stability_map(Parameters(), [1e-8, 1e-3], [1e-6, 150e-3])
    assert m.in_domain[0, 0] and not m.in_domain[1, 0]  # 150 mN at 10 nm/s: deeper than R
    assert np.all(m.penetration_depth[1] > m.penetration_depth[0])
