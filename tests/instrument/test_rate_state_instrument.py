"""A rate-and-state contact under the instrument's springs, heads and loop."""

import math

import numpy as np
import pytest

from lfa_sim.config import scenes
from lfa_sim.engine.facade import concatenate
from lfa_sim.physics import rate_state as rs


@pytest.mark.parametrize("ideal", [False, True])
def test_steady_sliding_on_the_instrument_is_the_laws(ideal):
    # the heads' 1/f noise and drift move a 2 s mean of the measured friction coefficient by
    # about 1e-3 (a few nm of the normal head's, times k_n, over F_n; 5e-4 to 1.7e-3 over five
    # seeds): off, so that what is compared is the calibration; the white noise stays
    quiet = [f"heads.{h}.{n}=0" for h in ("lateral", "normal") for n in ("pink_noise", "drift")]
    sets = ["operating.drive_speed=1e-5", *quiet] + (["loop.ideal=true"] if ideal else [])
    sc = scenes.with_overrides(scenes.load("rate_state"), sets)
    e = sc.engine()
    d = concatenate(list(e.run(12.0)))
    last = slice(-20_000, None)
    mu_true = np.mean(d["true_lateral_force"][last]) / np.mean(d["true_normal_force"][last])
    mu_ss, _, _ = rs.steady_state(sc.contact, 1e-5)
    assert mu_true == pytest.approx(float(mu_ss), abs=2e-4)
    # the measured channels see it too (the scene is calibrated exactly), and nothing indents
    mu_meas = np.mean(d["lateral_force"][last]) / np.mean(d["normal_force"][last])
    # (within 1e-5 with the finite loop; the ideal loop's read 3e-4 low, 7e-4 without noise)
    assert mu_meas == pytest.approx(mu_true, abs=1e-3)
    assert np.all(d["true_depth"][last] == 0.0)
    assert e.steps_per_sample < 3.0


def test_the_instrument_follows_a_velocity_step_as_the_spring_slider_does():
    # the instrument's true friction against the spring-slider driven by the same stage record:
    # they differ by what the spring-slider leaves out (loop, cross-coupling), a small fraction
    # of the step's direct effect
    from lfa_sim.trajectory.rate_state import LoadPoint, velocity_steps

    sc = scenes.load("rate_state")
    e = sc.engine()
    list(e.run(30.0))
    e.set_drive_speed(1e-5)
    d = concatenate(list(e.run(3.0)))
    mu = d["true_lateral_force"] / d["true_normal_force"]
    # the stage takes a few ms to reach its new speed; the spring-slider steps at once, so
    # compare after that
    r = velocity_steps(
        sc.contact, 5e-3, sc.nominal.springs.k_l, LoadPoint((1e-6, 1e-5), (0.0, 1.0), 4.0, 1e4)
    )
    model = np.interp(d["time"] - d["time"][0] + 1.0, r.time, r.friction)
    direct = sc.contact.a * math.log(10.0)
    late = slice(500, None)
    assert np.max(np.abs(mu[late] - model[late])) < 0.1 * direct
    assert np.max(mu) - mu[0] > 0.5 * direct  # the direct effect is there
