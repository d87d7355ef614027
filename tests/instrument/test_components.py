"""Each instrument component against a closed form or a property it must have."""

import math

import numpy as np
import pytest

from lfa_sim.instrument import controller, daq, heads, piezo, springs, stage


# -- leaf springs (Eq. 18) ----------------------------------------------------------------
def test_compliance_matrix_of_eq18_and_its_inverse():
    s = springs.LeafSprings(k_l=137.0, k_n=1000.0, cross_nl=0.004, cross_ln=0.0025)
    c = s.compliance()
    assert c[0, 0] == pytest.approx(1e-3) and c[1, 1] == pytest.approx(1 / 137)
    assert c[0, 1] / c[1, 1] == pytest.approx(0.004) and c[1, 0] / c[0, 0] == pytest.approx(0.0025)
    np.testing.assert_allclose(s.stiffness() @ c, np.eye(2), atol=1e-12)
    dz, dx = s.deflections(7.2e-3, 8e-3)
    fn, fl = s.forces(dz, dx)
    assert (fn, fl) == (pytest.approx(7.2e-3), pytest.approx(8e-3))
    # the cross-talk the paper worries about: 8 mN sideways moves the normal head by 0.23 um
    assert dz - 7.2e-3 / 1000.0 == pytest.approx(0.004 * 8e-3 / 137.0)


def test_without_cross_coupling_the_unit_is_two_springs():
    s = springs.LeafSprings(cross_nl=0.0, cross_ln=0.0)
    np.testing.assert_allclose(s.stiffness(), np.diag([s.k_n, s.k_l]))


# -- focus-error heads ------------------------------------------------------------------
def test_scurve_slope_peak_and_inverse():
    h = heads.FocusErrorHead()
    S, w = h.sensitivity, h.peak
    eps = 1e-9
    slope = (heads.scurve(eps, S, w) - heads.scurve(-eps, S, w)) / (2 * eps)
    assert slope == pytest.approx(S, rel=1e-9)
    assert heads.scurve(w, S, w) == pytest.approx(h.peak_voltage)
    # past the peak the signal falls: the ambiguity
    assert heads.scurve(1.5 * w, S, w) < heads.scurve(w, S, w)
    rng = np.random.default_rng(0)
    for d in rng.uniform(-0.97 * w, 0.97 * w, 200):
        assert heads.inverse_scurve(heads.scurve(d, S, w), S, w) == pytest.approx(d, abs=1e-14)
    assert heads.inverse_scurve(2 * h.peak_voltage, S, w) == w


def test_head_noise_levels_and_reproducibility():
    h = heads.FocusErrorHead(pink_noise=0.0, drift=0.0)
    a = heads.HeadNoise(h, 10e3, np.random.default_rng(5)).block(200_000)
    b = heads.HeadNoise(h, 10e3, np.random.default_rng(5)).block(200_000)
    np.testing.assert_array_equal(a, b)
    assert np.std(a) == pytest.approx(10e-9, rel=0.02)  # the paper's 10 nm resolution
    fast = heads.HeadNoise(h, 40e3, np.random.default_rng(5)).block(200_000)
    assert np.std(fast) == pytest.approx(20e-9, rel=0.02)  # constant density


def test_head_noise_is_the_generators_own_standard_normal_stream():
    # the compiled draws take the generator's bit generator (numba's ziggurat on it): the
    # white noise must be numpy's Generator.standard_normal() from the same seed, draw by draw,
    # after the 1/f rows pack_noise draws first (one per octave, drawn even at level 0)
    h = heads.FocusErrorHead(pink_noise=0.0, drift=0.0)
    noise = heads.HeadNoise(h, 10e3, np.random.default_rng(7))
    n_rows = noise.rows.shape[1]
    a = noise.block(50_000)
    rng = np.random.default_rng(7)
    rng.standard_normal(n_rows)
    np.testing.assert_array_equal(a, h.white_noise * rng.standard_normal(50_000))
    # and the generator it was handed moved on by as many draws
    assert noise.rng.standard_normal() == rng.standard_normal()


def test_pink_noise_falls_as_one_over_f():
    h = heads.FocusErrorHead(white_noise=0.0, drift=0.0, pink_noise=1e-9)
    rate = 1e3
    x = heads.HeadNoise(h, rate, np.random.default_rng(1)).block(2**20)
    seg = x.reshape(64, -1)
    spec = np.mean(np.abs(np.fft.rfft(seg - seg.mean(axis=1, keepdims=True), axis=1)) ** 2, axis=0)
    f = np.fft.rfftfreq(seg.shape[1], 1 / rate)
    band = (f > 0.5) & (f < 50)
    slope = np.polyfit(np.log(f[band]), np.log(spec[band]), 1)[0]
    assert -1.3 < slope < -0.7


def test_drift_is_a_random_walk():
    h = heads.FocusErrorHead(white_noise=0.0, pink_noise=0.0, drift=2e-9)
    walks = np.array([heads.HeadNoise(h, 1e3, np.random.default_rng(s)).block(4000) for s in range(200)])
    # variance grows linearly: after 4 s the spread is drift * sqrt(4 s)
    assert np.std(walks[:, -1]) == pytest.approx(2e-9 * 2.0, rel=0.15)


# -- acquisition --------------------------------------------------------------------------
def test_antialias_filter_is_butterworth_at_its_cutoff():
    a = daq.Acquisition()
    b0, b1, b2, a1, a2 = a.antialias()
    fs = a.sample_rate * a.oversampling

    def gain(f):
        zi = np.exp(-2j * np.pi * f / fs)
        return abs((b0 + b1 * zi + b2 * zi**2) / (1 + a1 * zi + a2 * zi**2))

    assert gain(0.0) == pytest.approx(1.0)
    assert gain(a.antialias_cutoff * a.sample_rate) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert gain(a.sample_rate / 2 + 0.4 * a.sample_rate) < 0.2  # what would alias is attenuated


def test_filter_settles_and_steps():
    a = daq.Acquisition()
    c = a.antialias()
    st = np.zeros(6)
    daq.biquad_settle(1.5, c, st, 1)
    assert daq.biquad(1.5, c, st, 1) == pytest.approx(1.5)
    out = [daq.biquad(1.0, c, st, 0) for _ in range(200)]
    assert out[-1] == pytest.approx(1.0, rel=1e-9)


def test_adc_quantises_and_flags_over_range():
    lsb = daq.Acquisition().lsb
    rng = np.random.default_rng(2)
    for v in rng.uniform(-9.9, 9.9, 500):
        q, over = daq.adc(v, 16, 10.0)
        assert abs(q - v) <= lsb / 2 + 1e-15 and not over
    q, over = daq.adc(12.0, 16, 10.0)
    assert over and q == pytest.approx(10.0 - lsb)
    q, over = daq.adc(-12.0, 16, 10.0)
    assert over and q == -10.0


# -- piezo ----------------------------------------------------------------------------------
def test_piezo_step_response_is_the_damped_oscillator():
    pz = piezo.Piezo(slew_rate=1e3, damping=0.4, resonance=1e3)
    dt = 1e-5
    pv = pz.pack(dt)
    st = np.zeros(piezo.N_PIEZO)
    piezo.piezo_settle(st, 10e-6)
    u = np.array([piezo.piezo_step(st, 20e-6, pv)[0] for _ in range(2000)])
    t = dt * np.arange(1, 2001)
    w, z = 2 * np.pi * 1e3, 0.4
    wd = w * math.sqrt(1 - z * z)
    exact = 20e-6 - 10e-6 * np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    np.testing.assert_allclose(u, exact, atol=1e-15)
    assert u.max() - 20e-6 == pytest.approx(10e-6 * math.exp(-math.pi * z / math.sqrt(1 - z * z)), rel=1e-3)


def test_piezo_slew_limit_and_end_stops():
    pz = piezo.Piezo(slew_rate=1e-3)
    dt = 1e-4
    pv = pz.pack(dt)
    st = np.zeros(piezo.N_PIEZO)
    piezo.piezo_settle(st, 10e-6)
    u = [piezo.piezo_step(st, 90e-6, pv)[0] for _ in range(20)]
    assert np.max(np.diff(u)) <= 1e-3 * dt * (1 + 1e-12)
    for _ in range(5000):
        e, stop = piezo.piezo_step(st, 150e-6, pv)
    assert e == pz.range and stop


def test_piezo_creep_and_hysteresis_when_asked():
    dt = 1e-3
    pz = piezo.Piezo(creep=0.05, creep_time=1.0, slew_rate=1.0)
    pv = pz.pack(dt)
    st = np.zeros(piezo.N_PIEZO)
    piezo.piezo_settle(st, 10e-6)
    u = np.array([piezo.piezo_step(st, 20e-6, pv)[0] for _ in range(5000)])
    # after the fast response it keeps creeping towards the command, by the creep fraction
    assert u[50] == pytest.approx(20e-6 - 0.05 * 10e-6 * math.exp(-0.05), rel=2e-3)
    assert u[-1] == pytest.approx(20e-6, rel=1e-3)
    ph = piezo.Piezo(hysteresis=2e-6, hysteresis_weight=0.5, slew_rate=1.0, damping=1.0)  # no overshoot
    pv = ph.pack(dt)
    st = np.zeros(piezo.N_PIEZO)
    piezo.piezo_settle(st, 10e-6)
    up = [piezo.piezo_step(st, 20e-6, pv)[0] for _ in range(200)][-1]
    down = [piezo.piezo_step(st, 10e-6, pv)[0] for _ in range(200)][-1]
    assert up == pytest.approx(20e-6 - 0.5 * 1e-6) and down == pytest.approx(10e-6 + 0.5 * 1e-6)


# -- controller -----------------------------------------------------------------------------
def test_pi_is_proportional_plus_integral():
    st = np.zeros(controller.N_CONTROLLER)
    gain, ti, dt = 1e-4, 2e-3, 1e-4
    cp = controller.FeedbackLoop(gain=gain, integral_time=ti, output_low=-1.0, output_high=1.0).pack(0.0)
    outs = [controller.pi_step(st, 1e-3, cp, dt)[0] for _ in range(10)]
    k = np.arange(1, 11)
    np.testing.assert_allclose(outs, gain * (1e-3 + 1e-3 * k * dt / ti))


def test_anti_windup_and_bumpless_transfer():
    st = np.zeros(controller.N_CONTROLLER)
    cp = controller.FeedbackLoop(gain=1e-4, integral_time=1e-3, output_low=0.0, output_high=50e-6).pack(0.0)
    for _ in range(10_000):
        out, limited = controller.pi_step(st, 1.0, cp, 1e-4)
    assert out == 50e-6 and limited
    # the error reverses: the output leaves the limit at once (no wound-up integral to unwind)
    out, limited = controller.pi_step(st, -0.1, cp, 1e-4)
    assert out < 50e-6
    controller.pi_bumpless(st, 0.02, 33e-6, 1e-4)
    wide = controller.FeedbackLoop(gain=1e-4, integral_time=1e-3, output_low=0.0, output_high=1.0).pack(0.0)
    assert controller.pi_step(st, 0.02, wide, 0.0)[0] == pytest.approx(33e-6)


# -- stage ----------------------------------------------------------------------------------
def test_stage_ramps_cruises_and_stops_at_its_travel():
    st = np.zeros(stage.N_STAGE)
    dt = 1e-4
    speeds = [stage.stage_step(st, 28e-6, 1e-3, dt, 1e-3)[0] for _ in range(400)]
    assert speeds[0] == pytest.approx(0.5 * 1e-3 * dt)
    assert speeds[278] < 28e-6 and speeds[280] == pytest.approx(28e-6) and speeds[399] == pytest.approx(28e-6)
    for _ in range(400_000):
        v, at_limit = stage.stage_step(st, 28e-6, 1e-3, dt, 1e-3)
        if at_limit:
            break
    assert at_limit and st[stage.S_POSITION] == 1e-3 and st[stage.S_SPEED] == 0.0
    assert stage.Stage().warnings(100e-6) and not stage.Stage().warnings(28e-6)
