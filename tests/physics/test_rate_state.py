"""The classical rate-and-state laws: published results, an independent solve, closed forms."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lfa_sim.config import schema
from lfa_sim.errors import ParameterError
from lfa_sim.numerics import kernels
from lfa_sim.numerics import ros2 as ros2_mod
from lfa_sim.physics import rate_state as rs
from lfa_sim.physics.parameters import I_FN, I_KL, I_TA, I_U0, I_UDOT, Parameters, kernel_vector
from lfa_sim.trajectory.rate_state import LoadPoint, velocity_steps

# rsfmodel's published velocity-step examples (its tests/rsf_tests.py): mu0 = 0.6, v0 = 1 um/s,
# the load point at 1 um/s, then at 10 um/s from t = 10 s; mu at t = 11, 12, ..., 40 s (before
# the step it is 0.6), to the 8 decimals published.  k in friction per um, D_c in um.
RSFMODEL = {
    "aging, one state": (
        "aging", 0.005, 1e-3, [(0.01, 10.0)],
        [0.60720485, 0.60186637, 0.58400910, 0.58563096, 0.58899543, 0.58998186, 0.58879751, 0.58803412,
         0.58825653, 0.58858313, 0.58860319, 0.58848625, 0.58844431, 0.58847472, 0.58849913, 0.58849522,
         0.58848506, 0.58848348, 0.58848674, 0.58848830, 0.58848756, 0.58848677, 0.58848680, 0.58848711,
         0.58848718, 0.58848710, 0.58848704, 0.58848706, 0.58848708, 0.58848708],
    ),
    "slip, one state": (
        "slip", 0.01, 1e-3, [(0.005, 10.0)],
        [0.60839299, 0.61462880, 0.61663335, 0.61451424, 0.61239234, 0.61152559, 0.61133979, 0.61138186,
         0.61145348, 0.61149781, 0.61151494, 0.61151781, 0.61151612, 0.61151421, 0.61151317, 0.61151282,
         0.61151279, 0.61151285, 0.61151290, 0.61151292, 0.61151293, 0.61151293, 0.61151293, 0.61151293,
         0.61151293, 0.61151293, 0.61151293, 0.61151293, 0.61151293, 0.61151293],
    ),
    "aging, two states": (
        "aging", 0.012, 3e-3, [(0.0185, 5.0), (0.0088, 50.0)],
        [0.61777816, 0.56719338, 0.57926411, 0.58134415, 0.57413530, 0.57495495, 0.57393578, 0.57211002,
         0.57140980, 0.57046462, 0.56953958, 0.56884951, 0.56819716, 0.56762505, 0.56715188, 0.56674236,
         0.56639610, 0.56610841, 0.56586767, 0.56566800, 0.56550353, 0.56536809, 0.56525698, 0.56516614,
         0.56509194, 0.56503146, 0.56498223, 0.56494220, 0.56490967, 0.56488327],
    ),
    "slip, two states": (
        "slip", 0.012, 8e-3, [(0.0185, 5.0), (0.0088, 50.0)],
        [0.57317487, 0.57620828, 0.57423257, 0.57241419, 0.57098114, 0.56981792, 0.56887496, 0.56810967,
         0.56748807, 0.56698283, 0.56657196, 0.56623767, 0.56596561, 0.56574412, 0.56556376, 0.56541686,
         0.56529720, 0.56519972, 0.56512029, 0.56505557, 0.56500283, 0.56495985, 0.56492482, 0.56489628,
         0.56487301, 0.56485404, 0.56483859, 0.56482599, 0.56481572, 0.56480735],
    ),
}  # fmt: skip


def params_of(law, a, states, mu0=0.6, v_ref=1e-6):
    kw = dict(law=law, mu0=mu0, a=a, b=states[0][0], d_c=states[0][1] * 1e-6, v_ref=v_ref)
    if len(states) > 1:
        kw.update(b2=states[1][0], d_c2=states[1][1] * 1e-6)
    return Parameters(**kw)


def rsfmodel_run(case, rtol=1e-11, sample_rate=1.0, model="quasistatic"):
    law, a, k, states, _ = RSFMODEL[case]
    p = params_of(law, a, states)
    # SI: F_n = 1 N, so k (friction per um) is k * 1e6 N/m
    load = LoadPoint((1e-6, 1e-5), (0.0, 10.0), 40.0, sample_rate)
    return p, velocity_steps(p, 1.0, k * 1e6, load, model, rtol)


@pytest.mark.parametrize("case", list(RSFMODEL))
def test_rsfmodel_published_velocity_steps_reproduced(case):
    _, r = rsfmodel_run(case)
    truth = np.array(RSFMODEL[case][4])
    assert r.ok and r.time.size == 41
    assert np.all(r.friction[:11] == pytest.approx(0.6, abs=1e-12))
    # published to 8 decimals: their rounding is 5e-9
    assert np.max(np.abs(r.friction[11:] - truth)) < 1e-8
    # the load point's travel, as rsfmodel gives it
    np.testing.assert_allclose(r.load_point_displacement[10:], 1e-5 + 1e-5 * np.arange(31), rtol=1e-12)


def independent(law, a, k_over_fn, states, v1, v2, t_step, t_end, t_eval):
    """The spring-slider in (mu, theta_i), from the equations, by scipy's Radau at rtol 1e-13."""

    def rhs(t, w, vlp):
        mu, th = w[0], w[1:]
        psi = 0.6 + sum(b * np.log(1e-6 * th[i] / dc) for i, (b, dc) in enumerate(states))
        v = 1e-6 * np.exp((mu - psi) / a)
        out = [k_over_fn * (vlp - v)]
        for i, (_, dc) in enumerate(states):
            x = v * th[i] / dc
            out.append(1.0 - x if law == "aging" else -x * np.log(x))
        return out

    mu_ss = 0.6 + (a - sum(b for b, _ in states)) * math.log(v1 / 1e-6)
    w0 = [mu_ss] + [dc / v1 for _, dc in states]
    kw = dict(method="Radau", rtol=1e-13, atol=1e-15)
    s1 = solve_ivp(rhs, (0, t_step), w0, args=(v1,), **kw)
    late = t_eval[t_eval >= t_step]
    s2 = solve_ivp(rhs, (t_step, t_end), s1.y[:, -1], args=(v2,), t_eval=late, **kw)
    early = t_eval[t_eval < t_step]
    s1e = solve_ivp(rhs, (0, t_step), w0, args=(v1,), t_eval=early, **kw) if early.size else None
    mu = np.concatenate([s1e.y[0] if s1e is not None else [], s2.y[0]])
    return mu


@pytest.mark.parametrize("law", ["aging", "slip"])
@pytest.mark.parametrize("n_states", [1, 2])
def test_against_an_independent_tight_solve(law, n_states):
    states = [(0.015, 2e-6), (0.004, 2e-5)][:n_states]
    a, fn, k = 0.01, 5e-3, 137.0
    p = Parameters(
        law=law, mu0=0.6, a=a, b=states[0][0], d_c=states[0][1], v_ref=1e-6,
        **({"b2": states[1][0], "d_c2": states[1][1]} if n_states == 2 else {}),
    )  # fmt: skip
    load = LoadPoint((3e-6, 3e-5), (0.0, 0.5), 3.0, 200.0)
    r = velocity_steps(p, fn, k, load, rtol=1e-12)
    mu = independent(law, a, k / fn, states, 3e-6, 3e-5, 0.5, 3.0, r.time)
    assert r.ok
    assert np.max(np.abs(r.friction - mu)) < 1e-10


def test_inertia_vanishes_with_the_mass():
    # the inertial tier goes over into the quasistatic one as m -> 0, linearly in m
    _, qs = rsfmodel_run("aging, one state", rtol=1e-12, sample_rate=10.0)
    errs = []
    for m in (1e-3, 1e-4, 1e-5):
        law, a, k, states, _ = RSFMODEL["aging, one state"]
        p = params_of(law, a, states).with_(m=m)
        load = LoadPoint((1e-6, 1e-5), (0.0, 10.0), 40.0, 10.0)
        r = velocity_steps(p, 1.0, k * 1e6, load, "inertial", 1e-12)
        errs.append(np.max(np.abs(r.friction - qs.friction)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[1] == pytest.approx(10.0, rel=0.2)
    assert errs[1] / errs[2] == pytest.approx(10.0, rel=0.2)


@pytest.mark.parametrize("law", ["aging", "slip"])
def test_steady_state_in_closed_form(law):
    p = Parameters(law=law, mu0=0.55, a=0.008, b=0.012, d_c=1e-6, b2=0.003, d_c2=5e-6, v_ref=2e-6)
    v = 7e-6
    mu, th1, th2 = rs.steady_state(p, v)
    assert mu == pytest.approx(0.55 + (0.008 - 0.015) * math.log(3.5), rel=1e-15)
    # a long run at v from steady sliding at v_ref settles on it
    r = velocity_steps(p, 5e-3, 137.0, LoadPoint((v,), (0.0,), 30.0, 10.0), rtol=1e-11, initial_speed=2e-6)
    assert r.friction[-1] == pytest.approx(float(mu), abs=1e-9)
    np.testing.assert_allclose(r.states[-1], [th1, th2], rtol=1e-7)
    assert r.slider_velocity[-1] == pytest.approx(v, rel=1e-7)


def test_critical_stiffness_in_closed_form_and_from_the_compiled_jacobian():
    p = Parameters(law="aging", mu0=0.6, a=0.01, b=0.015, d_c=1e-6, v_ref=1e-6)
    fn, v = 5e-3, 1e-5
    kc = rs.critical_stiffness(p, fn)
    assert kc == pytest.approx(fn * 0.005 / 1e-6, rel=1e-14)
    for k, stable in ((1.01 * kc, True), (0.99 * kc, False)):
        ok, lam = rs.stability(p, fn, k, v)
        assert ok is stable
        # the compiled tier's Jacobian at steady sliding has the same eigenvalues (invariant under
        # the change of variables), and one more, -v / D_c2, of the unused second state
        pk = kernel_vector(p, fn, v, rs.CODES["aging"])
        pk[I_KL], pk[I_FN] = k, fn
        mu, th1, th2 = rs.steady_state(p, v)
        y = np.array([-float(mu) * fn / k, th1, th2, 0.0, 0.0])
        J = np.zeros((5, 5))
        kernels.jac(kernels.RS_QUASISTATIC, 2, 0.0, y, pk, J)
        ev = np.linalg.eigvals(J[:3, :3])
        expect = np.concatenate([lam, [-v / p.d_c2]])
        assert np.sort_complex(ev) == pytest.approx(np.sort_complex(expect), rel=1e-9, abs=1e-9)
    # two states: the Hurwitz root, and with b2 -> 0 it goes over into the closed form
    p2 = p.with_(b2=1e-9, d_c2=1e-5)
    assert rs.critical_stiffness(p2, fn) == pytest.approx(kc, rel=1e-5)


def test_growth_and_decay_about_the_critical_stiffness_in_simulation():
    p = Parameters(law="slip", mu0=0.6, a=0.01, b=0.015, d_c=1e-6, v_ref=1e-6)
    fn = 5e-3
    kc = rs.critical_stiffness(p, fn)
    amp = {}
    for f in (0.97, 1.03):
        # a small step (1 -> 1.05 um/s) excites the slowest mode; its size after 40 D_c / v
        r = velocity_steps(p, fn, f * kc, LoadPoint((1e-6, 1.05e-6), (0.0, 1.0), 81.0, 20.0), rtol=1e-11)
        v = r.slider_velocity
        early = np.ptp(v[(r.time > 1) & (r.time < 21)])
        late = np.ptp(v[r.time > 61])
        amp[f] = late / early
    assert amp[0.97] > 1.0 > amp[1.03]


def test_runaway_is_reported_never_returned_as_numbers():
    p = Parameters(law="slip", mu0=0.6, a=0.005, b=0.015, d_c=1e-6, v_ref=1e-6)
    fn = 5e-3
    kc = rs.critical_stiffness(p, fn)
    r = velocity_steps(p, fn, 0.3 * kc, LoadPoint((1e-6, 1e-4), (0.0, 1.0), 60.0, 100.0), rtol=1e-9)
    assert r.status == "runaway" and not r.ok
    assert 1.0 < r.runaway_time < 60.0
    assert "runaway at t =" in r.message and "critical stiffness" in r.message
    # every value returned is one the equations give before the runaway: finite and bounded
    assert r.time[-1] < r.runaway_time
    for x in (r.friction, r.slider_velocity, r.states, r.lateral_force):
        assert np.all(np.isfinite(x))
    assert np.max(r.slider_velocity) <= 1e4 * 1e-4


def test_energy_balance_of_the_quadratures():
    # W - D = change of the spring's energy (quasistatic) for a run through a velocity step
    p = Parameters(law="aging", mu0=0.6, a=0.01, b=0.015, d_c=1e-6, v_ref=1e-6)
    pk = kernel_vector(p, 5e-3, 1e-5, rs.CODES["aging"])
    pk[I_KL], pk[I_FN] = 137.0, 5e-3
    mu, th1, th2 = rs.steady_state(p, 1e-6)
    y = np.array([-float(mu) * 5e-3 / 137.0, th1, th2, 0.0, 0.0])
    e0 = float(kernels.mechanical_energy(kernels.RS_QUASISTATIC, y, pk))
    from lfa_sim.numerics import radau
    from lfa_sim.numerics.toolbox import N_STATS

    y_out = np.empty((11, 3))
    r = radau.radau_integrate(
        kernels.RS_QUASISTATIC, y, 0.0, 1.0, 0.0, 10.0, 0, y_out, pk, 1e-11, np.array([1e-15, 1e-12, 1e-12]),
        3, 1e-6, 1.0, 100000, np.zeros(N_STATS, np.int64), np.array([np.inf, -np.inf]),
    )  # fmt: skip
    assert r.status == 0
    e1 = float(kernels.mechanical_energy(kernels.RS_QUASISTATIC, y, pk))
    assert abs(y[3] - y[4] - (e1 - e0)) < 1e-9 * abs(y[3])


def fd_jacobian(tier, t, y, p, n):
    J = np.zeros((n + 2, n + 2))
    f0 = np.zeros(n + 2)
    for i in range(n):
        h = 1e-7 * max(abs(y[i]), 1e-12)
        yp, ym = y.copy(), y.copy()
        yp[i] += h
        ym[i] -= h
        fp, fm = np.zeros(n + 2), np.zeros(n + 2)
        kernels.rhs(tier, 2, t, yp, p, fp)
        kernels.rhs(tier, 2, t, ym, p, fm)
        J[:, i] = (fp - fm) / (2 * h)
    kernels.rhs(tier, 2, t, y, p, f0)
    return J, f0


@pytest.mark.parametrize("law", ["aging", "slip"])
@pytest.mark.parametrize("tier", ["quasistatic", "inertial", "sprung"])
def test_analytic_jacobians_against_differences(law, tier):
    p = Parameters(law=law, mu0=0.6, a=0.01, b=0.015, d_c=1e-6, b2=0.004, d_c2=1e-5, v_ref=1e-6)
    pk = kernel_vector(p, 5e-3, 1e-5, rs.CODES[law])
    pk[I_KL], pk[I_FN] = 137.0, 5e-3
    code = kernels.RATE_STATE_TIERS[tier]
    n = kernels.SIZE[code]
    t = 0.3
    if tier == "sprung":
        from lfa_sim.physics.parameters import I_KLL, I_KLN, I_KNL, I_KNN

        pk[I_KNN], pk[I_KNL], pk[I_KLN], pk[I_KLL] = 1000.0, -4.0, -0.34, 137.0
        pk[I_U0], pk[I_UDOT], pk[I_TA] = 5e-6, 2e-7, 0.2
        y = np.array([-2.1e-5, 0.12, 0.9, 0.0, 0.0])
    elif tier == "inertial":
        y = np.array([-2.2e-5, 1.3e-6, 0.11, 0.8, 0.0, 0.0])
    else:
        y = np.array([-2.15e-5, 0.12, 0.9, 0.0, 0.0])
    J = np.zeros((n + 2, n + 2))
    kernels.jac(code, 2, t, y, pk, J)
    Jd, f0 = fd_jacobian(code, t, y, pk, n)
    scale = np.abs(Jd).max(axis=1, keepdims=True) + 1e-300
    assert np.max(np.abs(J - Jd) / scale) < 1e-5
    if tier == "sprung":
        # the time derivative at fixed state (the piezo moves)
        ft = np.zeros(n + 2)
        ros2_mod._time_derivative(code, t, y, pk, f0, ft)
        fp, fm = np.zeros(n + 2), np.zeros(n + 2)
        kernels.rhs(code, 2, t + 1e-6, y, pk, fp)
        kernels.rhs(code, 2, t - 1e-6, y, pk, fm)
        np.testing.assert_allclose(ft, (fp - fm) / 2e-6, rtol=1e-5, atol=1e-12 * np.abs(fp).max())


def test_regularised_law_is_the_logarithmic_one_away_from_rest():
    p = Parameters(law="aging", mu0=0.6, a=0.01, b=0.015, d_c=1e-6, v_ref=1e-6)
    pk = kernel_vector(p, 5e-3, 1e-5, rs.CODES["aging"])
    for v in (1e-9, 1e-6, 1e-3):
        mu, _, _, _ = rs.friction_regularised(v, 0.7, 1.0, pk)
        exact = 0.6 + 0.01 * math.log(v / 1e-6) + 0.015 * math.log(1e-6 * 0.7 / 1e-6)
        assert mu == pytest.approx(exact, rel=1e-14)
        back, _, _, _ = rs.speed_for_friction(mu, 0.7, 1.0, pk)
        assert back == pytest.approx(v, rel=1e-12)
    # odd, finite and zero at rest
    assert rs.friction_regularised(0.0, 0.7, 1.0, pk)[0] == 0.0
    assert rs.friction_regularised(-1e-6, 0.7, 1.0, pk)[0] == -rs.friction_regularised(1e-6, 0.7, 1.0, pk)[0]


def test_a_scene_selects_a_rate_state_law_and_the_schema_checks_its_values():
    from lfa_sim.config import scenes

    sc = scenes.from_dict({"contact": {"law": "slip", "a": 0.02, "b": 0.01}})
    assert sc.contact.law == "slip" and sc.contact.a == 0.02
    with pytest.raises(ParameterError) as e:
        scenes.from_dict({"contact": {"law": "aging", "a": 0.0}})
    assert "contact.a" in str(e.value) and "0" in str(e.value)
    with pytest.raises(ParameterError) as e:
        scenes.from_dict({"contact": {"law": "dieterich"}})
    assert "aging" in str(e.value) and "slip" in str(e.value)
    assert schema.model_parameters({"law": "aging", "d_c": 2e-6}).d_c == 2e-6


def test_velocity_steps_refuse_bad_input_with_the_field_named():
    p = Parameters(law="aging")
    with pytest.raises(ParameterError, match="speeds"):
        velocity_steps(p, 5e-3, 137.0, LoadPoint((1e-6, -1.0), (0.0, 1.0), 2.0))
    with pytest.raises(ParameterError, match="times"):
        velocity_steps(p, 5e-3, 137.0, LoadPoint((1e-6, 1e-5), (0.5, 1.0), 2.0))
    with pytest.raises(ParameterError, match="duration"):
        velocity_steps(p, 5e-3, 137.0, LoadPoint((1e-6, 1e-5), (0.0, 1.0), 0.5))
    with pytest.raises(ParameterError, match="rtol"):
        velocity_steps(p, 5e-3, 137.0, LoadPoint((1e-6,), (0.0,), 1.0), rtol=0.0)
    with pytest.raises(ParameterError, match="contact.law"):
        velocity_steps(Parameters(), 5e-3, 137.0, LoadPoint((1e-6,), (0.0,), 1.0))
