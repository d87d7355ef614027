#!/usr/bin/env python3
"""Calibrate the heads in situ and the cross-coupling at F_n = 0, on a rigid reference sample.

1. Normal head: lands on the reference with a small load, then drives the
   piezo directly through a ramp. On a rigid sample the normal deflection
   follows the piezo one to one, so the slope of the normal head's voltage
   against the piezo extension is its sensitivity.
2. Lateral head: still pressed, the stage pushes the tip against the
   reference's lateral stop. The slope of the lateral head's voltage against
   the stage position is its sensitivity.
3. Cross-coupling: lifted off (F_n = 0), the stage deflects the lateral
   springs 60 um further. The normal deflection against the lateral one
   is c_nl / c_l. Both deflections are read through the S-curve
   V = S d exp(-d^2 / 2w^2), with the heads' peak deflection w from their
   data sheet (--head-peak).

Writes STEM.json (the calibration, which `do load_calibration` accepts; with
--apply the script loads it), STEM.h5 and STEM.png (the three fits).
On a real instrument, mount the reference when asked. The simulator swaps it
in by itself (sim.reference_sample).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
from _common import Progress, fail, measuring, outputs, parser, plt, run, write_table
from lfa_driver import LFA, LFAError


def deflection(v, s, w):
    """Invert V = S d exp(-d^2/2w^2) on its monotonic branch (Newton from the linear guess)."""
    d = np.asarray(v, dtype=float) / s
    for _ in range(30):
        e = np.exp(-0.5 * (d / w) ** 2)
        f = s * d * e - v
        df = s * e * (1 - (d / w) ** 2)
        d = d - f / df
    return d


def record(lfa, seconds):
    return lfa.acquire(seconds=seconds)


def push(lfa, speed, distance):
    """Drive the stage at ``speed`` (m/s) until it has moved ``distance`` (m), recording all
    the way; then stop it.

    By position, not by time: the instrument's clock and the script's need not agree.
    """
    parts = []
    lfa.change("drive_speed", speed)
    start = None
    while True:
        d = record(lfa, 0.05)
        parts.append(d)
        x = d["stage_position"]
        start = x[0] if start is None else start
        if abs(x[-1] - start) >= distance:
            break
    lfa.change("drive_speed", 0.0)
    return {
        k: np.concatenate([p[k] for p in parts]) for k in ("stage_position", "lateral_head", "normal_head")
    }


def _film_back(lfa, info) -> str:
    """Ended early: the film back under the tip (the simulator's reference sample off)."""
    if info.get("simulated") and lfa.read("state") == "idle":
        lfa.do("sim.reference_sample", on=False)
        return "the film is back under the tip"
    return ""


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--head-peak", type=float, default=120e-6, help="the heads' S-curve peak w (m)")
    p.add_argument("--load", type=float, default=1e-3, help="F_n of the landing on the reference (N)")
    p.add_argument("--apply", action="store_true", help="load the calibration into the instrument")
    a = p.parse_args(argv)
    stem = outputs(a.out or "calibration", a.overwrite, (".json", ".h5", ".png"))
    try:
        with LFA(a.endpoint, timeout=a.timeout) as lfa:
            info = lfa.identify()
            bar = Progress(3, "calibrating", a.quiet)
            with measuring(lfa, a.stay, keep=lambda why: _film_back(lfa, info)):
                if lfa.read("state") != "idle":
                    lfa.retract()
                if info.get("simulated"):
                    lfa.do("sim.reference_sample", on=True)
                else:
                    input("Mount the rigid reference sample with its lateral stop, then press Enter: ")
                lfa.change("drive_speed", 0.0)
                lfa.approach(normal_force=a.load)
                e0 = lfa.read("piezo_extension")
                # 1. the normal head against a piezo ramp (pressed on the reference)
                ext, vn = [], []
                for i in range(40):
                    lfa.do("move_piezo", extension=e0 + 6e-6 * i / 39)
                    d = record(lfa, 0.05)
                    ext.append(d["piezo_extension"])
                    vn.append(d["normal_head"])
                ext, vn = np.concatenate(ext), np.concatenate(vn)
                fit_n = np.polyfit(ext, vn, 1)
                s_n = float(fit_n[0])
                bar.update()
                # 2. the lateral head against the stage, pushed against the stop by 10 um
                d = push(lfa, 5e-6, 10e-6)
                xs, vl = d["stage_position"], d["lateral_head"]
                fit_l = np.polyfit(xs, vl, 1)
                s_l = float(fit_l[0])
                bar.update()
                # 3. cross-coupling at F_n = 0: lifted off, the springs deflected 60 um further
                # (a 200 nm normal signal at c_nl/c_l = 0.0035, against a few nm of head drift)
                lfa.do("move_piezo", extension=e0 - 5e-6)
                record(lfa, 0.1)
                d = push(lfa, 15e-6, 60e-6)
                dl = deflection(d["lateral_head"], s_l, a.head_peak)
                dn = deflection(d["normal_head"], s_n, a.head_peak)
                fit_c = np.polyfit(dl, dn, 1)
                cross = float(fit_c[0])
                bar.update()
                lfa.retract()
                if info.get("simulated"):
                    lfa.do("sim.reference_sample", on=False)
                cal = {"lateral_sensitivity": s_l, "normal_sensitivity": s_n, "cross_nl": cross}
                if a.apply:
                    lfa.do("load_calibration", **cal)
            bar.close()
    except LFAError as exc:
        return fail(str(exc))
    with open(f"{stem}.json", "w") as fh:
        json.dump(
            {**cal, "units": {"lateral_sensitivity": "V/m", "normal_sensitivity": "V/m", "cross_nl": "1"}},
            fh,
            indent=2,
        )
    cols = {"quantity": np.array([0, 1, 2]), "value": np.array([s_l, s_n, cross])}
    extra = {"calibration": cal, "order": ["lateral_sensitivity V/m", "normal_sensitivity V/m", "cross_nl"]}
    write_table(f"{stem}.h5", cols, {"quantity": "1", "value": "1"}, info, "calibration", "value", "quantity",
                extra=extra)  # fmt: skip
    pl = plt()
    fig, ax = pl.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    for axis, x, y, fit, sx, sy in ((ax[0], ext, vn, fit_n, 1e6, 1.0), (ax[1], xs, vl, fit_l, 1e6, 1.0),
                                    (ax[2], dl, dn, fit_c, 1e6, 1e9)):  # fmt: skip
        axis.plot(x * sx, y * sy, ",", color="0.4", label="measured")
        span = np.array([x.min(), x.max()])
        axis.plot(span * sx, np.polyval(fit, span) * sy, "r-", lw=1.2, label="straight-line fit")
        axis.legend(fontsize=7)
    ax[0].set_xlabel("piezo extension (µm)")
    ax[0].set_ylabel("normal head (V)")
    ax[0].set_title(f"S_n = {s_n * 1e-6:.4g} V/µm", fontsize=9)
    ax[1].set_xlabel("stage position (µm)")
    ax[1].set_ylabel("lateral head (V)")
    ax[1].set_title(f"S_l = {s_l * 1e-6:.4g} V/µm", fontsize=9)
    ax[2].set_xlabel("lateral deflection (µm)")
    ax[2].set_ylabel("normal deflection (nm)")
    ax[2].set_title(f"c_nl/c_l = {cross:.4g} at F_n = 0", fontsize=9)
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    pl.close(fig)
    print(f"lateral sensitivity {s_l * 1e-6:.5g} V/um, normal sensitivity {s_n * 1e-6:.5g} V/um, "
          f"cross-coupling c_nl/c_l {cross:.4g}" + (" (loaded)" if a.apply else ""))  # fmt: skip
    print(f"wrote {stem}.json, {stem}.h5 and {stem}.png")
    return 0 if math.isfinite(cross) else 2


if __name__ == "__main__":
    sys.exit(run(main))
