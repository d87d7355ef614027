"""docs/EXTENDING.md followed on a copy of the package: a toy friction law (3 files, the scene
listing the paper's table included), a new evolution law of the rate-and-state family (2 files)
and a toy instrument component with a state on the loop's path (3 files), each then working end
to end with nothing else changed: through the tick loop at steady sliding, against closed forms
derived here, and for the component, in the loop's margins, which a simulated sine response
checks. Every file touched is counted, TOML included."""

import json
import math
import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import lfa_sim

PACKAGE = pathlib.Path(lfa_sim.__file__).resolve().parent


def copy_package(tmp_path):
    dst = tmp_path / "src" / "lfa_sim"
    shutil.copytree(PACKAGE, dst, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def edit(path: pathlib.Path, anchor: str, new: str, *, before=False):
    """Insert ``new`` after (or before) the one occurrence of ``anchor``."""
    text = path.read_text()
    assert text.count(anchor) == 1, f"{path.name}: the recipe's anchor {anchor!r} is not unique"
    path.write_text(text.replace(anchor, new + anchor if before else anchor + new))


def changed(copy: pathlib.Path) -> list[str]:
    """The files of the copy that differ from the package (or are new): every file, TOML too."""
    out = []
    for path in sorted(p for p in copy.rglob("*") if p.is_file()):
        rel = path.relative_to(copy)
        orig = PACKAGE / rel
        if not orig.exists() or orig.read_bytes() != path.read_bytes():
            out.append(str(rel))
    return out


def run(copy: pathlib.Path, tmp_path, code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["LFA_SIM_CACHE"] = str(tmp_path / "cache")
    head = f"import sys\nsys.path.insert(0, {str(copy.parent)!r})\nimport lfa_sim\n"
    head += f"assert lfa_sim.__file__.startswith({str(copy.parent)!r})\n"
    r = subprocess.run([sys.executable, "-c", head + code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    return r.stdout


def json_objects(text: str) -> list:
    """The JSON objects printed one after another."""
    dec, out, i = json.JSONDecoder(), [], 0
    while i < len(text):
        if text[i].isspace():
            i += 1
            continue
        obj, i = dec.raw_decode(text, i)
        out.append(obj)
    return out


TABLE1_CHECK = """
import tomllib, pathlib
listed = {}
text = (pathlib.Path(lfa_sim.__file__).parent / "config/scenes/table1.toml").read_text()
for section, table in tomllib.loads(text).items():
    for key, value in table.items():
        listed[f"{section}.{key}"] = value
paper = {p for p in lfa_sim.config.schema.VALUES if p.split(".")[0] in ("contact", "operating")}
assert paper <= set(listed), paper - set(listed)
assert all(lfa_sim.config.schema.VALUES[p].default == listed[p] for p in paper)
"""


def test_a_speed_only_law_takes_three_files(tmp_path):
    copy = copy_package(tmp_path)
    material, params = copy / "physics" / "material.py", copy / "physics" / "parameters.py"
    table1 = copy / "config" / "scenes" / "table1.toml"
    # parameters.py: the name, one parameter of its own, its kernel slot
    edit(params, 'LAW_CHOICES = ("bingham", "arctan"', ', "tanh"')
    edit(
        params,
        "    law: str = quantity(",
        '    tanh_speed: float = quantity(1e-3, "m/s", 1e-12, 1.0, "speed scale of the tanh law")\n',
        before=True,
    )
    n = int(re.search(r"^N_KERNEL = (\d+)$", params.read_text(), re.M).group(1))
    edit(params, f"N_KERNEL = {n}\n", f"I_TS = {n}  # the tanh law's speed scale (m/s)\n", before=True)
    text = params.read_text().replace(f"N_KERNEL = {n}\n", f"N_KERNEL = {n + 1}\n")
    params.write_text(text)
    edit(params, "    v[I_LAW] = law\n", "    v[I_TS] = p.tanh_speed\n")
    # material.py: a code, the kernels' branches, the numpy forms, the registry entry
    edit(material, "ARCTAN = 1\n", "TANH = 2\n")
    edit(material, "I_VISC, LAW_CHOICES", ", I_TS")
    edit(
        material,
        "    if law == BINGHAM:\n        if v > 0.0:",
        "    if law == TANH:\n        return sigma0 * math.tanh(v / p[I_TS]) + visc * v\n",
        before=True,
    )
    # the slope as 1 - tanh^2 (cosh^2 overflows past v / v_t ~ 355)
    edit(
        material,
        "    if law == BINGHAM:\n        return visc\n",
        "    if law == TANH:\n        th = math.tanh(v / p[I_TS])\n"
        "        return p[I_SIGMA0] * (1.0 - th * th) / p[I_TS] + visc\n",
        before=True,
    )
    edit(
        material,
        "@dataclass(frozen=True)\nclass Law:",
        "def _tanh_stress(p, v):\n    return p.sigma0 * np.tanh(v / p.tanh_speed) + p.eta * v / p.L\n\n\n"
        "def _tanh_slope(p, v):\n    return p.sigma0 * (1.0 - np.tanh(v / p.tanh_speed) ** 2) / p.tanh_speed"
        " + p.eta / p.L\n\n\n",
        before=True,
    )
    edit(
        material,
        '    "arctan": Law("arctan", ARCTAN, "arctan", True, _arctan_stress, _arctan_slope),\n',
        '    "tanh": Law("tanh", TANH, "tanh", False, _tanh_stress, _tanh_slope),\n',
    )
    # table1.toml: the paper's table, and the values of the contact beside it
    edit(
        table1,
        'law = "bingham"',
        "tanh_speed = 1e-3            # speed scale of the tanh law (m/s)\n",
        before=True,
    )
    assert changed(copy) == ["config/scenes/table1.toml", "physics/material.py", "physics/parameters.py"]

    out = run(
        copy,
        tmp_path,
        TABLE1_CHECK
        + """
import json
from lfa_sim.cli import main
from lfa_sim.config import scenes, schema
from lfa_sim.engine import linear
main(["steady", "--set", "law=tanh", "--set", "tanh_speed=1e-3", "--json"])
tr = __import__("lfa_sim.trajectory", fromlist=["simulate"]).simulate(
    schema.model_parameters({"law": "tanh", "tanh_speed": 1e-3}), 7.2e-3, 28e-6, 2.0, model="reduced"
)
print(json.dumps({"last_lateral_force": float(tr.lateral_force[-1]), "law": tr.plan.law}))
# the instrument: 40 s of sliding through the tick loop at half the load, then its steady sliding
sc = scenes.with_overrides(scenes.load("fig6"), ["contact.law=tanh", "operating.normal_force=2e-3"])
lin = linear.scan(sc, [2e-3])[0]
print(json.dumps({"scene_law": sc.contact.law, "help": schema.VALUES["contact.law"].quantity.help,
                  "true_lateral_force": lin.channels["true_lateral_force"],
                  "true_normal_force": lin.channels["true_normal_force"]}))
""",
    )
    st, sim, scene = json_objects(out)
    # the paper's steady state, computed here from Eqs. (22) and (27) with the tanh stress
    s0, eta, L, R, c, vs = 70e6, 20e6, 1e-6, 4e-6, 1.0, 28e-6

    def friction(fn):
        z0 = 0.5 * np.pi**2 * s0**2 * R / (4 * 4e9**2)
        z = (fn / (2 * np.pi * R) + z0 * eta * vs / L) / (s0 + eta * vs / L)
        area = 4 / 3 * np.sqrt(2 * R) * z**1.5 + c * 2 * np.pi * R * z
        return (s0 * np.tanh(vs / 1e-3) + eta * vs / L) * area

    assert st["friction_force_N"] == pytest.approx(friction(7.2e-3), rel=1e-12)
    assert st["stable"] is True
    assert sim["law"] == "tanh"
    # started 1% off steady sliding, it has settled onto it (stable: decays 1e-2 -> below 1e-4)
    assert sim["last_lateral_force"] == pytest.approx(friction(7.2e-3), rel=1e-4)
    # the tick loop's fixed point (the sprung tier, the springs, the loop) slides at the law's
    # friction, at the normal force the contact bears (the loop holds the measured one at 2 mN:
    # the true instrument's calibration differs from the nominal one)
    assert scene["scene_law"] == "tanh" and "tanh" in scene["help"]
    assert scene["true_normal_force"] == pytest.approx(2e-3, rel=0.1)
    assert scene["true_lateral_force"] == pytest.approx(friction(scene["true_normal_force"]), rel=1e-6)


LOWPASS = '''"""A toy component on the loop's path: a first-order low-pass on the measured normal force,
which the controller reads in its place (a digital filter after the ADC)."""

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..quantity import quantity
from ._jit import kernel_inline
from .component import Carried

LP_OUT = 0  # state: the filtered normal force (N)
N_LOWPASS = 1
LP_A = 0  # settings: 1 - exp(-dt / tau) (1)
N_LOWPASS_SETTINGS = 1


@dataclass(frozen=True)
class Lowpass:
    period_map: ClassVar[Carried] = Carried(scales=(1e-6,), controller_input=LP_OUT)
    tau: float = quantity(0.0, "s", 0.0, 1.0, "time constant of the low-pass on the measured F_n (0: off)")

    def pack(self, dt):
        out = np.empty(N_LOWPASS_SETTINGS)
        out[LP_A] = 1.0 - math.exp(-dt / self.tau) if self.tau > 0 else 1.0
        return out

    def new_state(self):
        return np.zeros(N_LOWPASS)


@kernel_inline
def lowpass_step(state, settings, x):
    a = settings[LP_A]
    state[LP_OUT] = a * x + (1.0 - a) * state[LP_OUT]
'''

SINE = """
import json, math
import numpy as np
from lfa_sim.config import scenes
from lfa_sim.cli import main
from lfa_sim.engine import linear
from lfa_sim.engine.layout import E_CMD, MANUAL, MD_PHASE, N_CH
from lfa_sim.engine.ticks import State, advance, quiet_noise

def at(tau):
    sets = ["operating.normal_force=2e-3", f"lowpass.tau={tau}"]
    return scenes.with_overrides(scenes.load("fig6"), sets)

def sine_response(L, lin, f, periods=8, fit=3, amp=5e-9):
    # the open loop simulated: the tick loop from the fixed point, all of its state carried on
    # from sample to sample, the piezo command a sine; the filtered force fitted at f
    eng = lin.engine
    pm = linear.PeriodMap(eng)
    pm._set(pm.base, lin.state)
    s = State(*(a.copy() for a in pm.base))
    s.md[MD_PHASE] = MANUAL
    c = pm.c._replace(k=pm.c.k.copy())
    u0, T = float(s.es[E_CMD]), 1.0 / eng.sample_rate
    y0 = float(s.lowpass[0])
    n = int(round(periods / (f * T)))
    y = np.empty(n)
    out, quiet = np.empty((1, N_CH)), quiet_noise()
    for k in range(n):
        s.es[E_CMD] = u0 + amp * math.sin(2 * math.pi * f * k * T)
        assert advance(1, s, c, eng._w, quiet, out) == 1
        y[k] = s.lowpass[0] - y0
    kk = np.arange(int(round((periods - fit) / (f * T))), n)
    w = 2 * math.pi * f * kk * T
    X = np.column_stack([np.sin(w), np.cos(w), np.ones(kk.size)])
    a, b, _ = np.linalg.lstsq(X, y[kk], rcond=None)[0]
    return L.controller(np.exp(2j * math.pi * f * T)) * complex(a, b) / amp

res = {}
for tau in (0.0, 0.02):
    L, lin = linear.loop(at(tau))
    m = L.margins()
    lc = sine_response(L, lin, m["crossover_Hz"])
    lp = sine_response(L, lin, m["phase_crossover_Hz"])
    res[str(tau)] = {"model": m, "sim_gain_at_crossover": abs(lc),
                     "sim_phase_margin_deg": 180.0 + math.degrees(np.angle(lc)),
                     "sim_gain_margin_dB": -20 * math.log10(abs(lp))}
print(json.dumps(res))
main(["loop", "--normal-force", "2e-3", "--set", "lowpass.tau=0.02", "--json"])
# the real engine with the filter, noise and all: 0.5 s of sliding, the controller holding the
# filtered force at the setpoint
eng = at(0.02).engine()
kept = []
while len(kept) < 5000 and eng.time < 30:
    b = eng.advance(100)
    if eng.phase == "sliding":
        kept.append(float(eng._s.lowpass[0]))
print(json.dumps({"sliding_samples": len(kept) * 100, "filtered_mean_N": float(np.mean(kept[-2000:])),
                  "flags": int(np.bitwise_or.reduce(b.data["flags"].astype(np.int64)))}))
"""


def test_an_in_loop_component_takes_three_files_and_the_loop_analysis_is_right(tmp_path):
    copy = copy_package(tmp_path)
    (copy / "instrument" / "lowpass.py").write_text(LOWPASS)
    assembly, ticks = copy / "instrument" / "assembly.py", copy / "engine" / "ticks.py"
    edit(assembly, "from .daq import Acquisition\n", "from .lowpass import Lowpass\n")
    edit(assembly, "    approach: Approach = field(default_factory=Approach)\n",
         "    lowpass: Lowpass = field(default_factory=Lowpass)\n")  # fmt: skip
    edit(ticks, "from ..instrument.piezo import piezo_step\n",
         "from ..instrument.lowpass import LP_OUT, lowpass_step\n")  # fmt: skip
    edit(ticks, '"y es md pz ctl stg filt', " lowpass")
    edit(ticks, '"k hv kn dq pv cp sp st atol', " lowpass_settings")
    edit(ticks, "    y, es, md, pz, ctl, stg, filt,", " lowpass,")
    edit(ticks, "    k, hv, kn, dq, pv, cp, sp, st, atol,", " lowpass_settings,")
    # after the ADC, and the controller reads it in the measured force's place
    edit(
        ticks,
        "        es[E_FNMEAS] = fn_meas\n",
        "        lowpass_step(lowpass, lowpass_settings, fn_meas)\n",
    )
    text = ticks.read_text()
    old = "pi_step(ctl, setpoint - es[E_FNMEAS], cp, dt)"
    assert text.count(old) == 1
    ticks.write_text(text.replace(old, "pi_step(ctl, setpoint - lowpass[LP_OUT], cp, dt)"))
    assert changed(copy) == ["engine/ticks.py", "instrument/assembly.py", "instrument/lowpass.py"]

    res, cli, eng = json_objects(run(copy, tmp_path, SINE))
    for tau, r in res.items():
        m = r["model"]
        # the margins the linear analysis gives, against the simulated loop's within 10%
        assert r["sim_gain_at_crossover"] == pytest.approx(1.0, rel=0.1), tau
        assert m["phase_margin_deg"] == pytest.approx(r["sim_phase_margin_deg"], rel=0.1), tau
        assert m["gain_margin_dB"] == pytest.approx(r["sim_gain_margin_dB"], rel=0.1), tau
    # the filter moves the margins by more than that tolerance: an analysis that left its state
    # frozen, or read the unfiltered force, would fail the comparison above
    off, on = res["0.0"]["model"], res["0.02"]["model"]
    assert off["phase_margin_deg"] - on["phase_margin_deg"] > 0.2 * off["phase_margin_deg"]
    # the command reports what the analysis gave
    assert cli["phase_margin_deg"] == pytest.approx(on["phase_margin_deg"], rel=1e-9)
    # the real engine: slid half a second, the loop holding the filtered force at its setpoint
    assert eng["sliding_samples"] >= 5000
    assert eng["filtered_mean_N"] == pytest.approx(2e-3, rel=0.02)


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
