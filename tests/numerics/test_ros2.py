"""ROS2, the tick-loop integrator: its order, and agreement with Radau IIA on the sprung tier."""

import numpy as np

from lfa_sim.instrument.springs import LeafSprings
from lfa_sim.numerics import radau, ros2
from lfa_sim.numerics.kernels import SPRUNG, sprung_energy
from lfa_sim.physics import material
from lfa_sim.physics.parameters import (
    I_KLL,
    I_KLN,
    I_KNL,
    I_KNN,
    I_TA,
    I_U0,
    I_UDOT,
    Parameters,
    kernel_vector,
)
from lfa_sim.physics.steady import steady_state


def sprung_setup(udot=2e-6, symmetric=True):
    p = Parameters()
    s = LeafSprings(cross_nl=0.004, cross_ln=0.004 * 1000.0 / 137.0 if symmetric else 0.0025)
    k = kernel_vector(p, 7.2e-3, 28e-6, material.ARCTAN)
    K = s.stiffness()
    k[I_KNN], k[I_KNL], k[I_KLN], k[I_KLL] = K[0, 0], K[0, 1], K[1, 0], K[1, 1]
    st = steady_state(p, 7.2e-3, 28e-6)
    z = float(st.penetration_depth)
    dz, dx = s.deflections(7.2e-3, float(st.friction_force))
    k[I_U0] = z + dz
    k[I_UDOT] = udot
    k[I_TA] = 0.0
    y = np.array([-dx * 1.01, 0.0, z, 0.0, 0.0])
    return k, y, np.array([1e-6, 28e-6, 4.5e-7])


def run_ros2(k, y, T, rtol, n_out=11):
    y = y.copy()
    t_out = np.linspace(0, T, n_out)
    yo = np.empty((n_out, 3))
    st = np.zeros(4, np.int64)
    status, h, ko, _ = ros2.ros2_integrate(
        SPRUNG, y, 0.0, T, t_out, 0, yo, k, rtol, np.array([1e-6, 28e-6, 4.5e-7]) * rtol, 3, 1e-7, T,
        10**7, st, *ros2.workspace(5, 3),
    )  # fmt: skip
    assert status == 0 and ko == n_out
    return y, yo, st


def test_ros2_agrees_with_radau_on_the_sprung_tier_and_converges():
    k, y0, _ = sprung_setup()
    T = 2.0
    ref = y0.copy()
    yo_ref = np.empty((11, 3))  # on the grid k / 5 Hz
    st = np.zeros(4, np.int64)
    atol = np.array([1e-6, 28e-6, 4.5e-7]) * 1e-11
    status, _, _, _ = radau.radau_integrate(
        SPRUNG,
        ref,
        0.0,
        T,
        0.0,
        5.0,
        0,
        yo_ref,
        k,
        1e-11,
        atol,
        3,
        1e-7,
        T,
        10**8,
        st,
        np.array([np.inf, -np.inf]),
    )
    assert status == 0
    errs = []
    for rtol in (1e-4, 1e-6, 1e-8):
        _, yo, _ = run_ros2(k, y0, T, rtol)
        errs.append(np.max(np.abs(yo[:, [0, 2]] - yo_ref[:, [0, 2]]) / np.ptp(yo_ref[:, [0, 2]], axis=0)))
    assert errs[2] < 1e-5
    assert errs[0] > 5 * errs[1] > 25 * errs[2]


def test_ros2_is_second_order_with_a_moving_piezo():
    # fixed steps (rtol huge so nothing is rejected; hmax sets the step) on a smooth stretch
    k, y0, _ = sprung_setup(udot=5e-6)
    T = 0.01
    ends = []
    for n in (20, 40, 80, 160):
        y = y0.copy()
        yo = np.empty((1, 3))
        st = np.zeros(4, np.int64)
        status, _, _, _ = ros2.ros2_integrate(
            SPRUNG, y, 0.0, T, np.array([T]), 0, yo, k, 1e3, np.full(3, 1e3), 3, T / n, T / n, 10**6, st,
            *ros2.workspace(5, 3),
        )  # fmt: skip
        assert status == 0
        ends.append(y[:3].copy())
    d = [np.abs(ends[i] - ends[i + 1])[2] for i in range(3)]
    rates = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    assert np.all(rates > 1.8)


def test_energy_balance_of_the_sprung_tier_with_a_symmetric_unit():
    k, y0, _ = sprung_setup(udot=3e-6, symmetric=True)
    T = 3.0
    y, _, _ = run_ros2(k, y0, T, 1e-8)
    e0 = sprung_energy(0.0, y0, k)
    e1 = sprung_energy(T, y, k)
    work, diss = y[3], y[4]
    assert abs(work - diss - (e1 - e0)) < 1e-5 * abs(work)


def test_scalar_sprung_stepper_is_the_generic_one():
    from lfa_sim.numerics import sprung_ros2

    k, y0, atol = sprung_setup(udot=2e-6, symmetric=False)
    rtol = 1e-6
    a = y0.copy()
    b = y0.copy()
    dt = 1e-4
    ws = ros2.workspace(5, 3)
    wc = sprung_ros2.cache()
    ha = hb = 1e-7
    sa = np.zeros(4, np.int64)
    sb = np.zeros(4, np.int64)
    t_sub = np.zeros(4)
    ya = np.zeros((4, 3))
    yb = np.zeros((4, 3))
    for i in range(20000):  # 2 s of ticks, through slips
        t = i * dt
        t_sub[:] = t + dt * np.arange(1, 5) / 4
        st, ha, _, _ = ros2.ros2_integrate(
            SPRUNG, a, t, t + dt, t_sub, 0, ya, k, rtol, atol * rtol, 3, ha, dt, 10**6, sa, *ws
        )
        st2, hb, _, _ = sprung_ros2.sprung_ros2(
            b, t, t + dt, t_sub, yb, k, rtol, atol * rtol, hb, dt, 10**6, sb, wc
        )
        assert st == 0 and st2 == 0
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(yb, ya, rtol=1e-9, atol=1e-18)
    assert sa[0] == sb[0] and sa[3] == sb[3]  # the same steps and Jacobians


def test_sprung_stepper_without_quadratures_steps_the_same():
    # the tick loop's stepper skips W and D: (x1, x2, z), the dense output and the step
    # control must be the same to the bit, and W, D left where they were
    from numba import njit

    from lfa_sim.numerics import sprung_ros2

    @njit
    def steps(quadratures, y, k, atol, t_sub, y_out, stats, wc, n, dt, y_all):
        h = 1e-7
        for i in range(n):
            t = i * dt
            for j in range(t_sub.size):
                t_sub[j] = t + dt * (j + 1) / t_sub.size
            if quadratures:
                st, h, _, _ = sprung_ros2.sprung_ros2(
                    y, t, t + dt, t_sub, y_out, k, 1e-6, atol, h, dt, 10**6, stats, wc, np.nan, True
                )
            else:
                st, h, _, _ = sprung_ros2.sprung_ros2(
                    y, t, t + dt, t_sub, y_out, k, 1e-6, atol, h, dt, 10**6, stats, wc, np.nan, False
                )
            if st != 0:
                return i
            y_all[i, :3] = y_out[-1]
        return n

    k, y0, atol = sprung_setup(udot=2e-6, symmetric=False)
    runs = []
    for quadratures in (True, False):
        y = y0.copy()
        y[3], y[4] = 1.25, -0.5  # marks: the stepper without quadratures leaves them
        stats = np.zeros(4, np.int64)
        y_all = np.zeros((20000, 3))
        done = steps(
            quadratures, y, k, atol * 1e-6, np.zeros(4), np.zeros((4, 3)), stats,
            sprung_ros2.cache(), 20000, 1e-4, y_all,
        )  # fmt: skip
        assert done == 20000
        runs.append((y, stats, y_all))
    (ya, sa, outa), (yb, sb, outb) = runs
    np.testing.assert_array_equal(yb[:3], ya[:3])
    np.testing.assert_array_equal(outb, outa)
    np.testing.assert_array_equal(sb, sa)
    assert sa[0] > 20000  # the run went through slips (steps inside periods)
    assert (yb[3], yb[4]) == (1.25, -0.5)
    assert ya[3] != 1.25 and ya[4] != -0.5
