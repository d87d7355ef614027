"""Speeds on the slow manifold, interpolated where a straight line is within their tolerance."""

import numpy as np
import pytest

from lfa_sim.numerics import kernels
from lfa_sim.physics.parameters import Parameters
from lfa_sim.trajectory import initial_state, simulate
from lfa_sim.trajectory.run import Run


@pytest.mark.parametrize("law", ["bingham", "arctan"])
def test_interpolated_speeds_are_the_exact_inversion_within_their_tolerance(law):
    # stick-slip (fig6's operating point) on the quasistatic tier: stick, slips, and the edges
    r = Run(Parameters(law=law), 7.2e-3, 28e-6, model="quasistatic", rtol=1e-6)
    y = r.advance_states(50_000, include_start=True)
    x1, z = np.ascontiguousarray(y[:, 0]), np.ascontiguousarray(y[:, 1])
    exact = kernels.quasistatic_speeds(x1, z, r.k)
    fast = r.speeds(y[:, 0], y[:, 1])
    tol = kernels.SPEED_TOL * r.rtol * r.speed_scale
    assert np.ptp(exact) > 1e3 * tol  # slips happened
    assert np.max(np.abs(fast - exact)) <= 2 * tol


@pytest.mark.parametrize("law", ["bingham", "arctan"])
def test_the_quasistatic_tiers_speeds_come_with_its_states(law):
    # simulate's quasistatic run solves for its speeds while DOPRI5 writes the states: against
    # the law's exact inversion at every sample (the start's included) and against Run.speeds
    p = Parameters(law=law)
    tr = simulate(p, 7.2e-3, 28e-6, 5.0, model="quasistatic", rtol=1e-6)
    x1, z = np.ascontiguousarray(tr.spring_extension), np.ascontiguousarray(tr.penetration_depth)
    r = Run(p, 7.2e-3, 28e-6, model="quasistatic", rtol=1e-6)
    exact = kernels.quasistatic_speeds(x1, z, r.k)
    tol = kernels.SPEED_TOL * r.rtol * r.speed_scale
    assert x1.size == 50_001 and np.all(np.isfinite(tr.sliding_speed))
    assert np.ptp(exact) > 1e3 * tol  # stick and slips
    assert np.max(np.abs(tr.sliding_speed - exact)) <= 2 * tol
    assert np.max(np.abs(tr.sliding_speed - r.speeds(x1, z))) <= 4 * tol


def test_true_stick_on_the_reduced_tier_matches_a_tight_run():
    # the tip loads a soft spring for 20 s without slipping: the manifold phase's speeds are
    # interpolated; against a run at 1e-10 they agree to the run's own tolerance
    p = Parameters(k_l=7.0)
    y0 = initial_state(p, 150e-3, 1e-6, start="rest")
    a = simulate(p, 150e-3, 1e-6, 20.0, model="reduced", rtol=1e-6, y0=y0)
    b = simulate(p, 150e-3, 1e-6, 20.0, model="reduced", rtol=1e-10, y0=y0)
    assert np.max(np.abs(a.sliding_speed - b.sliding_speed)) < 1e-6 * 1e-6
    assert np.max(np.abs(a.lateral_force - b.lateral_force)) < 1e-5 * np.ptp(b.lateral_force)


def test_radau_rejects_fewer_steps_at_loose_tolerance():
    # fig6 at rtol 1e-3: the stage iterations that failed after a step grew were 518 of 526
    # rejections (38% of the steps) before the growth was held by the contraction rate, and
    # 23% were rejected while a pessimistic prediction abandoned iterations that converge, and
    # 11-14% (round-off moves it) while a step followed one whose iteration converged slowly
    p = Parameters(R=4e-6)
    tr = simulate(p, 7.2e-3, 28e-6, 20.0, model="reduced", rtol=1e-3)
    assert tr.stats["rejected"] / tr.stats["steps"] < 0.15
    # and the run is as accurate as the tolerance asks: against one at 1e-8
    ref = simulate(p, 7.2e-3, 28e-6, 20.0, model="reduced", rtol=1e-8)
    err = np.max(np.abs(tr.lateral_force - ref.lateral_force)) / np.ptp(ref.lateral_force)
    assert err < 0.05


def _one_step(x1_coeffs, z_coeffs, n=4001, c_v=1):
    """One DOPRI5 step's samples written by ``_write_step`` into a fresh column-major block:
    ``(block, ext, p, v_tol)`` at fig6's operating point."""
    from lfa_sim.numerics.dopri import _write_step
    from lfa_sim.physics import material
    from lfa_sim.physics.parameters import kernel_vector

    p = kernel_vector(Parameters(), 7.2e-3, 28e-6, material.ARCTAN)
    y_out = np.full((n, 3), np.nan, order="F")
    C = np.array([x1_coeffs, z_coeffs]).T.copy()  # (4, 2): theta^1..theta^4 per state
    y = np.array([-2e-6, 3e-7, 0.0, 0.0])  # x1 (m), z (m): stuck (v about 6e-12 m/s)
    ext = np.array([np.inf, -np.inf])
    v_tol = 1e-3 * 1e-6 * 28e-6
    _write_step(y_out, 0, n, 0.0, 1.0 / (n - 1), y, C, 2, c_v, 28e-6, p, v_tol, -1.0, ext)
    return y_out, ext, p, v_tol


@pytest.mark.parametrize(
    ("x1_coeffs", "straight"),
    [
        ([1e-9, 0.0, 0.0, 0.0], True),  # a stick that hardly loads: the speeds are one straight line
        ([-1.5e-5, 2e-6, 0.0, 0.0], False),  # through the arctan law's knee into slip: bisected
    ],
)
def test_a_manifold_step_writes_its_speeds_within_their_tolerance(x1_coeffs, straight):
    # the manifold phase writes x1, z and the speeds of a step in one pass; the speeds against
    # the law's exact inversion at every sample, the extremes against the block's own
    y_out, ext, p, v_tol = _one_step(x1_coeffs, [1e-10, 0.0, 0.0, 0.0])
    exact = kernels.quasistatic_speeds(y_out[:, 0].copy(), y_out[:, 2].copy(), p)
    v = y_out[:, 1] + 28e-6
    assert np.all(np.isfinite(y_out))
    # which path the step took: the straight line through the ends, at the middle sample
    mid = (exact.size - 1) // 2
    line = exact[0] + (exact[-1] - exact[0]) * mid / (exact.size - 1)
    assert (abs(exact[mid] - line) <= v_tol) == straight
    assert np.max(np.abs(v - exact)) <= 2 * v_tol
    assert ext[1] == y_out[:, 2].max()
    assert ext[0] <= np.min(np.abs(exact)) + 2 * v_tol
    assert ext[0] >= np.min(np.abs(exact)) - 2 * v_tol


def test_a_manifold_step_finds_a_depth_peak_inside_it():
    # z rises and falls within the step (its quartic is not monotone): the largest depth is
    # the largest sample, not an end's
    y_out, ext, _, _ = _one_step([1e-9, 0.0, 0.0, 0.0], [4e-9, -4e-9, 0.0, 0.0])
    z = y_out[:, 2]
    assert z.argmax() not in (0, z.size - 1)
    assert ext[1] == z.max()
    # and without the speeds (the quasistatic tier): the same z, column 1 untouched
    y2, ext2, _, _ = _one_step([1e-9, 0.0, 0.0, 0.0], [4e-9, -4e-9, 0.0, 0.0], c_v=-1)
    assert np.array_equal(y2[:, 2], z) and ext2[1] == ext[1]
    assert np.all(np.isnan(y2[:, 1]))
