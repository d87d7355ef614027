"""Faults on demand, in the instrument: each kind injected into a running engine shows its
signature in the measured channels, by an amount computed independently (the heads' and springs'
constants, the steady state of the changed contact, the piezo's creep and play laws); a schedule
repeats bit for bit; and clearing leaves the instrument as it was."""

import math

import numpy as np
import pytest

from lfa_sim.config import scenes
from lfa_sim.engine import concatenate, faults
from lfa_sim.engine.layout import (
    FLAG_ADC_LATERAL,
    FLAG_LOOP_SATURATED,
    FLAG_LOW_LIGHT_LATERAL,
    FLAG_NO_CONTACT,
    FLAG_PEAK_LATERAL,
    FLAG_PIEZO_STOP,
)
from lfa_sim.errors import ParameterError
from lfa_sim.instrument.springs import K_LL
from lfa_sim.physics import steady
from lfa_sim.physics.parameters import I_TA, I_U0, I_UDOT, I_VS

RATE = 1e4
F_N = 2e-3  # fig6 slides steadily at 28 um/s under 3.3 mN (its instrument's boundary)


@pytest.fixture(scope="module")
def scene():
    return scenes.with_overrides(scenes.load("fig6"), [f"operating.normal_force={F_N}"])


def sliding(scene, seconds=3.0, **changes):
    """An engine of the scene after ``seconds`` of landing and sliding."""
    eng = scene.engine(**changes)
    concatenate(list(eng.run(seconds)))
    return eng


def record(eng, seconds):
    return concatenate(list(eng.run(seconds, block_seconds=0.1)))


def flags(data):
    return data["flags"].astype(np.int64)


def head_gain(eng):
    """Measured lateral force per metre of true lateral deflection: the nominal stiffness times
    the true over the nominal sensitivity (the data are read with the nominal head)."""
    true_s, nominal_s = eng.true.lateral_head.sensitivity, eng.nominal.lateral_head.sensitivity
    return eng._c.kn[K_LL] * true_s / nominal_s


def test_there_are_at_least_twelve_kinds_each_with_its_size_unit_and_limits():
    d = faults.describe()
    assert len(d) >= 12
    for name, k in d.items():
        size = k["size"]
        assert "units" in size and size["default"] is not None, name
        assert k["shows"] and k["description"] and k["group"] in ("heads", "actuators", "contact", "computer")
    assert {k["group"] for k in d.values()} == {"heads", "actuators", "contact", "computer"}


def test_a_bad_fault_is_refused_naming_the_field_the_value_and_what_was_expected(scene):
    eng = scene.engine()
    with pytest.raises(ParameterError, match="kind.*one of head_power_loss"):
        eng.inject("power_cut")
    with pytest.raises(ParameterError, match=r"head_power_loss.size.*from 0 to 1"):
        eng.inject("head_power_loss", 1.5)
    with pytest.raises(ParameterError, match="mains_pickup.phase"):
        eng.inject("mains_pickup", 0.01, phase=1.0)
    with pytest.raises(ParameterError, match="duration"):
        eng.inject("noise_burst", duration=-1)
    with pytest.raises(ParameterError, match="the device injects"):
        eng.inject("server_stall")


def test_head_power_loss_sags_the_signal_and_the_sum_signal_says_why(scene):
    eng = sliding(scene)
    before = record(eng, 0.5)
    eng.inject("head_power_loss", 0.3, duration=0.5, head="lateral")
    during = record(eng, 0.5)
    after = record(eng, 0.3)
    ratio = during["lateral_force"].mean() / before["lateral_force"].mean()
    assert ratio == pytest.approx(0.7, rel=0.02)  # the S-curve's slope falls with the light
    assert np.all(flags(during) & FLAG_LOW_LIGHT_LATERAL)
    assert not np.any(flags(before) & FLAG_LOW_LIGHT_LATERAL)
    assert not np.any(flags(after) & FLAG_LOW_LIGHT_LATERAL)


def test_a_mirror_past_its_peak_is_flagged_and_ends_with_the_fault(scene):
    eng = sliding(scene)
    eng.inject("mirror_past_peak", 20e-6, duration=0.3)
    during = record(eng, 0.3)
    after = record(eng, 0.3)
    assert np.all(flags(during) & FLAG_PEAK_LATERAL)
    assert not np.any(flags(after)[-1000:] & FLAG_PEAK_LATERAL)


def test_adc_over_range_is_flagged_and_the_channel_sticks_at_full_scale(scene):
    eng = sliding(scene)
    full_scale = eng.nominal.daq.adc_range
    eng.inject("adc_over_range", 12.0, duration=0.2)
    during = record(eng, 0.2)
    assert np.all(flags(during) & FLAG_ADC_LATERAL)
    assert np.all(during["lateral_head"] >= 0.999 * full_scale)


def test_a_noise_burst_adds_its_rms_to_the_channel(scene):
    eng = sliding(scene)
    before = record(eng, 1.0)
    sigma = 100e-9
    eng.inject("noise_burst", sigma, duration=1.0)
    during = record(eng, 1.0)
    expected = math.hypot(before["lateral_force"].std(), head_gain(eng) * sigma)
    assert during["lateral_force"].std() == pytest.approx(expected, rel=0.1)


def test_mains_pickup_puts_its_lines_in_the_spectrum_at_the_asked_amplitude(scene):
    eng = sliding(scene)
    amplitude = 0.02  # V at the ADC input
    eng.inject("mains_pickup", amplitude, frequency=50.0, duration=1.0)
    during = record(eng, 1.0)  # 50 whole periods: the lines fall on bins
    x = during["lateral_force"] - during["lateral_force"].mean()
    spectrum = 2 * np.abs(np.fft.rfft(x)) / x.size  # amplitude per bin, 1 Hz apart
    per_volt = eng._c.kn[K_LL] / eng.nominal.lateral_head.sensitivity  # N per V, read nominally
    for h in (1, 3, 5):
        assert spectrum[50 * h] == pytest.approx(per_volt * amplitude / h, rel=0.05), h
    floor = np.median(spectrum[20:400])
    assert spectrum[50] > 50 * floor and spectrum[100] < 5 * floor  # odd harmonics only


def scurve(d, s, w):
    return s * d * np.exp(-0.5 * (d / w) ** 2)


def inverse_scurve(v, s, w):
    """The deflection below the peak that a head of sensitivity ``s`` and peak ``w`` reads as ``v``."""
    d = v / s
    for _ in range(50):  # Newton on the rising branch
        g = np.exp(-0.5 * (d / w) ** 2)
        d -= (s * d * g - v) / (s * g * (1 - (d / w) ** 2))
    return d


def test_a_drift_step_steps_the_channel_by_the_stiffness_times_the_step(scene):
    eng, control = sliding(scene), sliding(scene)  # the same seed: the same noise, sample by sample
    step = 0.2e-6
    eng.inject("drift_step", step, duration=0.5)
    faulted, plain = record(eng, 0.5), record(control, 0.5)
    # the first 5 ms: the step itself, before the loop (through the heads' cross-coupling) moves
    # the true load and with it the friction (slowly: the loop's bandwidth is a few hertz)
    jump = np.median((faulted["lateral_force"] - plain["lateral_force"])[:50])
    # what the step does on the S-curves: the true head's input moves by the step, the voltage
    # follows its curve, and the nominal head reads the voltage back
    t, n = eng.true.lateral_head, eng.nominal.lateral_head
    v0 = np.median(plain["lateral_head"])
    x = inverse_scurve(v0, t.sensitivity, t.peak)
    moved = inverse_scurve(scurve(x + step, t.sensitivity, t.peak), n.sensitivity, n.peak)
    expected = eng._c.kn[K_LL] * (moved - inverse_scurve(v0, n.sensitivity, n.peak))
    assert jump == pytest.approx(expected, rel=0.01)
    assert expected == pytest.approx(head_gain(eng) * step, rel=0.1)  # to first order


def test_the_piezo_at_the_end_of_its_range_loses_the_contact_and_says_so(scene):
    eng = sliding(scene)
    eng.inject("piezo_end_of_range", 200e-6, duration=4.0)
    during = record(eng, 4.0)
    f = flags(during)
    assert np.all(f[-1000:] & (FLAG_PIEZO_STOP | FLAG_LOOP_SATURATED))  # the loop runs out of piezo
    assert np.all(f[-1000:] & FLAG_NO_CONTACT)
    assert abs(during["normal_force"][-1000:].mean()) < 0.05 * F_N


def manual(scene, extension):
    """An engine with the tip retracted and the piezo driven directly to ``extension``."""
    eng = scene.engine()
    eng.hold()
    record(eng, 0.5)
    eng.set_piezo(extension)
    record(eng, 0.5)
    return eng


def test_piezo_creep_follows_a_move_with_its_fraction_and_time_constant(scene):
    e0, step, c, tau = 10e-6, 1e-6, 0.2, 0.5
    eng = manual(scene, e0)
    eng.inject("piezo_creep", c, creep_time=tau)
    record(eng, 0.1)
    eng.set_piezo(e0 + step)
    data = record(eng, 2.0)
    moved = data["piezo_extension"] - e0
    t = data["time"] - data["time"][0]
    for at in (0.25, 0.5, 1.0):  # u(t) = step (1 - c e^{-t/tau}), once the piezo's own step is over
        i = np.searchsorted(t, at)
        got = moved[i - 20 : i + 20].mean()
        assert got == pytest.approx(step * (1 - c * math.exp(-at / tau)), rel=0.01), at


def test_piezo_hysteresis_leaves_the_extension_apart_by_the_play_on_the_way_up_and_down(scene):
    e0, h, w = 10e-6, 0.4e-6, 0.5
    eng = manual(scene, e0)
    eng.inject("piezo_hysteresis", h, weight=w)
    ext, at = {}, e0
    for name, target in (("up", e0 + 2e-6), ("back", e0), ("down", e0 - 2e-6), ("return", e0)):
        # a ramp of small steps: a step rings through the piezo's resonance, and the play follows
        # the overshoot (physics too, but not this law's)
        for u in np.linspace(at, target, 81)[1:]:
            eng.set_piezo(u)
            eng.advance(20)
        at = target
        ext[name] = record(eng, 0.3)["piezo_extension"][-500:].mean()
    # at one command, coming down leaves the output w h above where going up left it
    assert ext["back"] - ext["return"] == pytest.approx(w * h, rel=0.05)
    assert ext["up"] == pytest.approx(e0 + 2e-6 - 0.5 * w * h, abs=0.05 * w * h)


def test_a_stalled_stage_stands_while_sliding_and_moves_again_after(scene):
    eng = sliding(scene)
    eng.inject("stage_stall", duration=1.0)
    during = record(eng, 1.0)
    after = record(eng, 1.0)
    assert np.ptp(during["stage_position"]) < 1e-12
    assert np.ptp(after["stage_position"]) > 10e-6  # 28 um/s, once it has accelerated again
    assert eng.phase == "sliding"


def test_tip_wear_lowers_the_depth_as_the_steady_depth_of_the_grown_tip(scene):
    eng, control = sliding(scene, seconds=6.0), sliding(scene, seconds=6.0)
    growth = 0.01  # m of R per m slid
    x0 = eng._s.stg[0]
    eng.inject("tip_wear", growth)
    record(eng, 3.0), record(control, 3.0)
    end, plain = record(eng, 0.5), record(control, 0.5)
    r0 = eng.contact.R
    r1 = r0 + growth * (end["stage_position"].mean() - x0)
    v = eng.drive_speed
    expected = steady.steady_depth(eng.contact.with_(R=r1), F_N, v) - steady.steady_depth(eng.contact, F_N, v)
    got = end["depth"].mean() - plain["depth"].mean()  # the same noise and drift in both
    assert expected < 0 and got == pytest.approx(expected, rel=0.1)


def test_a_contaminated_patch_changes_the_friction_while_the_tip_is_on_it(scene):
    eng = sliding(scene, seconds=6.0)
    before = record(eng, 0.5)
    x = before["stage_position"][-1]
    width = 40e-6
    eng.inject("contaminated_patch", 0.5, at_position=x + 5e-6, width=width)
    data = record(eng, 3.0)
    pos = data["stage_position"]
    inside = (pos > x + 5e-6 + 0.5 * width) & (pos < x + 5e-6 + width)  # its second half: settled
    assert inside.sum() > 1000
    v = eng.drive_speed
    p = eng.contact
    ratio = steady.steady_state(p.with_(sigma0=0.5 * p.sigma0), F_N, v).friction_force / (
        steady.steady_state(p, F_N, v).friction_force
    )
    got = data["lateral_force"][inside].mean() / before["lateral_force"].mean()
    assert got == pytest.approx(ratio, rel=0.03)
    assert eng.faults.idle  # the stage has left the patch: it is over


def test_a_film_that_ends_puts_the_tip_on_the_substrate(scene):
    eng = sliding(scene, seconds=6.0)
    before = record(eng, 0.5)
    eng.inject("film_end", 2e9, at_position=before["stage_position"][-1] + 2e-6)
    record(eng, 1.0)
    on = record(eng, 0.5)
    v = eng.drive_speed
    sub = eng.contact.with_(sigma0=2e9, E_star=70e9)
    expected = steady.steady_depth(sub, F_N, v) - steady.steady_depth(eng.contact, F_N, v)
    got = on["depth"].mean() - before["depth"].mean()
    assert got == pytest.approx(expected, rel=0.1)
    assert steady.steady_depth(sub, F_N, v) < 0.3 * steady.steady_depth(eng.contact, F_N, v)


def test_a_scheduled_scene_repeats_bit_for_bit_and_differs_where_a_fault_begins():
    sc = scenes.load("faults")
    assert len(sc.faults) >= 3

    def run(scene):
        return concatenate(list(scene.engine().run(12.0, block_seconds=0.1)))

    a, b = run(sc), run(sc)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    plain = run(scenes.load("fig6"))
    first = min(f["at"] for f in sc.faults if "at" in f)
    differs = np.flatnonzero(a["lateral_force"] != plain["lateral_force"])
    assert differs.size and a["time"][differs[0]] == pytest.approx(first, abs=1.5 / RATE)


def test_clearing_leaves_the_instrument_as_it_was(scene):
    eng = sliding(scene)
    saved = {name: getattr(eng._c, name).copy() for name in eng._c._fields}
    kinds = ("head_power_loss", "drift_step", "piezo_end_of_range", "tip_wear", "stage_stall", "noise_burst")
    for kind in kinds:
        eng.inject(kind)
    record(eng, 0.2)
    assert eng.clear_injected() == 6
    loop_own = [I_U0, I_UDOT, I_TA, I_VS]  # the tick loop's own per-period slots of the kernel vector
    for name, a in saved.items():
        now = getattr(eng._c, name)
        if name == "k":
            now, a = np.delete(now, loop_own), np.delete(a, loop_own)
        assert np.array_equal(now, a), name
    assert eng.faults.idle and int(eng._s.md[faults.MD_DISTURBED]) == 0
