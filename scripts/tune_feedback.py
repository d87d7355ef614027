#!/usr/bin/env python3
"""Tune the normal-force loop: step responses and the F_n excursion during slip over a grid of PI gains.

For each (P-gain, integral time) it holds the tip in contact and steps the
setpoint up by --step (relative), recording the rise time (10-90%), the
overshoot and the settling time (within 5% of the step). It then slides at
--drive-speed and records the largest |F_n - setpoint| / setpoint. It suggests
the gains with the smallest excursion among those that settle with less than
25% overshoot. Writes STEM.h5 (one row per gain pair) and STEM.png.

With --model SCENE it first asks the instrument's linear model (``lfa-sim loop``
and ``lfa-sim stability-boundary --scene``: the tick loop's one-period map at
steady sliding) for every gain pair: the crossover, the phase and gain margins,
and the lowest normal force at which sliding turns to stick-slip at
--drive-speed, and suggests the fastest pair (highest crossover) with at least
--phase-margin and --gain-margin; then it measures every pair on the instrument
and prints model and measurement side by side.  (The model says nothing of the
F_n excursion during a slip, a large motion outside a linear model: that is
measured.)
"""

from __future__ import annotations

import itertools
import sys

import numpy as np
from _common import Progress, ended, fail, measuring, outputs, parser, plt, run, smooth, write_table
from lfa_driver import LFA, LFAError


def step_response(lfa, rate, fn, step, seconds):
    """Subscribe, step the setpoint, and return the normal force around the step (N)."""
    blocks = []
    stream = lfa.stream()
    blocks.append(next(stream)[0])
    lfa.change("normal_force_setpoint", fn * (1 + step))
    need = int(seconds * rate)
    have = 0
    for blk, gap in stream:
        if gap:
            raise LFAError("HardwareError", "the stream dropped blocks during a step response")
        blocks.append(blk)
        have += blk["channels"]["normal_force"].size
        if have >= need:
            break
    stream.close()
    return np.concatenate([b["channels"]["normal_force"] for b in blocks])


def metrics(f, rate, f0, f1):
    """Rise time (s), overshoot (1) and settling time (s) of a step from f0 to f1."""
    s = smooth(f, max(1, int(rate * 1e-3)))
    frac = (s - f0) / (f1 - f0)
    i10 = np.argmax(frac >= 0.1)
    i90 = np.argmax(frac >= 0.9)
    if frac.max() < 0.9:
        return np.inf, 0.0, np.inf
    rise = (i90 - i10) / rate
    over = max(0.0, float(frac[i10:].max() - 1.0))
    outside = np.nonzero(np.abs(frac[i10:] - 1.0) > 0.05)[0]
    settle = (outside[-1] + 1) / rate if outside.size else 0.0
    if outside.size and outside[-1] >= frac[i10:].size - 1:
        settle = np.inf  # never settled within the record
    return rise, over, settle


def report(rows, predicted, a):
    """Each pair's measurements, and the model's predictions beside them; the model's suggestion."""
    for r in rows:
        model = ""
        m = predicted.get((r[0], r[1]))
        if m:
            b = m["boundary_N"]
            model = (
                f"  | model at {m['model_normal_force_N'] * 1e3:.3g} mN: "
                f"crossover {m['crossover_Hz'] or float('nan'):.3g} Hz, "
                f"phase margin {m['phase_margin_deg'] or float('nan'):.0f} deg, "
                f"gain margin {m['gain_margin_dB'] or float('inf'):.3g} dB, "
                f"noise on true F_n {m['noise_on_true_normal_force_N'] * 1e6:.3g} uN, "
                + (f"stick-slip above {b * 1e3:.3g} mN" if b else "steady up to 0.15 N")
            )
        print(f"gain {r[0]:.2g} m/N, T_i {r[1] * 1e3:.3g} ms: rise {r[2] * 1e3:.3g} ms, "
              f"overshoot {100 * r[3]:.0f}%, settling {r[4] * 1e3:.3g} ms, "
              f"excursion in slip {100 * r[5]:.2f}%{model}")  # fmt: skip
    if not predicted:
        return
    good = [
        (m["crossover_Hz"] or 0.0, k)
        for k, m in predicted.items()
        if (m["phase_margin_deg"] or 0) >= a.phase_margin and (m["gain_margin_dB"] or 1e9) >= a.gain_margin
    ]
    if good:
        _, (gg, tt) = max(good)
        print(f"the model suggests: gain {gg:.3g} m/N, integral time {tt:.3g} s (the fastest pair with "
              f"margins >= {a.phase_margin:g} deg and {a.gain_margin:g} dB)")  # fmt: skip
    else:
        print("the model finds no pair with the margins asked for")


def model_predictions(a) -> dict:
    """``lfa-sim loop`` and ``lfa-sim stability-boundary --scene`` for every gain pair (the
    simulator's command line, so that this script imports nothing of it)."""
    import json
    import subprocess

    out = {}
    for gain, ti in itertools.product(a.gains, a.integral_times):
        sets = ["--set", f"loop.gain={gain!r}", "--set", f"loop.integral_time={ti!r}"]
        args = ["stability-boundary", "--scene", a.model, "--drive-speed", repr(a.drive_speed), *sets]
        b = _lfa_sim([*args, "--json"], subprocess, json)[0]["normal_force_N"]
        # the loop's margins mean something about a stable state: at the load, or below the boundary
        fn = a.normal_force if b is None or a.normal_force < 0.8 * b else 0.8 * b
        op = ["--normal-force", repr(fn), "--drive-speed", repr(a.drive_speed)]
        loop = _lfa_sim(["loop", "--scene", a.model, *sets, *op, "--json"], subprocess, json)
        out[(gain, ti)] = {**loop, "boundary_N": b, "model_normal_force_N": fn}
    return out


def _lfa_sim(args, subprocess, json):
    r = subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError((r.stderr.strip().splitlines() or ["lfa-sim failed"])[-1])
    return json.loads(r.stdout)


def save(a, stem, info, rows, extra=None):
    """The table of the gain pairs measured, and the pair suggested (``extra``: the note's
    additions, e.g. an early end)."""
    g, ti, rise, over, settle, exc = (np.array([r[i] for r in rows]) for i in range(6))
    ok = np.isfinite(settle) & (over < 0.25)
    best = int(np.argmin(np.where(ok, exc, np.inf))) if ok.any() else None
    cols = {"gain": g, "integral_time": ti, "rise_time": rise, "overshoot": over, "settling_time": settle,
            "normal_force_excursion": exc}  # fmt: skip
    units = {"gain": "m/N", "integral_time": "s", "rise_time": "s", "overshoot": "1", "settling_time": "s",
             "normal_force_excursion": "1"}  # fmt: skip
    suggestion = None if best is None else {"gain": float(g[best]), "integral_time": float(ti[best])}
    write_table(f"{stem}.h5", cols, units, info, "normal-force loop tuning", "normal_force_excursion", "gain",
                extra={"suggested": suggestion, "step": a.step, **(extra or {})})  # fmt: skip
    return g, ti, exc, suggestion


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--gains", type=float, nargs="+", default=[2.5e-5, 5e-5, 1e-4], help="P-gains (m/N)")
    p.add_argument("--integral-times", type=float, nargs="+", default=[1e-3, 2e-3, 4e-3], help="T_i (s)")
    p.add_argument("--normal-force", type=float, default=7.2e-3, help="F_n setpoint (N)")
    p.add_argument("--step", type=float, default=0.1, help="relative setpoint step (default 0.1)")
    p.add_argument("--step-seconds", type=float, default=1.0, help="s recorded after each step (default 1)")
    p.add_argument("--drive-speed", type=float, default=28e-6, help="v_s for the slip excursion (m/s)")
    p.add_argument("--settle", type=float, default=8.0, help="s of sliding before the excursion record")
    p.add_argument("--seconds", type=float, default=6.0, help="s of the excursion record")
    p.add_argument("--model", metavar="SCENE", default=None,
                   help="the scene the instrument runs, for the model's predictions (e.g. fig6)")  # fmt: skip
    p.add_argument("--phase-margin", type=float, default=45.0, help="--model: least phase margin (deg)")
    p.add_argument("--gain-margin", type=float, default=6.0, help="--model: least gain margin (dB)")
    a = p.parse_args(argv)
    stem = outputs(a.out or "tune_feedback", a.overwrite)
    predicted = {}
    if a.model:
        try:
            predicted = model_predictions(a)
        except RuntimeError as exc:
            return fail(str(exc))
    rows = []
    traces = {}

    def keep(why):
        if not rows:
            return ""
        save(a, stem, info, rows, ended(why))
        pairs = len(a.gains) * len(a.integral_times)
        return f"{len(rows)} of {pairs} gain pairs kept in {stem}.h5 (marked incomplete)"

    try:
        with LFA(a.endpoint, timeout=a.timeout) as lfa:
            info = lfa.identify()
            rate = info["sample_rate"]
            pairs = list(itertools.product(a.gains, a.integral_times))
            bar = Progress(len(pairs), "gains", a.quiet)
            with measuring(lfa, a.stay, keep=keep):
                if lfa.read("state") == "idle":
                    lfa.do("home_stage")  # a full travel ahead
                lfa.approach(normal_force=a.normal_force)
                for gain, ti in pairs:
                    lfa.change("normal_force_setpoint", a.normal_force)
                    lfa.change("loop_gain", gain)
                    lfa.change("loop_integral_time", ti)
                    lfa.acquire(seconds=0.5)
                    f = step_response(lfa, rate, a.normal_force, a.step, a.step_seconds)
                    rise, over, settle = metrics(f, rate, a.normal_force, a.normal_force * (1 + a.step))
                    traces[(gain, ti)] = f
                    lfa.change("normal_force_setpoint", a.normal_force)
                    lfa.set_drive_speed(a.drive_speed)
                    lfa.start()
                    lfa.acquire(seconds=a.settle)
                    d = lfa.acquire(seconds=a.seconds)
                    lfa.stop()
                    exc = float(np.max(np.abs(d["normal_force"] - a.normal_force)) / a.normal_force)
                    rows.append((gain, ti, rise, over, settle, exc))
                    bar.update()
            bar.close()
    except LFAError as exc:
        return fail(str(exc))
    g, ti, exc, suggestion = save(a, stem, info, rows)
    pl = plt()
    fig, ax = pl.subplots(1, 2, figsize=(11, 4), dpi=110)
    for (gg, tt), f in traces.items():
        t = np.arange(f.size) / rate * 1e3
        ax[0].plot(t, f * 1e3, lw=0.6, label=f"{gg:.2g} m/N, {tt * 1e3:.2g} ms")
    ax[0].set_xlabel("time from the step's block (ms)")
    ax[0].set_ylabel("measured $F_n$ (mN)")
    ax[0].legend(fontsize=6)
    sc = ax[1].scatter(g, ti * 1e3, c=exc * 100, s=120, cmap="viridis")
    fig.colorbar(sc, ax=ax[1], label="F_n excursion during slip (%)")
    if suggestion is not None:
        gg, tt = suggestion["gain"], suggestion["integral_time"]
        ax[1].scatter([gg], [tt * 1e3], marker="x", color="r", s=150, label="suggested")
        ax[1].legend(fontsize=8)
    ax[1].set_xscale("log")
    ax[1].set_yscale("log")
    ax[1].set_xlabel("P-gain (m/N)")
    ax[1].set_ylabel("integral time (ms)")
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    pl.close(fig)
    report(rows, predicted, a)
    if suggestion:
        print(
            f"suggested: gain {suggestion['gain']:.3g} m/N, integral time {suggestion['integral_time']:.3g} s"
        )
    print(f"wrote {stem}.h5 and {stem}.png")
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
