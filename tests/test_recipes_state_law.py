"""docs/how-to/extending.md's new evolution law of the rate-and-state family, followed on a copy of
the package (see tests/test_recipes.py)."""

import json
import math

import pytest

from tests.test_recipes import changed, copy_package, edit, run

PRZ = """
import json, math
from lfa_sim.config import scenes
from lfa_sim.physics import rate_state
from lfa_sim.physics.parameters import Parameters
from lfa_sim.trajectory.rate_state import LoadPoint, velocity_steps
p = Parameters(law="prz", a=0.01, b=0.015, d_c=1e-6, v_ref=1e-6)
out = {"k_c": rate_state.critical_stiffness(p, 5e-3),
       "k_c_aging": rate_state.critical_stiffness(p.with_(law="aging"), 5e-3)}
# a velocity step on a stiff spring-slider, 1 -> 10 um/s: the friction settles at mu_ss(10 um/s)
r = velocity_steps(p, 5e-3, 1e3, LoadPoint((1e-6, 10e-6), (0.0, 1.0), 6.0, 100.0))
out["step_ok"], out["mu_last"] = r.ok, float(r.friction[-1])
out["mu_ss"] = float(rate_state.steady_state(p, 10e-6)[0])
# the instrument (the tick loop, its springs and loop) at 10 um/s: sliding from about 2.5 s (the
# spring loads for 22 um at a stick), the last 5 s of 20 judged. D_c = 10 um: the first slip then
# starts from theta = 2.3 theta_ss; from 23 theta_ss (D_c = 1 um) the tick loop's ROS2 fails on
# this law
import numpy as np
sets = ["contact.law=prz", "contact.d_c=1e-5", "operating.drive_speed=1e-5"]
sc = scenes.with_overrides(scenes.load("rate_state"), sets)
eng = sc.engine()
mu, theta = [], []
while eng.time < 20.0:
    d = eng.advance(10000).data
    if eng.time > 15.0:
        mu.append(float(np.mean(d["true_lateral_force"] / d["true_normal_force"])))
        theta.append(float(eng._s.y[1]))
out["phase"], out["mu_mean"], out["theta_mean"] = eng.phase, float(np.mean(mu)), float(np.mean(theta))
ss = rate_state.steady_state(sc.contact, sc.drive_speed)
out["mu_ss_drive"], out["theta_ss_drive"] = float(ss[0]), float(ss[1])
print(json.dumps(out))
"""


def test_a_law_with_a_state_variable_takes_two_files(tmp_path):
    """A third evolution law of the rate-and-state family (Perrin, Rice and Zheng's quadratic
    law, theta' = 1 - (v theta / D_c)^2, written with its D_c so that theta_ss = D_c / v): its
    name and its kernel's branch. The linear analysis reads the law's own partials, so its
    critical stiffness is the closed form derived by hand here: about steady sliding the law
    linearises as the aging law with D_c / 2, k_c = 2 F_n (b - a) / D_c."""
    copy = copy_package(tmp_path)
    params, rs = copy / "physics" / "parameters.py", copy / "physics" / "rate_state.py"
    edit(params, 'RATE_STATE_LAWS = ("aging", "slip"', ', "prz"')
    edit(rs, "SLIP = 3\n", "PRZ = 4  # Perrin, Rice and Zheng's: theta' = 1 - (v theta / D_c)^2\n")
    edit(rs, 'CODES = {"aging": AGING, "slip": SLIP', ', "prz": PRZ')
    edit(
        rs,
        "    if x <= 0.0:\n        return 0.0, 0.0, 0.0\n",
        "    if code == PRZ:\n        return 1.0 - x * x, -2.0 * x * sv * theta / dc, -2.0 * x * av / dc\n",
        before=True,
    )
    assert changed(copy) == ["physics/parameters.py", "physics/rate_state.py"]

    res = json.loads(run(copy, tmp_path, PRZ))
    fn, a, b, dc = 5e-3, 0.01, 0.015, 1e-6
    assert res["k_c"] == pytest.approx(2 * fn * (b - a) / dc, rel=1e-9)
    assert res["k_c_aging"] == pytest.approx(fn * (b - a) / dc, rel=1e-12)
    assert res["step_ok"] and res["mu_last"] == pytest.approx(res["mu_ss"], rel=1e-6)
    assert res["mu_ss"] == pytest.approx(0.6 + (a - b) * math.log(10.0), rel=1e-12)
    # the tick loop slides steadily at the law's steady state (k_l = 137 N/m is above k_c = 50
    # N/m); the heads' noise, through the loop, moves F_n and the friction by a few 1e-4
    assert res["phase"] == "sliding"
    assert res["theta_mean"] == pytest.approx(res["theta_ss_drive"], rel=0.02)
    assert res["mu_mean"] == pytest.approx(res["mu_ss_drive"], rel=2e-3)
