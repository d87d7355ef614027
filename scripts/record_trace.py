#!/usr/bin/env python3
"""The Fig. 6 experiment: 10 kHz stick-slip at 7.2 mN and 28 um/s.

Lands the tip under the feedback loop, starts the stage, lets the transient
pass, records F_l(t) and the depth z(t) (piezo extension less the normal
deflection), and writes STEM.h5 (NeXus) and STEM.png: F_l(t), z(t) and F_l
against z, the limit cycle.
"""

from __future__ import annotations

import sys

import numpy as np
from _common import (
    Progress,
    TraceFile,
    classify,
    fail,
    measuring,
    outputs,
    parser,
    plt,
    reason,
    record_into,
    run,
)
from lfa_driver import LFA, LFAError


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--normal-force", type=float, default=7.2e-3, help="F_n setpoint in N (default 7.2e-3)")
    p.add_argument("--drive-speed", type=float, default=28e-6, help="v_s in m/s (default 28e-6)")
    p.add_argument("--settle", type=float, default=10.0, help="s of sliding before recording (default 10)")
    p.add_argument("--seconds", type=float, default=10.0, help="s recorded (default 10)")
    a = p.parse_args(argv)
    for name in ("normal_force", "settle", "seconds"):
        if not getattr(a, name) > 0:
            return fail(f"--{name.replace('_', '-')} = {getattr(a, name)}: expected a number > 0")
    stem = outputs(a.out or "fig6_trace", a.overwrite)
    title = f"Fig. 6: F_n = {a.normal_force:g} N, v_s = {a.drive_speed:g} m/s"
    traces: list = []  # the file, once recording began

    def keep(why):
        if not traces:
            return ""
        traces[0].close(why=reason(why)[0])
        return f"{traces[0].samples} samples kept in {stem}.h5 (marked incomplete)"

    try:
        with LFA(a.endpoint, timeout=a.timeout) as lfa:
            info = lfa.identify()
            with measuring(lfa, a.stay, keep=keep):
                if lfa.read("state") == "idle":
                    lfa.do("home_stage")  # a full travel ahead
                bar = Progress(3 + int(np.ceil(a.seconds)), "fig6", a.quiet)
                lfa.approach(normal_force=a.normal_force)
                bar.update()
                lfa.set_drive_speed(a.drive_speed)
                lfa.start()
                lfa.acquire(seconds=a.settle)
                bar.update()
                traces.append(TraceFile(f"{stem}.h5", info["channels"], info, title))
                data = record_into(traces[0], lfa, a.seconds, bar)
                lfa.stop()
                bar.update()
                bar.close()
    except LFAError as exc:
        return fail(str(exc))
    rate = info["sample_rate"]
    regime, period = classify(data, rate)
    traces[0].close({"regime": regime, "period_s": period})
    pl = plt()
    fig, ax = pl.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    t = data["time"] - data["time"][0]
    ax[0].plot(t, data["lateral_force"] * 1e3, lw=0.5)
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("lateral force $F_l$ (mN)")
    ax[1].plot(t, data["depth"] * 1e6, lw=0.5, color="#c0392b")
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("depth z (µm)")
    ax[2].plot(data["depth"] * 1e6, data["lateral_force"] * 1e3, lw=0.3, color="#27ae60")
    ax[2].set_xlabel("depth z (µm)")
    ax[2].set_ylabel("$F_l$ (mN)")
    fig.suptitle(f"{regime}" + (f", period {period:.3g} s" if period else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    pl.close(fig)
    print(f"{regime}; F_l {np.min(data['lateral_force']):.4g}..{np.max(data['lateral_force']):.4g} N; "
          f"wrote {stem}.h5 and {stem}.png")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
