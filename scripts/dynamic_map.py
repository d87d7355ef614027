#!/usr/bin/env python3
"""The Fig. 5 experiment: a map of steady sliding against stick-slip over (v_s, F_n).

For each drive speed the tip lands at the lowest load and slides. The load is
then stepped up through the grid. At each point the script waits for the
transient, records, and classifies from the measured lateral force alone.

The criterion (``lfa_driver.analysis``, the same as ``lfa-sim run``'s): on the
sliding part after its loading transient, smooth F_l over 10 ms and take out
the fitted straight line (the heads' drift). The point is stick-slip when the
peak-to-peak left exceeds 8% of the mean force and thirty times the noise, and
the oscillation is sustained (the second half at least 70% of the first).
Head noise in the loop makes the load, and so the friction, wander by a few
percent at sub-mN loads (8-17 times the noise); stick-slip away from the
boundary stands hundreds of times above it. A record too short for the
criterion, or with the lateral head past its peak, is undetermined (a cross).

The instrument's feedback loop has a finite bandwidth (a few Hz with the
default gains): the normal spring then gives way as the tip sinks, which
damps the instability. The measured boundary lies above the model's ideal-
loop one where stick-slip is fast (up to about 2.5x in F_n at 28 um/s on the
default loop); a faster loop brings them together.

Writes STEM.h5 (NeXus) and STEM.png. Open and closed circles show steady
sliding and stick-slip. The model's linear-stability boundary (Eq. 26, Table I
with the given k_l and R) is drawn over the map.
"""

from __future__ import annotations

import sys

import model
import numpy as np
from _common import (
    Progress,
    classify,
    ended,
    fail,
    log_axis,
    measuring,
    outputs,
    parser,
    plt,
    run,
    write_table,
)
from lfa_driver import LFA, LFAError


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--speeds", type=float, nargs="+", default=[2e-6, 5e-6, 12e-6, 28e-6],
                   help="drive speeds in m/s")  # fmt: skip
    p.add_argument("--forces", type=float, nargs="+", default=[0.4e-3, 0.8e-3, 2.5e-3, 5e-3],
                   help="normal forces in N, ascending")  # fmt: skip
    p.add_argument(
        "--settle",
        type=float,
        default=15.0,
        help="s of sliding before each record, at least 60 um / v_s (default 15)",
    )
    p.add_argument("--seconds", type=float, default=10.0,
                   help="s recorded per point, at least 120 um / v_s (default 10)")  # fmt: skip
    p.add_argument("--k-l", type=float, default=137.0, help="k_l of the model's boundary (N/m)")
    p.add_argument("--R", type=float, default=4e-6, help="R of the model's boundary (m)")
    p.add_argument(
        "--offline", metavar="SCENE", default=None,
        help="no instrument: run every point as an independent simulated run of SCENE through "
        "`lfa-sim sweep` (dask workers; --workers), as long as the instrument's settling and record "
        "at its speed",
    )  # fmt: skip
    p.add_argument("--workers", type=int, default=None, help="--offline: dask workers (default: the cores)")
    a = p.parse_args(argv)
    stem = outputs(a.out or "dynamic_map", a.overwrite)
    forces = sorted(a.forces)
    if a.offline:
        try:
            grid, info = offline(a, forces)
        except RuntimeError as exc:
            return fail(str(exc))
        return draw(a, stem, grid, info)
    grid = []

    def keep(why):
        if not grid:
            return ""
        draw(a, stem, grid, info, ended(why), quiet=True)
        return f"{len(grid)} of {len(a.speeds) * len(forces)} points kept in {stem}.h5 (marked incomplete)"

    try:
        with LFA(a.endpoint, timeout=a.timeout) as lfa:
            info = lfa.identify()
            rate = info["sample_rate"]
            bar = Progress(len(a.speeds) * len(forces), "map", a.quiet)
            with measuring(lfa, a.stay, keep=keep):
                if lfa.read("state") == "idle":
                    lfa.do("home_stage")  # a full travel ahead
                for vs in a.speeds:
                    lfa.approach(normal_force=forces[0])
                    lfa.set_drive_speed(vs)
                    lfa.start()
                    settle, record = durations(vs, a.settle, a.seconds)
                    for fn in forces:
                        lfa.change("normal_force_setpoint", fn)
                        lfa.acquire(seconds=settle)
                        d = lfa.acquire(seconds=record)
                        regime, period = classify(d, rate)
                        grid.append((vs, fn, regime == "stick-slip", period or 0.0, regime == "undetermined"))
                        bar.update()
                    lfa.stop()
                    lfa.retract()
                    lfa.do("home_stage")
            bar.close()
    except LFAError as exc:
        return fail(str(exc))
    return draw(a, stem, grid, info)


def durations(vs: float, settle: float, seconds: float) -> tuple[float, float]:
    """``(settle, record)`` (s) at drive speed ``vs``, for the instrument and the offline map
    alike: a stick-slip cycle takes about (tens of um of spring) / v_s, so the settling covers
    60 um of stage travel and the record 120 um, at least ``settle`` and ``seconds``."""
    return max(settle, 60e-6 / vs), max(seconds, 120e-6 / vs)


def offline(a, forces):
    """The map from ``lfa-sim sweep`` (one simulated instrument run per point, on dask workers),
    read back from its netCDF-4 file with h5py: the same grid as on the instrument."""
    import json
    import os
    import subprocess
    import tempfile

    import h5py

    regimes, periods, runs = {}, {}, []
    with tempfile.TemporaryDirectory() as tmp:
        # one sweep per speed, each point as long as the instrument's at that speed
        for i, vs in enumerate(a.speeds):
            out = os.path.join(tmp, f"sweep{i}.nc")
            settle, record = durations(vs, a.settle, a.seconds)
            loads = "operating.normal_force=" + ",".join(map(repr, forces))
            cmd = [
                sys.executable,
                "-m",
                "lfa_sim.cli",
                "sweep",
                a.offline,
                "--grid",
                f"operating.drive_speed={vs!r}",
            ]
            cmd += ["--grid", loads, "--duration", repr(settle + record)]
            cmd += ["--measure", "regime,period_s", "--out", out, "--json"]
            if a.workers:
                cmd += ["--workers", str(a.workers)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(
                    r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "lfa-sim sweep failed"
                )
            with h5py.File(out, "r") as f:
                regimes[vs] = f["regime"].asstr()[()][0]  # the one speed's row
                periods[vs] = f["period_s"][()][0]
            runs.append(json.loads(r.stdout))
    info = {"offline": a.offline, "sweeps": runs}
    grid = []
    for vs in a.speeds:
        for j, fn in enumerate(forces):
            reg = str(regimes[vs][j])
            per = float(periods[vs][j]) if np.isfinite(periods[vs][j]) else 0.0
            grid.append((vs, fn, reg == "stick-slip", per, reg != "stick-slip" and reg != "steady"))
    return grid, info


def draw(a, stem, grid, info, extra=None, quiet=False):
    """The map's file, picture and summary line (``extra``: the note's additions)."""
    vs, fn, slip, period, unknown = (np.array([g[i] for g in grid]) for i in range(5))
    params = dict(model.TABLE1, k_l=a.k_l, R=a.R)
    fb = [model.boundary(params, v) for v in vs]
    predicted = np.array([b is not None and f > b for f, b in zip(fn, fb)])
    cols = {"drive_speed": vs, "normal_force": fn, "stick_slip": slip.astype(np.uint8), "period": period,
            "model_unstable": predicted.astype(np.uint8)}  # fmt: skip
    units = {
        "drive_speed": "m/s",
        "normal_force": "N",
        "stick_slip": "1",
        "period": "s",
        "model_unstable": "1",
    }
    known = ~unknown
    agree = float(np.mean(slip[known] == predicted[known])) if known.any() else float("nan")
    write_table(f"{stem}.h5", cols, units, info, "Fig. 5: dynamic map", "stick_slip", "drive_speed",
                extra={"agreement": agree, "k_l": a.k_l, "R": a.R, **(extra or {})})  # fmt: skip
    pl = plt()
    fig, ax = pl.subplots(figsize=(6, 4.5), dpi=110)
    steady = known & ~slip
    ax.scatter(vs[steady] * 1e6, fn[steady] * 1e3, facecolors="none", edgecolors="k", label="steady sliding")
    ax.scatter(vs[slip] * 1e6, fn[slip] * 1e3, color="k", label="stick-slip")
    if unknown.any():
        ax.scatter(vs[unknown] * 1e6, fn[unknown] * 1e3, marker="x", color="0.5", label="undetermined")
    fine = np.geomspace(min(vs) * 0.8, max(vs) * 1.25, 80)
    line = [model.boundary(params, v) for v in fine]
    ax.plot(
        fine * 1e6, [np.nan if b is None else b * 1e3 for b in line], "r-", label="linear stability, Eq. (26)"
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    log_axis(ax.xaxis)
    log_axis(ax.yaxis)
    ax.set_xlabel("drive speed $v_s$ (µm/s)")
    ax.set_ylabel("normal force $F_n$ (mN)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    pl.close(fig)
    if quiet:
        return 0
    und = f", {int(unknown.sum())} undetermined" if unknown.any() else ""
    n = len(grid)
    print(f"{n} points, {int(slip.sum())} stick-slip{und}; agreement with Eq. (26): {100 * agree:.0f}%")
    print(f"wrote {stem}.h5 and {stem}.png")
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
