"""docs/EXTENDING.md followed on a copy of the package: a toy friction law (2 files) and a toy
instrument component (3 files), each then working end to end with nothing else changed."""

import json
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
    """The files of the copy that differ from the package (or are new)."""
    out = []
    for path in sorted(copy.rglob("*.py")):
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


def test_a_speed_only_law_takes_two_files(tmp_path):
    copy = copy_package(tmp_path)
    material, params = copy / "physics" / "material.py", copy / "physics" / "parameters.py"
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
    edit(
        material,
        "    if law == BINGHAM:\n        return visc\n",
        "    if law == TANH:\n        c = math.cosh(v / p[I_TS])\n"
        "        return p[I_SIGMA0] / (p[I_TS] * c * c) + visc\n",
        before=True,
    )
    edit(
        material,
        "@dataclass(frozen=True)\nclass Law:",
        "def _tanh_stress(p, v):\n    return p.sigma0 * np.tanh(v / p.tanh_speed) + p.eta * v / p.L\n\n\n"
        "def _tanh_slope(p, v):\n    return p.sigma0 / (p.tanh_speed * np.cosh(v / p.tanh_speed) ** 2)"
        " + p.eta / p.L\n\n\n",
        before=True,
    )
    edit(
        material,
        '    "arctan": Law("arctan", ARCTAN, "arctan", True, _arctan_stress, _arctan_slope),\n',
        '    "tanh": Law("tanh", TANH, "tanh", False, _tanh_stress, _tanh_slope),\n',
    )
    assert changed(copy) == ["physics/material.py", "physics/parameters.py"]

    out = run(
        copy,
        tmp_path,
        """
import json
from lfa_sim.cli import main
from lfa_sim import scenes
main(["steady", "--set", "law=tanh", "--set", "tanh_speed=1e-3", "--json"])
tr = __import__("lfa_sim.trajectory", fromlist=["simulate"]).simulate(
    lfa_sim.schema.model_parameters({"law": "tanh", "tanh_speed": 1e-3}), 7.2e-3, 28e-6, 2.0, model="reduced"
)
print(json.dumps({"last_lateral_force": float(tr.lateral_force[-1]), "law": tr.plan.law}))
sc = scenes.from_dict({"contact": {"law": "tanh", "tanh_speed": 1e-3}})
print(json.dumps({"scene_law": sc.contact.law, "ticks": sc.engine().advance(10).n}))
""",
    )
    st, sim, scene = json_objects(out)
    # the paper's steady state, computed here from Eqs. (22) and (27) with the tanh stress
    s0, eta, L, R, c, fn, vs = 70e6, 20e6, 1e-6, 4e-6, 1.0, 7.2e-3, 28e-6
    z0 = 0.5 * np.pi**2 * s0**2 * R / (4 * 4e9**2)
    z = (fn / (2 * np.pi * R) + z0 * eta * vs / L) / (s0 + eta * vs / L)
    area = 4 / 3 * np.sqrt(2 * R) * z**1.5 + c * 2 * np.pi * R * z
    expected = (s0 * np.tanh(vs / 1e-3) + eta * vs / L) * area
    assert st["friction_force_N"] == pytest.approx(expected, rel=1e-12)
    assert st["stable"] is True
    assert sim["law"] == "tanh"
    # started 1% off steady sliding, it has settled onto it (stable: decays 1e-2 -> below 1e-4)
    assert sim["last_lateral_force"] == pytest.approx(expected, rel=1e-4)
    assert scene == {"scene_law": "tanh", "ticks": 10}


DRIFT = '''"""A toy component: the stage's reading drifts at a constant speed (thermal drift)."""

from dataclasses import dataclass

import numpy as np

from ..quantity import quantity
from ._jit import kernel

D_POSITION = 0  # state: the drift so far (m)
N_DRIFT = 1
DRIFT_STEP = 0  # settings: the drift per sample period (m)
N_DRIFT_SETTINGS = 1


@dataclass(frozen=True)
class Drift:
    speed: float = quantity(0.0, "m/s", -1e-5, 1e-5, "drift of the stage's reading")

    def pack(self, dt):
        out = np.empty(N_DRIFT_SETTINGS)
        out[DRIFT_STEP] = self.speed * dt
        return out

    def new_state(self):
        return np.zeros(N_DRIFT)


@kernel
def drift_step(state, settings):
    state[D_POSITION] += settings[DRIFT_STEP]
    return state[D_POSITION]
'''


def test_an_instrument_component_takes_three_files(tmp_path):
    copy = copy_package(tmp_path)
    (copy / "instrument" / "drift.py").write_text(DRIFT)
    assembly, ticks = copy / "instrument" / "assembly.py", copy / "engine" / "ticks.py"
    edit(assembly, "from .daq import Acquisition\n", "from .drift import Drift\n")
    edit(assembly, "    approach: Approach = field(default_factory=Approach)\n",
         "    drift: Drift = field(default_factory=Drift)\n")  # fmt: skip
    edit(ticks, "from ..instrument.piezo import piezo_step\n", "from ..instrument.drift import drift_step\n")
    edit(ticks, '"y es md pz ctl stg filt', " drift")
    edit(ticks, '"k hv kn dq pv cp sp st atol', " drift_settings")
    edit(ticks, "    y, es, md, pz, ctl, stg, filt,", " drift,")
    edit(ticks, "    k, hv, kn, dq, pv, cp, sp, st, atol,", " drift_settings,")
    edit(ticks, "        out[i, CH_STAGE_POSITION] = stg[S_POSITION]", " + drift_step(drift, drift_settings)")
    assert changed(copy) == ["engine/ticks.py", "instrument/assembly.py", "instrument/drift.py"]

    out = run(
        copy,
        tmp_path,
        """
import json
from lfa_sim import scenes, schema
base = scenes.load("table1")
a = base.engine().advance(10000).data["stage_position"]
sc = scenes.with_overrides(base, ["drift.speed=2e-6"])
b = sc.engine().advance(10000).data["stage_position"]
print(json.dumps({"difference": float(b[-1] - a[-1]), "units": schema.units_of("drift.speed"),
                  "in_scene": sc.as_dict()["drift"]}))
""",
    )
    res = json.loads(out)
    assert res["difference"] == pytest.approx(2e-6 * 1.0, rel=1e-9)  # 1 s of drift at 2 um/s
    assert res["units"] == "m/s" and res["in_scene"] == {"speed": 2e-6}
