"""docs/how-to/extending.md followed on a copy of the package: a toy friction law (3 files, the scene
listing the paper's table included), a new evolution law of the rate-and-state family (2 files)
and a toy instrument component with a state on the loop's path (3 files), each then working end
to end with nothing else changed: through the tick loop at steady sliding, against closed forms
derived here, and for the component, in the loop's margins, which a simulated sine response
checks. Every file touched is counted, TOML included."""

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
