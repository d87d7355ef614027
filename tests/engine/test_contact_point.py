"""The depth channel's zero, found at every approach from the measured signals: the measured
depth against the true one, with exact calibration, at light and heavier loads, approach after
approach on one instrument (the server's device)."""

import numpy as np
import pytest

from lfa_sim.config import scenes
from lfa_sim.device.core import Device
from lfa_sim.engine.contact_point import ContactFinder

LOADS = (0.5e-3, 1e-3, 2e-3, 3e-3, 5e-3)  # N
EXACT = ["calibration.spring_constants=0", "calibration.cross_coupling=0", "calibration.head_sensitivity=0"]


def device(scene: str) -> Device:
    dev = Device(scene)
    dev._load(scenes.with_overrides(scenes.load(scene), EXACT))
    return dev


def depths(dev: Device, load: float, slide: bool) -> tuple[float, float]:
    """One approach to ``load`` (held, or sliding), the mean measured and true depth over its
    last second; then the tip retracted and parked, as between two measurements."""
    e = dev.engine
    e.home_stage()
    e.approach(load)
    for _ in range(3):
        e.advance(1000)
    if slide:
        e.start()
    blocks = [e.advance(1000) for _ in range(30)]
    measured = np.concatenate([b.data["depth"] for b in blocks[-10:]])
    true = np.concatenate([b.data["true_depth"] for b in blocks[-10:]])
    e.retract()
    for _ in range(15):
        e.advance(1000)
    return float(measured.mean()), float(true.mean())


@pytest.mark.parametrize("scene", ["fig6", "table1"])
@pytest.mark.parametrize("slide", [False, True], ids=["held", "sliding"])
def test_the_measured_depth_is_the_true_one_at_every_load_and_approach(scene, slide):
    dev = device(scene)
    e = dev.engine
    e.hold()
    for _ in range(10):  # parked: the noise the threshold is set from
        e.advance(1000)
    rows = []
    for load in LOADS:
        m, t = depths(dev, load, slide)
        rows.append((load, m, t))
    print("\n".join(f"{scene} {load * 1e3:g} mN: measured {m * 1e9:.1f} nm, true {t * 1e9:.1f} nm"
                    for load, m, t in rows))  # fmt: skip
    for load, m, t in rows:
        assert abs(m - t) <= max(0.1 * t, 10e-9), (load, m, t)


def test_over_seeds_the_zeros_error_is_a_few_nanometres():
    """The noise's share: 8 draws of the heads' noise at 1 mN, sliding (33-65 nm deep)."""
    errors = []
    for seed in range(8):
        dev = Device("fig6")
        dev._load(scenes.with_overrides(scenes.load("fig6"), [*EXACT, f"calibration.seed={seed}"]))
        dev.engine.hold()
        for _ in range(10):
            dev.engine.advance(1000)
        m, t = depths(dev, 1e-3, slide=True)
        errors.append(m - t)
    rms = float(np.sqrt(np.mean(np.square(errors))))
    print(f"depth error at 1 mN over 8 draws: rms {rms * 1e9:.1f} nm, {np.round(np.array(errors) * 1e9, 1)}")
    assert rms < 8e-9


def test_the_finder_ignores_noise_and_finds_a_ramps_onset():
    """The finder on made-up signals: white noise of 10 uN on the free tip, then a force rising
    from sample 700 at 2 uN per sample; the onset found within a few samples, not before it."""
    rng = np.random.default_rng(1)
    n = 1500
    ext = 30e-6 + 2e-9 * np.arange(n)  # the piezo at 20 um/s, 10 kHz
    force = np.where(np.arange(n) >= 700, 2e-6 * (np.arange(n) - 700), 0.0)
    finder = ContactFinder()
    finder.free(rng.normal(0.0, 10e-6, 3000))
    finder.arm(setpoint=1e-3)
    fn = force + rng.normal(0.0, 10e-6, n)
    raw = ext - force / 1000.0  # extension less the deflection
    found = None
    for i in range(0, n, 100):  # in blocks, as the engine feeds it
        found = finder.feed(fn[i : i + 100], raw[i : i + 100], ext[i : i + 100])
        if found:
            break
    assert found is not None
    onset, zero = found
    assert abs(onset - 700) <= 5
    assert abs(zero - raw[700]) < 15e-9
    # noise alone never triggers it
    quiet = ContactFinder()
    quiet.free(rng.normal(0.0, 10e-6, 3000))
    quiet.arm(setpoint=1e-3)
    for _ in range(50):
        assert quiet.feed(rng.normal(0.0, 10e-6, 100), ext[:100], ext[:100]) is None
