#!/usr/bin/env python3
"""The instrument's predicted stability boundary against simulation, at 5 drive speeds and 3 loop
gains (fig6): the prediction from the linearised one-period map (``lfa-sim stability-boundary
--scene``), the simulated boundary by bisection on F_n with tick-loop runs (the regime judged from
the measured channels over ``--seconds`` of sliding, several cycles).  Writes a JSON table and a
figure (default docs/benchmarks/instrument-boundary.json, docs/figures/instrument-boundary.png).

    python tools/validate_instrument_boundary.py [--seconds 200] [--json FILE] [--png FILE] [--plot-only]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from lfa_sim.config import scenes
from lfa_sim.engine import linear
from lfa_sim.outputs import measure

SPEEDS = (8e-6, 12e-6, 20e-6, 28e-6, 40e-6)
GAINS = (2.5e-5, 5e-5, 2e-4)


def regime(sc, fn, seconds):
    eng = scenes.with_overrides(sc, [f"operating.normal_force={fn!r}"]).engine()
    keep = ("lateral_force", "stage_position", "flags")
    parts = {k: [] for k in keep}
    for b in eng.run(seconds):
        for k in keep:
            parts[k].append(b.data[k])
    return measure.record_regime({k: np.concatenate(v) for k, v in parts.items()}, eng.sample_rate)["regime"]


def simulated_boundary(sc, guess, seconds, steps=5):
    """Bisection in log F_n between a steady and a stick-slip load around ``guess``."""
    lo, hi = 0.7 * guess, 1.4 * guess
    while regime(sc, lo, seconds) == "stick-slip":
        lo /= 1.4
    while regime(sc, hi, seconds) != "stick-slip":
        hi *= 1.4
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        if regime(sc, mid, seconds) == "stick-slip":
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi), hi / lo


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=200.0, help="s of each simulated run (default 200)")
    p.add_argument("--json", default="docs/benchmarks/instrument-boundary.json", help="the result (JSON)")
    p.add_argument("--png", default="docs/figures/instrument-boundary.png", help="the figure")
    p.add_argument("--plot-only", action="store_true", help="draw the figure from --json, simulate nothing")
    a = p.parse_args(argv)
    if a.plot_only:
        with open(a.json) as fh:
            plot(json.load(fh), a.png)
        print(f"wrote {a.png}")
        return 0
    rows = []
    for g in GAINS:
        for v in SPEEDS:
            sets = [f"loop.gain={g!r}", f"operating.drive_speed={v!r}", "stage.travel=0.2"]
            sc = scenes.with_overrides(scenes.load("fig6"), sets)
            tick = time.perf_counter()
            pred = linear.boundary(sc)
            sim, width = simulated_boundary(sc, pred, a.seconds)
            row = {"loop_gain_m_per_N": g, "drive_speed_m_s": v, "predicted_N": pred, "simulated_N": sim}
            rows.append({**row, "bisection_width": width, "difference": pred / sim - 1})
            took = time.perf_counter() - tick
            print(f"gain {g:.3g} m/N, v_s {v * 1e6:4.0f} um/s: predicted {pred * 1e3:.3f} mN, simulated "
                  f"{sim * 1e3:.3f} mN (+-{100 * (math.sqrt(width) - 1):.1f}%), difference "
                  f"{100 * (pred / sim - 1):+.1f}%  ({took:.0f} s)", flush=True)  # fmt: skip
    worst = max(abs(r["difference"]) for r in rows)
    print(f"largest difference: {100 * worst:.1f}% over {len(rows)} points")
    from lfa_sim.bench.machine import environment

    result = {"seconds": a.seconds, "rows": rows, "largest_difference": worst, "environment": environment()}
    with open(a.json, "w") as fh:
        json.dump(result, fh, indent=1)
    plot(result, a.png)
    print(f"wrote {a.json} and {a.png}")
    return 0


def plot(result: dict, path: str) -> None:
    """The predicted boundary (lines) and the simulated one (points) per loop gain, over Eq. (26)'s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, worst = result["rows"], result["largest_difference"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    for k, g in enumerate(GAINS):
        rr = [r for r in rows if r["loop_gain_m_per_N"] == g]
        vs = np.array([r["drive_speed_m_s"] for r in rr]) * 1e6
        ax.plot(
            vs, [r["predicted_N"] * 1e3 for r in rr], "-", color=f"C{k}", label=f"predicted, gain {g:.2g} m/N"
        )
        ax.plot(
            vs, [r["simulated_N"] * 1e3 for r in rr], "o", color=f"C{k}", label=f"simulated, gain {g:.2g} m/N"
        )
    eq26 = [linear_free(v) for v in SPEEDS]
    ax.plot(np.array(SPEEDS) * 1e6, np.array(eq26) * 1e3, "k--", label="Eq. (26), ideal loop")
    ax.set_xscale("log")
    ax.set_xlabel("drive speed $v_s$ (µm/s)")
    ax.set_ylabel("lowest unstable $F_n$ (mN)")
    ax.legend(fontsize=7)
    ax.set_title(f"fig6 instrument: prediction against simulation (largest difference {100 * worst:.1f}%)",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path)


def linear_free(v):
    from lfa_sim.physics import stability

    sc = scenes.load("fig6")
    fb, _ = stability.stability_boundary(sc.contact, [v])
    return float(fb[0])


if __name__ == "__main__":
    sys.exit(main())
