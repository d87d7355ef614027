"""docs/how-to/extending.md's instrument component, followed on a copy of the package (see
tests/test_recipes.py): a low-pass on the measured normal force, on the loop's path."""

import pytest

from tests.test_recipes import changed, copy_package, edit, json_objects, run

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
