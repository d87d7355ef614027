"""The compiled integrators: tableaus, convergence, tiers against each other, energy balance."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lfa_sim.numerics import rodas, tableaus
from lfa_sim.numerics.reference import radau_reference
from lfa_sim.physics import material, steady
from lfa_sim.physics.parameters import Parameters, kernel_vector
from lfa_sim.trajectory import analyse, initial_state, simulate, state_scales


def test_dopri_tableau_order_conditions():
    A, b, c = tableaus.DOPRI_A[:6, :6], tableaus.DOPRI_B[:6], tableaus.DOPRI_C[:6]
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)
    for k in range(5):  # bushy-tree conditions sum b c^k = 1/(k+1), up to order 5
        assert b @ c**k == pytest.approx(1 / (k + 1), rel=1e-13)
    assert b @ (A @ c) == pytest.approx(1 / 6, rel=1e-13)
    assert b @ (A @ c**3) == pytest.approx(1 / 20, rel=1e-13)
    # the embedded weights are 4th order: b_hat = b - e
    bh = np.append(b, 0.0) - tableaus.DOPRI_E
    ch = np.append(c, 1.0)
    for k in range(4):
        assert bh @ ch**k == pytest.approx(1 / (k + 1), rel=1e-12)
    # dense output reproduces the step's end: sum_j P_ij = b_i
    np.testing.assert_allclose(tableaus.DOPRI_P.sum(axis=1), np.append(b, 0.0), atol=1e-14)


def _rodas_fixed_step(f, J, y0, T, N):
    y = np.array(y0, float)
    h = T / N
    for _ in range(N):
        M = np.eye(len(y)) / (tableaus.RODAS_GAMMA * h) - J(y)
        K = np.zeros((6, len(y)))
        for s in range(6):
            u = y + tableaus.RODAS_A[s, :s] @ K[:s]
            K[s] = np.linalg.solve(M, f(u) + tableaus.RODAS_C[s, :s] @ K[:s] / h)
        y = u + K[5]
    return y


def test_rodas_tableau_is_fourth_order():
    def f(y):
        return np.array([y[1], -np.sin(y[0]) - 0.3 * y[1] ** 3])

    def J(y):
        return np.array([[0, 1], [-np.cos(y[0]), -0.9 * y[1] ** 2]])

    ref = solve_ivp(lambda t, y: f(y), (0, 2), [1.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    errs = [np.abs(_rodas_fixed_step(f, J, [1.0, 0.0], 2.0, n) - ref).max() for n in (20, 40, 80)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 3.9)


def test_compiled_lu_solves():
    rng = np.random.default_rng(3)
    for n in (2, 3, 4, 6):
        A = rng.normal(size=(n, n))
        b = rng.normal(size=n)
        M = A.copy()
        piv = np.zeros(n, np.int64)
        assert rodas.lu_factor(M, piv)
        x = b.copy()
        rodas.lu_solve(M, piv, x)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def fig6_reference():
    p = Parameters()
    y0 = initial_state(p, 7.2e-3, 28e-6)
    sc = state_scales(p, 7.2e-3, 28e-6)
    t = np.arange(30001) / 1e4
    k = kernel_vector(p, 7.2e-3, 28e-6, material.ARCTAN)
    return t, radau_reference(k, y0, 3.0, t, 1e-11, np.array([sc["x1"], sc["v"], sc["z"]]) * 1e-11)


def test_reduced_tier_converges_to_an_independent_reference(fig6_reference):
    t, ref = fig6_reference
    errs = []
    for rtol in (1e-5, 1e-7, 1e-9):
        tr = simulate(Parameters(), 7.2e-3, 28e-6, 3.0, model="reduced", rtol=rtol)
        errs.append(np.abs(tr.spring_extension - ref[0]).max() / np.ptp(ref[0]))
        assert tr.energy_residual < 100 * rtol
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-5


def test_tiers_agree_where_inertia_does_not_matter():
    # Steady sliding (stable): all tiers must relax to the same closed-form state.
    p = Parameters()
    fn, vs = 0.5e-3, 28e-6
    st = steady.steady_state(p, fn, vs)
    for model in ("full", "reduced", "quasistatic"):
        tr = simulate(p, fn, vs, 5.0, model=model, rtol=1e-9)
        res = analyse(tr)
        assert res["regime"] == "steady"
        assert tr.lateral_force[-1] == pytest.approx(float(st.friction_force), rel=1e-5)
        assert tr.penetration_depth[-1] == pytest.approx(float(st.penetration_depth), rel=1e-5)
        assert tr.energy_residual < 1e-6


def test_full_and_reduced_limit_cycles_agree():
    res = {}
    for model in ("full", "reduced"):
        res[model] = analyse(simulate(Parameters(), 7.2e-3, 28e-6, 10.0, model=model, rtol=1e-8))
    assert res["reduced"]["regime"] == "stick-slip"
    assert res["full"]["period_s"] == pytest.approx(res["reduced"]["period_s"], rel=1e-4)
    assert res["full"]["lateral_force_max_N"] == pytest.approx(
        res["reduced"]["lateral_force_max_N"], rel=1e-4
    )


@pytest.mark.parametrize("side,expect", [(0.999, "steady"), (1.001, "stick-slip")])
def test_growth_or_decay_near_the_boundary(side, expect):
    from lfa_sim.physics import stability

    p = Parameters()
    fb, _ = stability.stability_boundary(p, [28e-6])
    fn = float(fb[0]) * side
    lam = stability.eigenvalues(p, fn, 28e-6)[0]
    tr = simulate(p, fn, 28e-6, 40.0, model="reduced", rtol=1e-9, perturbation=1e-4)
    # amplitude of F_l over the first and last 5 s: growth factor against exp(Re(lambda) dt)
    n = tr.time.size
    a0 = np.ptp(tr.lateral_force[n // 8 : n // 4])
    a1 = np.ptp(tr.lateral_force[-n // 8 :])
    measured = np.log(a1 / a0) / (tr.time[-n // 16] - tr.time[3 * n // 16])
    assert np.sign(measured) == np.sign(lam.real)
    assert measured == pytest.approx(lam.real, rel=0.2)
    # 40 s are short against the growth or decay time (about 260 s): the run does not name a
    # regime; one of twice that time does
    res = analyse(tr)
    assert res["regime"] == "undetermined" and "slowest growth or decay time" in res["regime_why"]
    long = simulate(p, fn, 28e-6, 2.2 / abs(lam.real), model="reduced", rtol=1e-9, perturbation=1e-4,
                    sample_rate=200.0)  # fmt: skip
    assert analyse(long)["regime"] == expect


def test_solver_failure_is_an_error_not_a_truncated_trace():
    from lfa_sim.errors import SolverError

    with pytest.raises(SolverError):
        simulate(Parameters(), 7.2e-3, 28e-6, 20.0, model="reduced", rtol=1e-6, max_steps=10)


def test_radau_tableau_is_the_order_5_collocation_method():
    A, c = tableaus.RADAU_A, tableaus.RADAU_C
    b = A[-1]  # stiffly accurate: the last stage is the solution
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)
    for k in range(5):  # quadrature of order 2s - 1 = 5
        assert b @ c**k == pytest.approx(1 / (k + 1), rel=1e-13)
    for k in range(3):  # stage order 3 (the collocation conditions C(3))
        np.testing.assert_allclose(A @ c**k, c ** (k + 1) / (k + 1), rtol=1e-13)
    # the dense output interpolates the stages: V P = I with V[i, k] = c_i^(k+1)
    V = np.vander(c, 4, increasing=True)[:, 1:]
    np.testing.assert_allclose(V @ tableaus.RADAU_P, np.eye(3), atol=1e-13)
    # the real eigenvalue of A^-1 used by the error estimate
    lam = np.linalg.eigvals(np.linalg.inv(A))
    assert np.min(np.abs(lam - tableaus.RADAU_MU)) < 1e-12


def test_radau_and_rodas_agree_on_the_fig6_cycle():
    p = Parameters()
    a = simulate(p, 7.2e-3, 28e-6, 3.0, model="reduced", rtol=1e-10, method="radau")
    b = simulate(p, 7.2e-3, 28e-6, 3.0, model="reduced", rtol=1e-11, method="rodas")
    assert np.max(np.abs(a.lateral_force - b.lateral_force)) < 1e-6 * np.ptp(b.lateral_force)
    assert np.max(np.abs(a.penetration_depth - b.penetration_depth)) < 1e-6 * np.ptp(b.penetration_depth)


def test_radau_error_tracks_the_tolerance():
    """Global error against the independent reference shrinks with rtol (no order collapse)."""
    p = Parameters()
    fn, vs = 7.2e-3, 40e-6
    y0 = initial_state(p, fn, vs)
    t_out = np.arange(20001) / 1e4
    sc = state_scales(p, fn, vs)
    ref = radau_reference(
        kernel_vector(p, fn, vs, material.ARCTAN),
        y0,
        2.0,
        t_out,
        1e-12,
        np.array([sc["x1"], sc["v"], sc["z"]]) * 1e-12,
    )
    errs = []
    for rtol in (1e-5, 1e-7, 1e-9):
        tr = simulate(p, fn, vs, 2.0, model="reduced", rtol=rtol, y0=y0)
        errs.append(np.max(np.abs(tr.lateral_force + p.k_l * ref[0])) / np.ptp(p.k_l * ref[0]))
    assert errs[0] > 10 * errs[1] > 100 * errs[2]
    assert errs[2] < 1e-7


def test_radau_from_python_compiles_once():
    # radau_integrate takes its tier as a constant: called from Python with an int it compiled
    # again on every call; the per-tier entries compile once (and load from the cache after)
    from numba.core import event

    from lfa_sim.trajectory.rate_state import LoadPoint, velocity_steps

    p = Parameters()
    rs = Parameters(law="aging", mu0=0.6, a=0.005, b=0.01, d_c=1e-5, v_ref=1e-6)
    load = LoadPoint((1e-6, 1e-5), (0.0, 1.0), 2.0, 100.0)

    def runs():
        simulate(p, 7.2e-3, 28e-6, 0.01, model="full")
        velocity_steps(rs, 1.0, 1e3, load, "quasistatic", 1e-8)
        velocity_steps(rs, 1.0, 1e3, load, "inertial", 1e-8)

    runs()
    with event.install_recorder("numba:compile") as rec:
        runs()
    assert [ev.data["dispatcher"].py_func.__name__ for _, ev in rec.buffer if ev.is_start] == []
