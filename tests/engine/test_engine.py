"""The instrument around the contact: landing, Fig. 6, the loop's bandwidth, calibration."""

import numpy as np
import pytest

from lfa_sim.config import scenes
from lfa_sim.engine import Engine, Instrument, concatenate
from lfa_sim.engine.calibration import calibrate, draw_true
from lfa_sim.instrument.controller import FeedbackLoop
from lfa_sim.instrument.heads import FocusErrorHead
from lfa_sim.instrument.springs import LeafSprings
from lfa_sim.outputs import measure
from lfa_sim.physics.parameters import Parameters
from lfa_sim.trajectory import analyse, simulate


@pytest.fixture(scope="module")
def fig6_run():
    eng = scenes.load("fig6").engine()
    return eng, concatenate(eng.run(14.0))


def test_landing_holds_the_setpoint_then_the_stage_starts():
    sc = scenes.load("table1")
    eng = sc.engine()
    phases = []
    for _block in eng.run(2.0, block_seconds=0.05):
        phases.append(eng.phase)
    assert phases[0] == "approaching" and "in contact" in phases and phases[-1] == "sliding"
    d = concatenate(eng.run(0.2))
    assert np.mean(d["normal_force"]) == pytest.approx(sc.normal_force, rel=5e-3)
    assert np.all(d["stage_position"] > 0)


def test_fig6_stick_slip_with_its_normal_displacements(fig6_run):
    eng, d = fig6_run
    half = slice(d["time"].size // 2, None)
    fl, z = d["lateral_force"][half], d["depth"][half]
    reg = measure.regime(fl, eng.sample_rate, whole=True)
    assert reg["regime"] == "stick-slip"
    # the tip is deeper while F_l rises than while it falls in the slip (Fig. 6a, b)
    s = measure.smooth(fl, 10)
    rate = np.gradient(s) * eng.sample_rate
    rising = rate > 0
    slipping = rate < 0.5 * rate.min()
    assert np.mean(z[rising]) > np.mean(z[slipping]) + 2e-7
    # the deepest point is reached in the stick, F_l well up its swing, not in a slip: there
    # F_l creeps over a plateau (its rate within the noise of 0), so which side of zero the
    # rate is at the top of the depth is the noise's (9 of 12 seeds "rising", either build)
    top = np.argmax(measure.smooth(z, 10))
    assert not slipping[top] and s[top] > s.min() + 0.4 * (s.max() - s.min())
    # F_l against z: one limit cycle (Fig. 6c): every cycle peaks at the same F_l and depth
    s100, z100 = measure.smooth(fl, 100), measure.smooth(z, 100)
    mid = 0.5 * (s100.max() + s100.min())
    up = np.nonzero((s100[:-1] < mid) & (s100[1:] >= mid))[0]
    peaks = np.array([(s100[a:b].max(), z100[a:b].max()) for a, b in zip(up[:-1], up[1:])])
    assert len(peaks) >= 4
    assert np.ptp(peaks[:, 0]) < 0.01 * peaks[:, 0].mean()
    assert np.ptp(peaks[:, 1]) < 0.05 * peaks[:, 1].mean()


def excursion(loop: FeedbackLoop, seed=3) -> float:
    eng = Engine(Parameters(), 7.2e-3, 28e-6, nominal=Instrument(loop=loop), seed=seed)
    d = concatenate(eng.run(12.0))
    return measure.normal_force_excursion(d["true_normal_force"], 7.2e-3)


def test_the_loop_bandwidth_orders_the_normal_force_excursion():
    default = FeedbackLoop()
    fast = FeedbackLoop(gain=4 * default.gain, integral_time=default.integral_time / 4)
    slow = FeedbackLoop(gain=default.gain / 4, integral_time=default.integral_time * 4)
    e_fast, e_default, e_slow = excursion(fast), excursion(default), excursion(slow)
    assert 0.01 < e_default < 0.10  # a few percent, as in the paper (about 6%)
    assert e_fast < e_default < e_slow


def regime_at(loop: FeedbackLoop, fn: float, seconds: float = 30.0) -> str:
    eng = Engine(Parameters(), fn, 28e-6, nominal=Instrument(loop=loop), seed=4)
    d = concatenate(eng.run(seconds))
    return measure.regime(d["true_lateral_force"], eng.sample_rate)["regime"]


def test_a_slow_loop_moves_the_stability_boundary_up():
    """At 28 um/s Eq. (26) puts the boundary near 1.6 mN. With the default loop (a few Hz) the
    normal spring gives way as the tip sinks, and 3.3 mN still slides steadily; a loop four
    times faster, or an ideal one, restores the stick-slip the model predicts."""
    from lfa_sim.physics.stability import stability_boundary

    assert stability_boundary(Parameters(), 28e-6)[0][0] < 3.3e-3 / 2
    default = FeedbackLoop()
    fast = FeedbackLoop(gain=4 * default.gain)
    assert regime_at(default, 3.3e-3) == "steady"
    assert regime_at(fast, 3.3e-3) == "stick-slip"
    assert regime_at(FeedbackLoop(ideal=True), 3.3e-3) == "stick-slip"
    assert regime_at(default, 5e-3) == "stick-slip"  # the shifted boundary lies below 5 mN


def test_ideal_loop_is_the_paper_reduced_system():
    inst = Instrument(loop=FeedbackLoop(ideal=True))
    eng = Engine(Parameters(), 7.2e-3, 28e-6, nominal=inst, seed=1)
    d = concatenate(eng.run(25.0))
    assert np.all(d["true_normal_force"][d["true_depth"] > 0] == 7.2e-3)
    half = slice(d["time"].size // 2, None)
    ours = measure.regime(d["true_lateral_force"][half], eng.sample_rate, whole=True)
    ref = analyse(simulate(Parameters(), 7.2e-3, 28e-6, 20.0, model="reduced", rtol=1e-9))
    assert ours["period_s"] == pytest.approx(ref["period_s"], rel=5e-3)
    assert np.max(d["true_lateral_force"][half]) == pytest.approx(ref["lateral_force_max_N"], rel=3e-3)


def test_cross_talk_enters_the_loop():
    """The calibration knows no cross-coupling; the unit has c_nl/c_l = 1%.  The loop holds the
    *measured* force k_n dz, while dz = c_n F_n + c_nl F_l: the true load is off by
    c_nl k_n F_l = 0.01 (k_n / k_l) F_l."""
    true = Instrument(springs=LeafSprings(cross_nl=0.01, cross_ln=0.0))
    nominal = Instrument(springs=LeafSprings(cross_nl=0.0, cross_ln=0.0))
    fn = 1.5e-3  # steady sliding at 28 um/s
    eng = Engine(Parameters(), fn, 28e-6, nominal=nominal, true=true, seed=2)
    d = concatenate(eng.run(5.0))
    late = slice(-10000, None)
    assert np.mean(d["normal_force"][late]) == pytest.approx(fn, rel=2e-3)
    shift = np.mean(d["true_normal_force"][late]) - fn
    predicted = -0.01 * (1000.0 / 137.0) * np.mean(d["true_lateral_force"][late])
    assert shift == pytest.approx(predicted, rel=0.05)
    assert abs(shift) > 0.05 * fn  # large enough to matter


def test_same_seed_same_run_and_noise_is_seeded():
    a = concatenate(scenes.load("fig6").engine().run(0.5))
    b = concatenate(scenes.load("fig6").engine().run(0.5))
    c = concatenate(scenes.load("fig6").engine(seed=99).run(0.5))
    np.testing.assert_array_equal(a["normal_head"], b["normal_head"])
    assert not np.array_equal(a["normal_head"], c["normal_head"])


def test_head_noise_sets_the_resolution():
    quiet = FocusErrorHead(white_noise=0.0, pink_noise=0.0, drift=0.0)
    eng = Engine(Parameters(), 7.2e-3, 0.0, nominal=Instrument(lateral_head=quiet), seed=4)
    d = concatenate(eng.run(1.5))
    lat = d["lateral_head"][-5000:] / 5e4
    eng2 = Engine(Parameters(), 7.2e-3, 0.0, seed=4)
    d2 = concatenate(eng2.run(1.5))
    lat2 = d2["lateral_head"][-5000:] / 5e4
    assert np.std(lat) < 2e-9  # quantisation only (3 nm steps, dithered by nothing)
    assert 8e-9 < np.std(lat2 - lat2.mean()) < 15e-9  # the paper's 10 nm


def test_the_tick_loop_draws_the_noise_kernels_stream():
    """The heads' noise drawn inside the tick loop is :func:`noise_block`'s from the same seed,
    sample by sample in its order (lateral, then normal): while the tip approaches, the lateral
    head sees a zero deflection, so its channel is the ADC's reading of that noise alone."""
    from lfa_sim.engine.layout import FLAG_NO_CONTACT
    from lfa_sim.instrument.daq import DQ_BITS, DQ_RANGE, adc
    from lfa_sim.instrument.heads import HEAD_OFFSET, HEAD_S, HV_TRUE_LATERAL, noise_block

    sc = scenes.load("fig6")
    eng = sc.engine()
    hv, dq = eng._c.hv, eng._c.dq
    assert hv[HV_TRUE_LATERAL + HEAD_OFFSET] == 0.0  # the S-curve and its filter stay at 0
    n = 2000
    d = eng.advance(n).data
    free = (d["flags"].astype(int) & FLAG_NO_CONTACT) != 0
    n = int(np.argmin(free))  # the samples before the landing
    assert n > 100 and np.all(free[:n])
    z = sc.engine()._noise
    drawn = np.empty((n, 2))
    noise_block(z.rng, z.nz, z.ns, z.rows, drawn)
    s_l = hv[HV_TRUE_LATERAL + HEAD_S]
    expected = [adc(s_l * x, dq[DQ_BITS], dq[DQ_RANGE])[0] for x in drawn[:, 0]]
    np.testing.assert_array_equal(d["lateral_head"][:n], expected)
    assert np.std(drawn[:, 0]) == pytest.approx(10e-9, rel=0.1)  # and it is the scene's noise


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_calibration_recovers_the_true_constants(seed):
    nom = Instrument()
    true = draw_true(nom, seed)
    eng = Engine(Parameters(), 7.2e-3, 28e-6, nominal=nom, true=true, seed=seed)
    cal = calibrate(eng)
    assert cal.lateral_sensitivity == pytest.approx(true.lateral_head.sensitivity, rel=0.1)
    assert cal.normal_sensitivity == pytest.approx(true.normal_head.sensitivity, rel=0.1)
    assert cal.cross_nl == pytest.approx(true.springs.cross_nl, rel=0.1)
    # and better than the nominal values were, for the sensitivities
    assert abs(cal.normal_sensitivity / true.normal_head.sensitivity - 1) < max(
        0.02, abs(nom.normal_head.sensitivity / true.normal_head.sensitivity - 1)
    )


def test_memory_stays_flat_over_long_runs():
    import tracemalloc

    eng = scenes.load("fig6").engine()
    tracemalloc.start()
    held = []
    for i, _ in enumerate(eng.run(60.0)):
        if i % 10 == 9:
            held.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    assert max(held) - min(held) < 1e6


def test_nothing_is_held_from_call_to_call():
    """Many short blocks (a server's): Python memory stays where it settles.  An entry into the
    tick loop without reference counts kept about 50 bytes a call (the noise's generator)."""
    import gc
    import tracemalloc

    eng = scenes.with_overrides(scenes.load("fig6"), ["stage.travel=0.02"]).engine()
    eng.advance(100)
    tracemalloc.start()
    held = []
    for _ in range(4):
        for _ in range(2000):
            eng.advance(10)
        gc.collect()
        held.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    # the leak held about 200 kB over these 4 000 calls; what numba keeps of the generator
    # grows in steps to a bound (up to 33 kB here in 4 000 calls, about 0.1 MB in all)
    assert held[-1] - held[1] < 80e3


def test_the_tick_breakdown_accounts_for_every_period():
    """``bench realtime``'s breakdown: the stick and slip periods make up the run, their steps
    per sample average to the whole's, every period takes at least one step (the stepper's
    largest step is the sample period), and slip, where the tip accelerates, takes more."""
    from lfa_sim.bench.realtime import breakdown

    bd = breakdown("fig6", seconds=1.0, start=6.0, repeats=1)
    stick, slip, whole = bd["stick"], bd["slip"], bd["all"]
    assert stick["fraction"] + slip["fraction"] == pytest.approx(1.0)
    assert 0.0 < slip["fraction"] < 1.0  # the window holds a slip
    mean = stick["fraction"] * stick["steps_per_sample"] + slip["fraction"] * slip["steps_per_sample"]
    assert mean == pytest.approx(whole["steps_per_sample"])
    assert stick["steps_per_sample"] >= 1.0 and slip["steps_per_sample"] > stick["steps_per_sample"]
    assert bd["in_contact_throughout"]
    assert 0.0 < bd["contact_ns_per_tick"] < bd["tick_loop_quiet_ns_per_tick"]
    assert bd["noise_alone_ns_per_tick"] > 0.0


def test_the_instrument_against_lsoda_is_timed_in_turns():
    """``bench realtime``'s ratio: both timed in turn, the ratio that of the medians (with two
    turns it lies between the turns' own), LSODA's solve complete; none for a contact that has
    no Eq. (26)."""
    from lfa_sim.bench.realtime import against_lsoda

    res = against_lsoda("fig6", seconds=0.5, repeats=2, progress=lambda *a: None)
    assert res["lsoda_status"] == 0
    assert res["ratio"] == pytest.approx(res["lsoda_s"] / res["instrument_s"])
    lo, hi = res["ratio_range"]
    assert 0.0 < lo <= res["ratio"] * (1 + 1e-12) and res["ratio"] <= hi * (1 + 1e-12)
    assert res["ns_per_tick"] == pytest.approx(res["instrument_s"] / 5000 * 1e9)
    assert against_lsoda("rate_state", seconds=0.1, repeats=1) is None


def test_the_sprung_stepper_reuses_its_last_right_hand_side_only_where_it_holds():
    """A period that starts where the last ended, on its state and its promised piezo
    position, starts from the last right-hand side: the run is the one with a fresh first
    evaluation every period (to round-off), on one evaluation fewer per period in contact."""
    from lfa_sim.engine.layout import FLAG_NO_CONTACT
    from lfa_sim.numerics.sprung_ros2 import WC_FT
    from lfa_sim.numerics.toolbox import S_RHS

    sc = scenes.with_overrides(scenes.load("fig6"), ["stage.travel=0.001"])
    n = 6000  # through the landing and into the first loading
    reuse, fresh = sc.engine(), sc.engine()
    a, b = [], []
    for _ in range(n):
        a.append(reuse.advance(1))
        fresh._w.wc[WC_FT] = np.nan  # forget the last right-hand side
        b.append(fresh.advance(1))
    a, b = concatenate(a), concatenate(b)
    for name in ("true_lateral_force", "true_normal_force", "true_depth", "piezo_extension"):
        np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-9 * np.max(np.abs(b[name])))
    in_contact = int(np.sum((b["flags"].astype(int) & FLAG_NO_CONTACT) == 0))
    assert in_contact > n // 2
    saved = fresh._w.stats[S_RHS] - reuse._w.stats[S_RHS]
    assert saved >= 0.9 * in_contact


def test_the_tick_loop_inlines_every_instrument_kernel_it_calls():
    # a kernel the loop calls as a function of its own, compiled from Python before the loop in
    # the same process, made the loop compiled (and cached) after it about 20-25% slower.
    # Inlined, the loop's code does not depend on what ran before it.
    import inspect

    from numba.core.registry import CPUDispatcher

    from lfa_sim.engine import ticks as T

    called = {}
    for name in T.ticks.py_func.__code__.co_names:
        obj = getattr(T, name, None)
        if isinstance(obj, CPUDispatcher):
            called[name] = obj
    instrument = {
        n: d
        for n, d in called.items()
        if inspect.getmodule(d.py_func).__name__.startswith("lfa_sim.instrument")
    }
    assert {"pi_step", "biquad", "adc", "scurve_and_slope", "inverse_scurve_and_slope", "piezo_step"} <= set(
        instrument
    )
    not_inlined = sorted(n for n, d in instrument.items() if d.targetoptions.get("inline") != "always")
    assert not_inlined == []
    # and what they call in turn
    assert T.piezo_step.py_func.__globals__["piezo_output"].targetoptions.get("inline") == "always"


@pytest.mark.parametrize("name", ["gain", "integral_time"])
def test_the_loops_setter_takes_what_the_scene_takes_and_no_more(name):
    """The engine's set_gains checks with the loop's quantities (the scene's [loop] ranges): a
    value just past either end is refused, naming the field and the range; the ends are taken."""
    from lfa_sim.errors import ParameterError
    from lfa_sim.quantity import quantities

    q = quantities(FeedbackLoop)[name]
    eng = scenes.load("fig6").engine()
    other = {"gain": eng.loop_gain, "integral_time": eng.loop_integral_time}

    def set_(value):
        eng.set_gains(**{**other, name: value})

    for inside in (q.low, q.high):
        set_(inside)
        assert (eng.loop_gain if name == "gain" else eng.loop_integral_time) == inside
    for outside in (q.low * 0.999, q.high * 1.001, float("nan")):
        with pytest.raises(ParameterError) as err:
            set_(outside)
        assert name in str(err.value) and q.expected() in str(err.value)
