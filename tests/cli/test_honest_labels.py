"""A regime is named only when the run could show it: ``simulate`` and ``run`` call a run
"undetermined", with the reason, when it is shorter than its loading transient and twice the
slowest growth or decay time of steady sliding from the linear analysis (one rule)."""

import json
import subprocess
import sys

from lfa_driver.analysis import MIN_JUDGED, slowest_time, too_short

from lfa_sim.physics import stability
from lfa_sim.physics.parameters import Parameters


def lfa_sim(*args) -> dict:
    r = subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args, "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_the_rule():
    assert too_short(10.0, 1.0, 2.0) == ""
    assert "twice the transient" in too_short(1.5, 1.0)
    assert "slowest growth or decay time" in too_short(10.0, 1.0, 25.0)
    assert too_short(MIN_JUDGED / 2, 0.0)
    # the slowest time from the eigenvalues: 1 / |Re| of the one with the largest real part
    assert slowest_time([-3.0, 0.5 + 2j, 0.5 - 2j]) == 2.0
    assert slowest_time([-1e6, -0.25]) == 4.0


def test_half_a_second_of_a_stick_slip_scene_is_undetermined_not_steady():
    res = lfa_sim("simulate", "--duration", "0.5")
    assert res["regime"] == "undetermined" and "slowest growth" in res["regime_why"]
    assert lfa_sim("simulate", "--duration", "20")["regime"] == "stick-slip"


def test_ten_seconds_where_the_growth_time_is_25_s_are_undetermined():
    p = Parameters()
    tau = slowest_time(stability.eigenvalues(p, 7.2e-3, 1e-6))
    assert 20.0 < tau < 30.0  # the slow growth at 1 um/s
    short = lfa_sim("simulate", "--normal-force", "7.2e-3", "--drive-speed", "1e-6", "--duration", "10")
    assert short["regime"] == "undetermined" and short["slowest_time_s"] == tau
    long = lfa_sim("simulate", "--normal-force", "7.2e-3", "--drive-speed", "1e-6", "--duration", "60")
    assert long["regime"] == "stick-slip" and long["regime_why"] == ""


def test_run_applies_the_same_rule_near_the_boundary():
    # 4% above Eq. (26)'s boundary the instability grows slowly: 10 s cannot tell (it was
    # called steady before)
    res = lfa_sim("run", "fig6", "--set", "operating.normal_force=1.7e-3", "--duration", "10")
    assert res["regime"] == "undetermined" and "slowest growth or decay time" in res["regime_why"]


def test_a_closed_pipe_ends_quietly():
    p = subprocess.Popen(
        [sys.executable, "-m", "lfa_sim.cli", "steady"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    p.stdout.close()  # the reader went away, as `| head` does
    with p.stderr:
        err = p.stderr.read().decode()
    assert p.wait() == 0 and err == ""
