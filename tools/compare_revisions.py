"""Two revisions of lfa-sim side by side: the same outputs, and their speed in one process.

    python tools/compare_revisions.py REV [--rounds 40] [--outputs-only | --speed-only]

checks REV out into a temporary git worktree and compares it with the working tree:

* **outputs**: each side runs the same scenes in its own process (a fig6 instrument run with
  noise and the finite loop, its calibration, an ideal-loop run, every trajectory tier at two
  tolerances, true stick, steady sliding and stability over a grid) and the arrays are
  compared: bit for bit, or the largest relative difference;
* **speed**: both packages are loaded into *one* process (as two copies under other names)
  and timed alternately, CPU time, minimum over ``--rounds`` rounds; then again with the load
  order swapped, since the second copy loaded tends to run a few percent slower whatever it
  is (an A/A run shows the size of that).  The ratio reported is the geometric mean of the
  two orders.

Prints the versions of python, numpy, numba and llvmlite and the machine.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CAPTURE = r"""
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
try:  # the folders of 0.2 and later
    from lfa_sim.config import scenes
    from lfa_sim.engine.calibration import calibrate
except ImportError:
    from lfa_sim import scenes
    from lfa_sim.calibration import calibrate
from lfa_sim.engine import linear
from lfa_sim.physics import stability, steady
from lfa_sim.physics.parameters import Parameters
from lfa_sim.trajectory import simulate
res = {}
eng = scenes.load("fig6").engine()
blocks = list(eng.run(6.0))
for k in blocks[0].data:
    res["fig6 " + k] = np.concatenate([b.data[k] for b in blocks])
c = calibrate(scenes.load("fig6").engine())
res["calibration"] = np.array([c.lateral_sensitivity, c.normal_sensitivity, c.cross_nl])
ideal = scenes.from_dict({"loop": {"ideal": True}}, "ideal").engine()
b = list(ideal.run(3.0))
res["ideal loop lateral_force"] = np.concatenate([x.data["lateral_force"] for x in b])
p = Parameters()
for model, rtol in (("reduced", 1e-5), ("reduced", 1e-3), ("full", 1e-6), ("quasistatic", 1e-6)):
    tr = simulate(p, 7.2e-3, 40e-6, 2.0, model=model, rtol=rtol)
    res[f"simulate {model} {rtol:g} F_l"] = tr.lateral_force
    res[f"simulate {model} {rtol:g} z"] = tr.penetration_depth
tr = simulate(Parameters(k_l=7.0), 150e-3, 1e-6, 2.0, model="reduced", rtol=1e-5, start="rest")
res["true stick F_l"] = tr.lateral_force
F = np.geomspace(1e-6, 0.1, 50)[:, None]
V = np.geomspace(1e-7, 1e-3, 40)[None, :]
st = steady.steady_state(p, F, V)
res["steady friction"] = st.friction_force
res["steady dF/dv"] = st.dF_dv
res["hurwitz margin"] = stability.hurwitz_margin(p, F, V)
res["stability boundary"] = stability.stability_boundary(p, V[0])[0]
# the instrument's own linear analysis: the loop's margins and the period map at fig6's sliding
# (the carried vector's order may differ between revisions: compared through what it gives)
L, lin = linear.loop(scenes.load("fig6"))
m = L.margins()
keys = ("crossover_Hz", "phase_margin_deg", "gain_margin_dB", "phase_crossover_Hz", "bandwidth_Hz")
res["loop margins"] = np.array([m[k] for k in keys])
res["period map spectral radius"] = np.array([lin.spectral_radius])
res["period map |eigenvalues|, sorted"] = np.sort(np.abs(lin.eigenvalues))
res["period map channels"] = np.array([lin.channels[k] for k in sorted(lin.channels)])
np.savez(sys.argv[2], **res)
"""


def outputs(base: str, head: str) -> int:
    tmp = tempfile.mkdtemp()
    files = {}
    for tag, src in (("base", base), ("head", head)):
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        env["LFA_SIM_CACHE"] = os.path.join(tmp, f"cache-{tag}")
        files[tag] = os.path.join(tmp, f"{tag}.npz")
        subprocess.run([sys.executable, "-c", CAPTURE, src, files[tag]], check=True, env=env, cwd=tmp)
    a, b = np.load(files["base"]), np.load(files["head"])
    differ = 0
    for k in a.files:
        x, y = a[k], b[k]
        if x.shape == y.shape and np.array_equal(x, y, equal_nan=True):
            print(f"  {k:40s} bit for bit")
            continue
        differ += 1
        if x.shape != y.shape:
            print(f"  {k:40s} DIFFERENT SHAPES {x.shape} {y.shape}")
            continue
        rel = float(np.max(np.abs(x - y) / np.maximum(np.abs(x), 1e-300)))
        # against the array's largest magnitude: what a difference means for values near zero
        # (the map's fastest eigenvalues, a channel crossing zero)
        scale = float(np.max(np.abs(x))) or 1e-300
        of_max = float(np.max(np.abs(x - y))) / scale
        print(f"  {k:40s} largest relative difference {rel:.3g}; {of_max:.3g} of the largest value")
    print(f"{len(a.files) - differ} of {len(a.files)} arrays bit for bit")
    return differ


def _load(src: str, name: str):
    root = tempfile.mkdtemp()
    shutil.copytree(
        os.path.join(src, "lfa_sim"), os.path.join(root, name), ignore=shutil.ignore_patterns("__pycache__")
    )
    sys.path.insert(0, root)
    return importlib.import_module(name)


def _cases(name: str) -> dict:
    try:  # the folders of 0.2 and later
        sc = importlib.import_module(name + ".config.scenes")
    except ImportError:
        sc = importlib.import_module(name + ".scenes")
    tr = importlib.import_module(name + ".trajectory")
    pa = importlib.import_module(name + ".physics.parameters")
    p = pa.Parameters()
    eng = sc.load("fig6").engine()
    eng.warm_up()
    for _ in range(3):
        eng.advance(10000)
    out = {"instrument fig6, 20 000 samples": lambda: eng.advance(20000)}
    for model, rtol in (("reduced", 1e-5), ("reduced", 1e-7), ("full", 1e-5), ("quasistatic", 1e-5)):
        out[f"simulate {model} rtol {rtol:g}, 2 s"] = lambda model=model, rtol=rtol: tr.simulate(
            p, 7.2e-3, 40e-6, 2.0, model=model, rtol=rtol
        )
    ps = pa.Parameters(k_l=7.0)
    out["true stick, 2 s"] = lambda: tr.simulate(
        ps, 150e-3, 1e-6, 2.0, model="reduced", rtol=1e-5, start="rest"
    )
    for f in out.values():
        f()  # compile or load
    return out


def speed(base: str, head: str, rounds: int) -> None:
    os.environ["LFA_SIM_CACHE"] = tempfile.mkdtemp()
    os.environ.pop("NUMBA_CACHE_DIR", None)
    pkgs = {"base 1": _load(base, "lfa_base_1"), "head 1": _load(head, "lfa_head_1")}
    pkgs["head 2"] = _load(head, "lfa_head_2")
    pkgs["base 2"] = _load(base, "lfa_base_2")
    cases = {tag: _cases(pkg.__name__) for tag, pkg in pkgs.items()}
    names = list(cases["base 1"])
    best = {tag: {n: np.inf for n in names} for tag in pkgs}
    for r in range(rounds):
        order = list(pkgs) if r % 2 == 0 else list(reversed(list(pkgs)))
        for n in names:
            for tag in order:
                t = time.process_time()
                cases[tag][n]()
                best[tag][n] = min(best[tag][n], time.process_time() - t)
    head_line = f"{'case':38s} {'base (ms)':>10s} {'head (ms)':>10s} {'head/base':>10s}"
    print(head_line + "  (base loaded first, head loaded first)")
    for n in names:
        r1 = best["head 1"][n] / best["base 1"][n]  # base loaded first
        r2 = best["head 2"][n] / best["base 2"][n]  # head loaded first
        b = min(best["base 1"][n], best["base 2"][n]) * 1e3
        h = min(best["head 1"][n], best["head 2"][n]) * 1e3
        print(f"{n:38s} {b:10.4f} {h:10.4f} {np.sqrt(r1 * r2):10.3f}  ({r1:.3f}, {r2:.3f})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rev", help="the revision to compare the working tree with (e.g. HEAD~3)")
    ap.add_argument("--rounds", type=int, default=40, help="timing rounds (default 40)")
    ap.add_argument("--outputs-only", action="store_true")
    ap.add_argument("--speed-only", action="store_true")
    a = ap.parse_args()
    import llvmlite
    import numba

    print(
        f"python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
        f"llvmlite {llvmlite.__version__}; {platform.machine()}, {os.cpu_count()} cores, "
        f"{platform.processor() or platform.platform()}"
    )
    base = tempfile.mkdtemp()
    subprocess.run(
        ["git", "-C", ROOT, "worktree", "add", "--detach", base, a.rev], check=True, capture_output=True
    )
    try:
        differ = 0
        if not a.speed_only:
            print(f"outputs, {a.rev} against the working tree:")
            differ = outputs(base, ROOT)
        if not a.outputs_only:
            print(f"speed, {a.rev} against the working tree (CPU time, minimum of {a.rounds} rounds):")
            speed(base, ROOT, a.rounds)
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", base], capture_output=True)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
