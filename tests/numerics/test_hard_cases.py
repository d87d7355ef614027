"""Hard cases of the time integration: each finite and bounded, converging under
tolerance refinement, the tiers agreeing within the error the plan estimates,
and the energy balance closed.

Independent checks used here: closed forms (a standing tip loads its spring
linearly and creeps into the film by Eq. 26 at x_dot = 0; a free tip in the
full tier falls under F_n alone), the v_c -> 0 limit against the exact
Bingham tier, and linear stability for the sign of growth.
"""

import itertools
import math
import tracemalloc

import numpy as np
import pytest

from lfa_sim.physics import stability, steady
from lfa_sim.physics.contact import friction_area
from lfa_sim.physics.parameters import Parameters
from lfa_sim.trajectory import Run, analyse, simulate


def rel_diff(a, b):
    """Largest difference relative to the range of ``b`` (or 1e-3 of its size if flat)."""
    scale = max(np.ptp(b), 1e-3 * np.max(np.abs(b)), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


def assert_sane(tr, p):
    for arr in (tr.lateral_force, tr.penetration_depth, tr.sliding_speed):
        assert np.all(np.isfinite(arr))
    assert tr.penetration_depth.min() > -1e-12  # never above the surface by more than 1 pm
    # the energy balance closes to the order of the tolerance asked for
    assert tr.energy_residual < 20 * tr.stats["rtol"]


# -- regularisation: crossover speeds from 1e-11 down to 1e-17 m/s --------------------------

STICK_SCENE = dict(normal_force=7.2e-3, drive_speed=28e-6, duration=30.0)  # k_l = 7: true stick


@pytest.fixture(scope="module")
def bingham_cycle():
    p = Parameters(k_l=7.0)
    return simulate(p, model="quasistatic", rtol=1e-10, **STICK_SCENE)


@pytest.fixture(scope="module")
def crossover_runs():
    out = {}
    for vc in (1e-11, 1e-13, 1e-15, 1e-17):
        p = Parameters(k_l=7.0, crossover_speed=vc)
        tols = (1e-7, 1e-9, 1e-11)
        out[vc] = {rtol: simulate(p, model="reduced", rtol=rtol, **STICK_SCENE) for rtol in tols}
    return out


@pytest.mark.parametrize("vc", [1e-11, 1e-13, 1e-15, 1e-17])
def test_crossover_speed_finite_converged_and_balanced(crossover_runs, vc):
    runs = crossover_runs[vc]
    p = Parameters(k_l=7.0, crossover_speed=vc)
    for tr in runs.values():
        assert_sane(tr, p)
        # the tip really sticks: the slowest speed is on the scale of v_c, and never backwards
        assert 0 < tr.sliding_speed.min() < 100 * vc
    # converging under refinement, to 1e-3 of the range at every sample of 30 s
    # (the slip onset out of true stick is a sharp threshold: the hardest part)
    for what in ("lateral_force", "penetration_depth"):
        fine = getattr(runs[1e-11], what)
        e7 = rel_diff(getattr(runs[1e-7], what), fine)
        e9 = rel_diff(getattr(runs[1e-9], what), fine)
        assert e9 < 1e-3 and e9 < 0.1 * e7 + 1e-7


def test_crossover_speed_converges_to_exact_bingham(crossover_runs, bingham_cycle):
    """As v_c -> 0 the arctan runs converge, and to the exact-stick tier up to the
    inertia it drops (measured here against the default v_c: the regularisation adds
    nothing beyond it)."""
    diffs = [
        rel_diff(crossover_runs[vc][1e-9].lateral_force, crossover_runs[vc2][1e-9].lateral_force)
        for vc, vc2 in [(1e-11, 1e-13), (1e-13, 1e-15), (1e-15, 1e-17)]
    ]
    assert diffs[0] > diffs[1] > diffs[2]  # a converging sequence in v_c
    tr = crossover_runs[1e-17][1e-9]
    inertia = rel_diff(crossover_runs[1e-11][1e-9].lateral_force, bingham_cycle.lateral_force)
    assert rel_diff(tr.lateral_force, bingham_cycle.lateral_force) < 1.2 * inertia + 1e-3
    assert rel_diff(tr.penetration_depth, bingham_cycle.penetration_depth) < 1.2 * inertia + 1e-3


# -- true stick: v_s = 1 um/s, k_l = 7 N/m, F_n = 150 mN ---------------------------------


def creep_time(p, fn, z_start, z):
    """Closed form of Eq. (26) at x_dot = 0: ``z_dot = (L/eta)(F_n/(2 pi R z) - sigma0)``."""
    rate = p.L / p.eta * p.sigma0
    ze = fn / (2 * math.pi * p.R * p.sigma0)
    return (-(z - z_start) - ze * np.log((ze - z) / (ze - z_start))) / rate


@pytest.mark.parametrize("model", ["reduced", "quasistatic", "full"])
def test_true_stick_against_closed_forms(model):
    p = Parameters(k_l=7.0)
    fn, vs = 150e-3, 1e-6
    tr = simulate(p, fn, vs, 20.0, model=model, start="rest", rtol=1e-8)
    assert np.all(np.isfinite(tr.lateral_force)) and tr.energy_residual < 1e-6
    assert tr.warnings  # 150 mN on a 4 um tip leaves the film: the run says so
    # the tip stands: the spring loads at k_l v_s
    expect = p.k_l * vs * tr.time
    assert np.max(np.abs(tr.lateral_force - expect)) < 1e-5 * expect[-1]
    # and creeps into the film at x_dot = 0
    z = tr.penetration_depth
    t_closed = creep_time(p, fn, z[0], z[1:])
    assert np.max(np.abs(t_closed - tr.time[1:])) < 1e-4 * tr.time[-1]


# -- the smallest load: F_n = 400 nN, depth close to z0 -----------------------------------


def test_smallest_load_near_z0():
    p = Parameters()
    fn, vs = 400e-9, 28e-6
    z_ss = float(steady.steady_depth(p, fn, vs))
    assert z_ss < 10 * p.z0  # the case is what it claims to be
    runs = {rtol: simulate(p, fn, vs, 2.0, model="reduced", rtol=rtol) for rtol in (1e-6, 1e-7, 1e-9)}
    for tr in runs.values():
        assert_sane(tr, p)
        assert tr.penetration_depth.min() > 0.5 * p.z0
    # the depth moves by a pm only: judge it against its values, as the tolerance does
    err = {
        rtol: np.max(np.abs(runs[rtol].penetration_depth / runs[1e-9].penetration_depth - 1))
        for rtol in (1e-6, 1e-7)
    }
    assert err[1e-6] < 1e-6 and err[1e-7] < err[1e-6] / 5
    # the massless tier agrees to 1e-3 of the values (the depth barely moves: its
    # range is a pm, so compare against the values, not the range)
    qs = simulate(p, fn, vs, 2.0, model="quasistatic", rtol=1e-9)
    ref = runs[1e-9]
    assert np.max(np.abs(qs.penetration_depth / ref.penetration_depth - 1)) < 1e-3
    assert np.max(np.abs(qs.lateral_force / ref.lateral_force - 1)) < 1e-3
    # steady sliding here is stable: the perturbed run settles on Eq. (27)
    assert stability.is_stable(p, fn, vs)
    assert runs[1e-9].penetration_depth[-1] == pytest.approx(z_ss, rel=1e-4)


# -- a load drop that takes the tip out of contact ----------------------------------------


def test_load_drop_loses_contact_and_lands_again():
    p = Parameters()
    run = Run(p, 7.2e-3, 28e-6, model="reduced", rtol=1e-8)
    run.advance(1000)
    run.set_normal_force(-1e-3)  # the loop pulls the tip off
    _, y = run.advance(2000)
    x1, v, z = run.columns(y)
    assert np.all(np.isfinite(y))
    lost = np.nonzero(z <= 0)[0]
    assert lost.size > 0 and z.min() > -1e-12  # out of contact, held at the surface
    # out of contact nothing resists the spring: the tip swings at sqrt(k_l/m) about the drive
    after = slice(lost[0] + 1, None)
    energy = 0.5 * p.k_l * x1[after] ** 2 + 0.5 * p.m * (v[after] - run.drive_speed) ** 2
    assert np.ptp(energy) < 1e-6 * energy.mean()  # in the drive's frame it is a free oscillator
    assert run.energy_residual < 1e-6
    run.set_normal_force(7.2e-3)  # and lands again
    _, y = run.advance(20000)
    _, _, z = run.columns(y)
    assert z[-1] > 1e-9 and np.all(np.isfinite(y))
    assert run.energy_residual < 1e-6


def test_load_drop_in_the_full_tier_follows_free_flight():
    p = Parameters()
    run = Run(p, 7.2e-3, 28e-6, model="full", rtol=1e-9)
    run.advance(1000)
    run.set_normal_force(-1e-3)
    _, y = run.advance(2000)
    z, zdot = y[:, 2], y[:, 3]
    i = np.nonzero(z < 0)[0][0] + 1
    t = (np.arange(y.shape[0]) - i) / run.sample_rate
    free = z[i] + zdot[i] * t[i:] + 0.5 * (-1e-3 / p.m) * t[i:] ** 2
    assert np.max(np.abs(z[i:] - free)) < 1e-6 * np.max(np.abs(free))


def test_quasistatic_tier_refuses_to_lose_contact():
    run = Run(Parameters(), 7.2e-3, 28e-6, model="quasistatic")
    with pytest.raises(Exception, match="normal_force.*inertia"):
        run.set_normal_force(-1e-3)


# -- sweeps: R 0.1-100 um, k_l 7-1000 N/m, v_s 1 um/s - 1 mm/s ----------------------------


@pytest.mark.parametrize(
    "R,k_l,vs", list(itertools.product((0.1e-6, 4e-6, 100e-6), (7.0, 137.0, 1000.0), (1e-6, 28e-6, 1e-3)))
)
def test_sweep_finite_converged_balanced(R, k_l, vs):
    p = Parameters(R=R, k_l=k_l)
    runs = [simulate(p, 7.2e-3, vs, 2.0, model="reduced", rtol=rtol) for rtol in (1e-6, 1e-8, 1e-10)]
    for tr in runs:
        assert np.all(np.isfinite(tr.lateral_force)) and np.all(np.isfinite(tr.penetration_depth))
        assert tr.penetration_depth.min() > 0
        assert tr.energy_residual < 20 * tr.stats["rtol"]
        # bounded: the spring never carries much more than the friction of the deepest,
        # fastest contact that occurred
        s_max = p.sigma0 + p.eta * np.max(np.abs(tr.sliding_speed)) / p.L
        f_max = s_max * friction_area(np.max(tr.penetration_depth), p.R, p.c)
        assert np.max(np.abs(tr.lateral_force)) < 1.5 * f_max
    coarse = rel_diff(runs[0].lateral_force, runs[2].lateral_force)
    fine = rel_diff(runs[1].lateral_force, runs[2].lateral_force)
    assert fine < 1e-3
    assert fine <= coarse or coarse < 1e-7


# -- one simulated hour: no drift, bounded memory -----------------------------------------


def test_one_simulated_hour_no_drift_bounded_memory():
    p = Parameters()
    fn, vs = 7.2e-3, 28e-6  # stick-slip, period 1.18 s: ~3000 cycles
    run = Run(p, fn, vs, model="reduced", rtol=1e-7)
    block = 10_000  # 1 s at 10 kHz
    first = last = None
    tracemalloc.start()
    peaks = []
    for s in range(3600):
        _, y = run.advance(block)
        if s == 20:
            first = y[:, 0].copy()
        if s == 3599:
            last = y[:, 0].copy()
        if s % 600 == 599:
            peaks.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    assert run.samples == 36_000_000
    assert max(peaks) < 5e6  # bytes still held: about one block, not the hour
    assert max(peaks) - min(peaks) < 1e6
    # the limit cycle an hour on is the limit cycle after 20 s
    fl_a, fl_b = -p.k_l * first, -p.k_l * last
    assert fl_b.max() == pytest.approx(fl_a.max(), rel=1e-4)
    assert fl_b.min() == pytest.approx(fl_a.min(), rel=1e-4)
    assert run.energy_residual < 1e-5


def test_growth_either_side_of_the_boundary_at_a_tenth_of_a_percent():
    p = Parameters()
    vs = 28e-6
    fb = float(stability.stability_boundary(p, [vs])[0][0])
    growth = {}
    for side, f in (("above", fb * 1.001), ("below", fb * 0.999)):
        tr = simulate(p, f, vs, 40.0, model="reduced", rtol=1e-10, perturbation=1e-4)
        growth[side] = analyse(tr)["amplitude_growth"]
    assert growth["above"] > 1.0 > growth["below"]
