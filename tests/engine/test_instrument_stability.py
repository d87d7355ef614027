"""The instrument's own stability boundary: the tick loop's one-period map, linearised at its
fixed point, against Eq. (26) for an ideal loop and against simulated stick-slip for the real one."""

import json
import subprocess
import sys

import numpy as np
import pytest

from lfa_sim.config import scenes
from lfa_sim.engine import linear
from lfa_sim.outputs import measure
from lfa_sim.physics import material, stability


def test_with_an_ideal_loop_the_map_has_eq26s_eigenvalues():
    fn = 1e-3
    sc = scenes.with_overrides(scenes.load("fig6"), ["loop.ideal=true", f"operating.normal_force={fn}"])
    lin = linear.scan(sc, [fn])[0]
    eng = sc.engine()
    # the contact the tick loop integrates: the true springs' lateral stiffness, the smooth law
    p = eng.contact.with_(
        k_l=1.0 / eng.true.springs.compliance()[1, 1], law=material.law(eng.contact.law).smooth
    )
    lam = stability.eigenvalues(p, fn, sc.drive_speed)
    rates = lin.continuous_rates()
    slow = [z for z in lam if abs(z) * lin.period_s < 1]  # the faster ones decay within a period
    assert len(slow) == 2
    for z in slow:
        nearest = rates[np.argmin(np.abs(rates - z))]
        assert abs(nearest - z) / abs(z) < 1e-4, (z, nearest)  # central differences of the map
    assert lin.residual < 1e-6 and lin.stable == bool(stability.is_stable(p, fn, sc.drive_speed))


def test_the_analytic_ideal_map_has_eq26s_eigenvalues_to_1e9():
    for fn in (1e-3, 2e-3):  # stable and unstable
        sc = scenes.with_overrides(scenes.load("fig6"), ["loop.ideal=true", f"operating.normal_force={fn}"])
        lin = linear.scan(sc, [fn])[0]
        rates = np.log(np.linalg.eigvals(linear.analytic_ideal(lin)).astype(complex)) / lin.period_s
        eng = lin.engine
        p = eng.contact.with_(
            k_l=1.0 / eng.true.springs.compliance()[1, 1], law=material.law(eng.contact.law).smooth
        )
        for z in stability.eigenvalues(p, fn, sc.drive_speed):
            if abs(z) * lin.period_s < 1:  # (the fast one decays to e^-34 within a period: below roundoff)
                assert np.min(np.abs(rates - z)) / abs(z) < 1e-9


@pytest.mark.parametrize("fn", [1e-3, 3e-3, 4e-3])
def test_the_analytic_map_is_the_tick_loops(fn):
    """The map derived term by term against central differences of the tick loop's own map."""
    sc = scenes.with_overrides(scenes.load("fig6"), [f"operating.normal_force={fn}"])
    lin = linear.scan(sc, [fn])[0]
    M = linear.analytic(lin)
    J = lin.jacobian
    assert max(abs(np.linalg.eigvals(M))) == pytest.approx(lin.spectral_radius, abs=1e-6)
    # entry by entry where the differences are sound: the columns of the states that sit away from
    # zero (a perturbation of a state at zero, such as the tip's speed relative to the stage,
    # meets the stepper's own step-size choices)
    for col in (0, 2, 5, 13, 15):
        scale = np.abs(J[:, col]).max()
        assert np.max(np.abs(M[:, col] - J[:, col])) < 1e-3 * scale, col


def regime(sc, fn, seconds=200.0):
    eng = scenes.with_overrides(sc, [f"operating.normal_force={fn}"]).engine()
    keep = ("lateral_force", "stage_position", "flags")
    parts = {k: [] for k in keep}
    for b in eng.run(seconds):
        for k in keep:
            parts[k].append(b.data[k])
    return measure.record_regime({k: np.concatenate(v) for k, v in parts.items()}, eng.sample_rate)["regime"]


@pytest.mark.parametrize("sets", [[], ["operating.drive_speed=12e-6"], ["loop.gain=2e-4"]])
def test_the_predicted_boundary_brackets_simulated_stick_slip_within_5_percent(sets):
    sc = scenes.with_overrides(scenes.load("fig6"), [*sets, "stage.travel=0.1"])
    f = linear.boundary(sc)
    assert regime(sc, 0.95 * f) == "steady"
    assert regime(sc, 1.05 * f) == "stick-slip"


def test_the_loop_moves_the_boundary_and_an_ideal_loop_gives_eq26s():
    base = scenes.load("fig6")
    real = linear.boundary(base)
    faster = linear.boundary(scenes.with_overrides(base, ["loop.gain=2e-4"]))
    ideal_sc = scenes.with_overrides(base, ["loop.ideal=true"])
    ideal = linear.boundary(ideal_sc)
    eng = ideal_sc.engine()
    p = eng.contact.with_(
        k_l=1.0 / eng.true.springs.compliance()[1, 1], law=material.law(eng.contact.law).smooth
    )
    eq26, _ = stability.stability_boundary(p, [base.drive_speed])
    assert ideal == pytest.approx(float(eq26[0]), rel=2e-3)  # the bisection's precision
    assert ideal < faster < real  # the finite loop stabilises; a faster one less so


def test_steady_with_a_scene_gives_todays_keys_and_the_spectral_radius():
    cmd = [
        sys.executable,
        "-m",
        "lfa_sim.cli",
        "steady",
        "--scene",
        "fig6",
        "--normal-force",
        "2e-3",
        "--json",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("normal_force_N", "drive_speed_m_s", "friction_force_N", "penetration_depth_m", "eigenvalues",
                "stable", "spectral_radius"):  # fmt: skip
        assert key in out
    assert out["stable"] and out["spectral_radius"] < 1


QUIET = [f"heads.{h}.{n}=0" for h in ("lateral", "normal") for n in ("white_noise", "pink_noise", "drift")]


def sine_response(sc, fn, f, amplitude=0.05, cycles=10):
    """The measured closed loop at ``f`` (Hz): the setpoint modulated by ``amplitude``, the
    measured F_n demodulated against it (the first two cycles left out)."""
    eng = sc.engine()
    eng.advance(400_000)  # 40 s: steady sliding
    per = int(round(eng.sample_rate / f))
    ys = []
    for k in range(0, cycles * per, 10):
        eng.set_setpoint(fn * (1 + amplitude * np.sin(2 * np.pi * f * k / eng.sample_rate)))
        ys.append(eng.advance(10).data["normal_force"])
    y = np.concatenate(ys)
    t = (np.arange(y.size) + 1) / eng.sample_rate
    s = slice(2 * per, None)
    return 2j * np.mean((y[s] - np.mean(y[s])) * np.exp(-2j * np.pi * f * t[s])) / (fn * amplitude)


def test_the_loops_crossover_and_margin_agree_with_a_measured_sine_response():
    fn = 1e-3
    sc = scenes.with_overrides(
        scenes.load("fig6"), [f"operating.normal_force={fn}", "stage.travel=0.1", *QUIET]
    )
    loop, lin = linear.loop(sc)
    # the loop assembled from the plant and the PI has the closed-loop map's spectral radius
    n = loop.A.shape[0]
    r, kp, c, b = loop.period_s / loop.integral_time, loop.gain, loop.C[0], loop.B[:, 0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = loop.A - np.outer(b, kp * (1 + r) * c)
    M[:n, n] = b * kp
    M[n, :n] = -r * c
    M[n, n] = 1.0
    assert max(abs(np.linalg.eigvals(M))) == pytest.approx(lin.spectral_radius, abs=1e-6)
    m = loop.margins()
    fc = m["crossover_Hz"]
    T = sine_response(sc, fn, fc)
    measured_L = T / (1 - T)  # the open loop, from the closed loop measured
    assert abs(measured_L) == pytest.approx(1.0, rel=0.1)  # |L| = 1 at the predicted crossover
    measured_pm = 180.0 + np.degrees(np.angle(measured_L))
    assert measured_pm == pytest.approx(m["phase_margin_deg"], rel=0.1)


def test_the_instrument_map_lies_above_eq26(tmp_path):
    out = tmp_path / "map.csv"
    cmd = [sys.executable, "-m", "lfa_sim.cli", "stability-map", "--scene", "fig6", "--drive-speed-range"]
    cmd += ["1e-5:3e-5", "--points", "2x2", "--family", "loop.gain=5e-5,2e-4", "--out", str(out), "--json"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    slow, fast = (np.array(b) for b in res["boundaries_N"])
    eq26 = np.array(res["eq26_boundary_N"])
    assert np.all(fast < slow) and np.all(eq26 < fast)  # the faster loop nearer the ideal one
    assert len(out.read_text().splitlines()) == 1 + 4


@pytest.mark.parametrize("gain", [5e-5, 2e-4])
def test_the_noise_a_gain_puts_on_the_normal_force_is_predicted(gain):
    from lfa_sim.instrument.springs import K_NL, K_NN

    white = [f"heads.{h}.{n}=0" for h in ("lateral", "normal") for n in ("pink_noise", "drift")]
    sc = scenes.with_overrides(
        scenes.load("fig6"), ["operating.normal_force=1e-3", f"loop.gain={gain}", *white]
    )
    loop, _ = linear.loop(sc)
    kn, true = sc.nominal.springs.pack_stiffness(), sc.true
    sigma = np.hypot(kn[K_NN] * true.normal_head.white_noise, kn[K_NL] * true.lateral_head.white_noise)
    on_measured, on_true = loop.noise(sigma)
    eng = sc.engine()
    eng.advance(400_000)
    d = eng.advance(200_000).data
    assert np.std(d["normal_force"]) == pytest.approx(on_measured, rel=0.1)  # (the ADC's steps add a little)
    assert np.std(d["true_normal_force"]) == pytest.approx(on_true, rel=0.15)
