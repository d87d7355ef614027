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
    # 23% were rejected while a pessimistic prediction abandoned iterations that converge
    p = Parameters(R=4e-6)
    tr = simulate(p, 7.2e-3, 28e-6, 20.0, model="reduced", rtol=1e-3)
    assert tr.stats["rejected"] / tr.stats["steps"] < 0.15
    # and the run is as accurate as the tolerance asks: against one at 1e-8
    ref = simulate(p, 7.2e-3, 28e-6, 20.0, model="reduced", rtol=1e-8)
    err = np.max(np.abs(tr.lateral_force - ref.lateral_force)) / np.ptp(ref.lateral_force)
    assert err < 0.05
