#!/usr/bin/env python3
"""The Fig. 7 experiment: steady-sliding friction force against drive speed, with Eq. (28).

At a normal force where sliding is steady, steps the drive speed over a log
grid; at each speed it waits for the transient, records, and takes the mean
lateral force as the friction force (its standard deviation as the error).
Writes STEM.h5 (NeXus, one row per speed) and STEM.png with Eq. (28) for
Table I drawn over the data.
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


def save(a, stem, info, rows, extra=None):
    """The table of the speeds measured (``extra``: the note's additions, e.g. an early end)."""
    vs, ff, sd, regimes = (np.array([r[i] for r in rows]) for i in range(4))
    eq28 = np.array([model.friction_force(model.TABLE1, a.normal_force, v) for v in vs])
    cols = {"drive_speed": vs, "friction_force": ff, "friction_force_std": sd, "eq28": eq28}
    units = {"drive_speed": "m/s", "friction_force": "N", "friction_force_std": "N", "eq28": "N"}
    extra = {"regimes": list(regimes), "normal_force_N": a.normal_force, **(extra or {})}
    title = "Fig. 7: steady friction force against drive speed"
    write_table(f"{stem}.h5", cols, units, info, title, "friction_force", "drive_speed", extra=extra)
    return vs, ff, sd, eq28


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--normal-force", type=float, default=1e-3, help="F_n in N (default 1e-3: steady sliding)")
    p.add_argument("--speeds", type=float, nargs="+", default=list(np.geomspace(2e-6, 40e-6, 6)),
                   help="drive speeds in m/s (default 6 from 2 to 40 um/s)")  # fmt: skip
    p.add_argument("--settle", type=float, default=8.0, help="s of sliding before each record (default 8)")
    p.add_argument("--seconds", type=float, default=3.0, help="s recorded per speed (default 3)")
    a = p.parse_args(argv)
    stem = outputs(a.out or "friction_curve", a.overwrite)
    rows = []

    def keep(why):
        if not rows:
            return ""
        save(a, stem, info, rows, ended(why))
        return f"{len(rows)} of {len(a.speeds)} speeds kept in {stem}.h5 (marked incomplete)"

    try:
        with LFA(a.endpoint, timeout=a.timeout) as lfa:
            info = lfa.identify()
            with measuring(lfa, a.stay, keep=keep):
                if lfa.read("state") == "idle":
                    lfa.do("home_stage")  # a full travel ahead
                lfa.approach(normal_force=a.normal_force)
                bar = Progress(len(a.speeds), "speeds", a.quiet)
                for vs in a.speeds:
                    lfa.set_drive_speed(vs)
                    if lfa.read("state") != "sliding":
                        lfa.start()
                    lfa.acquire(seconds=a.settle)
                    d = lfa.acquire(seconds=a.seconds)
                    regime, _ = classify(d, info["sample_rate"])
                    rows.append(
                        (vs, float(np.mean(d["lateral_force"])), float(np.std(d["lateral_force"])), regime)
                    )
                    bar.update()
                bar.close()
    except LFAError as exc:
        return fail(str(exc))
    vs, ff, sd, eq28 = save(a, stem, info, rows)
    pl = plt()
    fig, ax = pl.subplots(figsize=(6, 4), dpi=110)
    ax.errorbar(vs * 1e6, ff * 1e3, yerr=sd * 1e3, fmt="o", label="measured (mean, sd)")
    fine = np.geomspace(vs.min(), vs.max(), 100)
    ax.plot(
        fine * 1e6,
        [model.friction_force(model.TABLE1, a.normal_force, v) * 1e3 for v in fine],
        label="Eq. (28), Table I",
    )
    ax.set_xscale("log")
    log_axis(ax.xaxis)
    ax.set_xlabel("drive speed $v_s$ (µm/s)")
    ax.set_ylabel("friction force $F_f$ (mN)")
    ax.set_title(f"F_n = {a.normal_force * 1e3:g} mN", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    pl.close(fig)
    dev = np.max(np.abs(ff / eq28 - 1))
    print(
        f"{len(vs)} speeds; largest deviation from Eq. (28) {100 * dev:.1f}%; wrote {stem}.h5 and {stem}.png"
    )
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
