#!/usr/bin/env python3
"""Regenerate every figure the README and the manual show, into docs/figures/.

    python tools/docs_figures.py [--only NAME ...] [--list]

Each figure is made by the command that a reader would run, listed once in :data:`FIGURES`; the
benchmark figures are drawn from the JSON in docs/benchmarks/ (rerun a bench to renew it), so that
this takes a few minutes and simulates nothing a bench measures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "figures"
PAPER = ("fig7", "fig8a", "fig8b", "fig8c", "fig8d", "fig9", "fig10")


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "lfa_sim.cli", *args]


def _work_precision(path: Path) -> None:
    from lfa_sim.bench import workprecision

    workprecision.plot(json.loads((ROOT / "docs/benchmarks/work-precision.json").read_text()), str(path))


#: figure file -> the command that makes it (a list for a subprocess, or a function of the path)
FIGURES = {
    **{f"{name}.png": _cli("figures", "--only", name, "--out", str(OUT)) for name in PAPER},
    "instrument-fig6.png": _cli("run", "fig6", "--duration", "20", "--out", str(OUT / "instrument-fig6.png")),
    "loop-bode.png": _cli(
        "loop", "--scene", "fig6", "--normal-force", "1e-3", "--out", str(OUT / "loop-bode.png")
    ),
    "instrument-boundary.png": [
        sys.executable,
        str(ROOT / "tools/validate_instrument_boundary.py"),
        "--plot-only",
        "--json",
        str(ROOT / "docs/benchmarks/instrument-boundary.json"),
        "--png",
        str(OUT / "instrument-boundary.png"),
    ],
    "work-precision.png": _work_precision,
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="+", metavar="NAME", help="these figures only (file names)")
    p.add_argument("--list", action="store_true", help="print the figures and their commands")
    a = p.parse_args(argv)
    names = a.only or list(FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        p.error(f"--only: {', '.join(unknown)}: expected figures among {', '.join(FIGURES)}")
    for name in names:
        how = FIGURES[name]
        if a.list:
            print(f"{name}: {' '.join(how[1:]) if isinstance(how, list) else how.__doc__ or how.__name__}")
            continue
        print(f"{name} ...", flush=True)
        if callable(how):
            how(OUT / name)
        else:
            r = subprocess.run(how, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if r.returncode != 0:
                print(f"error: {name}: {r.stderr.strip()}", file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
