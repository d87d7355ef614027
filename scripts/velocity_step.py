#!/usr/bin/env python3
"""Velocity steps while sliding, fitted with a rate-and-state law (a, b, D_c), as friction labs do.

The tip lands at the normal force, slides at the first speed until steady, and the drive
speed is stepped to the second speed and back, ``--repeats`` times, each step from steady
sliding (``--dwell`` after each record). Each step is recorded
from half a second before it and fitted on its own (``rate_state_fit``: the spring-slider
without inertia, driven by the measured stage position, the stiffness fitted with the law)
to the measured friction coefficient F_l / F_n (F_n smoothed over 50 ms, which keeps the
loop's corrections and leaves out most of the head's noise), averaged to 1 kHz.

On a classical rate-and-state contact (the ``rate_state`` scene) the fit recovers the law's
a, b and D_c. On a ploughing contact it says how well a rate-and-state law describes the
ploughing: the residual (rms, and as a fraction of the step's direct effect a ln(v2/v1)) and
the spread of the fitted values over repeated steps tell whether (a, b, D_c) are properties
of the contact or of the step.

A calibration error of the forces scales the measured friction coefficient, and a and b with
it: fit on a calibrated instrument (``lfa-sim`` scenes: [calibration] tolerances). The heads'
white noise averages out; their 1/f noise and drift look like slow friction transients and
set the spread from step to step: repeat the steps and read the spread.

Writes STEM.h5 (NeXus, one row per step, the summary in its note) and STEM.png (data and fit).
"""

from __future__ import annotations

import sys

import numpy as np
import rate_state_fit as rsf
from _common import Progress, ended, fail, measuring, outputs, parser, plt, run, smooth, write_table
from lfa_driver import LFA, LFAError

PRE = 0.5  # s recorded before each step


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--normal-force", type=float, default=5e-3, help="F_n in N (default 5e-3)")
    p.add_argument("--speeds", type=float, nargs=2, default=[1e-6, 1e-5], metavar=("V1", "V2"),
                   help="the drive speeds stepped between, m/s (default 1e-6 1e-5)")  # fmt: skip
    p.add_argument("--repeats", type=int, default=2, help="pairs of steps, up and down (default 2)")
    p.add_argument("--settle", type=float, default=30.0,
                   help="s of sliding at V1 before the first step: the spring's loading and the "
                   "state's evolution (default 30)")  # fmt: skip
    p.add_argument("--after", type=float, default=5.0, help="s recorded after each step (default 5)")
    p.add_argument("--dwell", type=float, default=5.0,
                   help="s of sliding after each record, so that the next step starts from steady "
                   "sliding (default 5)")  # fmt: skip
    p.add_argument("--law", choices=rsf.LAWS, default="aging", help="the law fitted (default aging)")
    p.add_argument("--stiffness", type=float, default=137.0,
                   help="the stiffness's starting value, N/m (default 137: the lateral spring)")  # fmt: skip
    p.add_argument("--fixed-stiffness", action="store_true",
                   help="hold the stiffness at --stiffness instead of fitting it")  # fmt: skip
    p.add_argument("--fit-drift", action="store_true", help="fit a linear drift of the force's zero too")
    a = p.parse_args(argv)
    for name in ("normal_force", "settle", "after", "dwell"):
        if not getattr(a, name) > 0:
            return fail(f"--{name.replace('_', '-')} = {getattr(a, name)}: expected a number > 0")
    v1, v2 = a.speeds
    if not (v1 > 0 and v2 > 0 and v1 != v2):
        return fail(f"--speeds = {v1} {v2}: expected two different speeds > 0 m/s")
    if a.repeats < 1:
        return fail(f"--repeats = {a.repeats}: expected a whole number >= 1")
    stem = outputs(a.out or "velocity_step", a.overwrite)
    records = []

    def keep(why):
        fits = [f for f in fit_all(a, records, rate) if not isinstance(f, str)]
        if not fits:
            return ""
        save(a, stem, info, fits, ended(why))
        return f"{len(fits)} of {2 * a.repeats} steps kept in {stem}.h5 (marked incomplete)"

    try:
        with LFA(a.endpoint, timeout=a.timeout) as lfa:
            info = lfa.identify()
            rate = float(info["sample_rate"])
            bar = Progress(2 * a.repeats, "steps", a.quiet)
            with measuring(lfa, a.stay, keep=keep):
                if lfa.read("state") == "idle":
                    lfa.do("home_stage")  # a full travel ahead
                lfa.approach(normal_force=a.normal_force)
                lfa.set_drive_speed(v1)
                lfa.start()
                lfa.acquire(seconds=a.settle)
                for _ in range(a.repeats):
                    for va, vb in ((v1, v2), (v2, v1)):
                        _, t_now, _ = lfa.read_timed("state")
                        lfa.set_drive_speed(vb)
                        d = lfa.acquire(seconds=PRE + a.after, start=t_now - PRE)
                        records.append((va, vb, d))
                        lfa.acquire(seconds=a.dwell)
                        bar.update()
            bar.close()
    except LFAError as exc:
        return fail(str(exc))
    fits = fit_all(a, records, rate)
    failed = [f for f in fits if isinstance(f, str)]
    if failed:
        return fail(failed[0])
    return report(a, stem, info, fits)


def fit_all(a, records, rate) -> list:
    """Each recorded step fitted (a :class:`rsf.Fit`, its ``flags`` set), or why its fit failed."""
    n_avg = max(1, int(round(rate / 1000.0)))
    fits = []
    for i, (va, vb, d) in enumerate(records):
        t = rsf.decimate(d["time"], n_avg)
        # mu over the normal force smoothed over 50 ms: the loop's slow corrections (a few Hz)
        # stay in, the normal head's noise mostly out
        fn_s = smooth(d["normal_force"], int(0.05 * rate))
        fn = float(np.mean(d["normal_force"]))
        mu = rsf.decimate(d["lateral_force"] / fn_s, n_avg)
        x_lp = rsf.decimate(d["stage_position"], n_avg)
        try:
            step = rsf.Step(t - t[0], mu, x_lp, fn, va, vb)
            fit = rsf.fit_step(step, a.law, a.stiffness, fit_k=not a.fixed_stiffness, drift=a.fit_drift)
        except RuntimeError as exc:
            fits.append(f"step {va:g} -> {vb:g} m/s: {exc}")
            continue
        before = va * (a.settle if i == 0 else a.dwell + a.after)  # slid at va before the step (m)
        fit.flags = flags(fit, before, vb * a.after)
        fits.append(fit)
    return fits


#: a step's fitted values are kept only if each of a, b and D_c is known to this fraction
MAX_RELATIVE_ERROR = 0.5
#: and if the slide saw this many D_c before the step (the state steady) and after it (evolved)
TRAVEL_BEFORE = 5.0  # the state's transient left: exp(-5), under 1%
TRAVEL_AFTER = 3.0  # most of the evolution seen (all but exp(-3), 5%)


def flags(fit, before: float, after: float) -> list[str]:
    """Why a step's fitted values do not describe the contact (empty if they may): a slide
    before the step too short for the state to be steady at the first speed, a record after it
    too short to see the state evolve, or values the record cannot tell apart (the standard
    errors of a, b, D_c from the fit's Jacobian, white residuals assumed: a lower bound under the
    heads' 1/f noise)."""
    out = []
    um = 1e6
    if before < TRAVEL_BEFORE * fit.d_c:
        out.append(
            f"the slide before the step ({before * um:.3g} um) is short against {TRAVEL_BEFORE:g} D_c "
            f"({TRAVEL_BEFORE * fit.d_c * um:.3g} um): the state was not steady (lengthen --settle, --dwell)"
        )
    if after < TRAVEL_AFTER * fit.d_c:
        out.append(
            f"the record after the step ({after * um:.3g} um of slip) is short against {TRAVEL_AFTER:g} D_c "
            f"({TRAVEL_AFTER * fit.d_c * um:.3g} um): lengthen --after"
        )
    for name in ("a", "b", "d_c"):
        value, err = getattr(fit, name), fit.errors.get(name, float("nan"))
        if not (np.isfinite(err) and err <= MAX_RELATIVE_ERROR * abs(value)):
            out.append(f"{name} is not identifiable from this record ({value:.3g} +- {err:.2g})")
    return out


def summary(fits) -> dict:
    """Mean and spread (sample standard deviation) of each fitted value over the steps kept."""
    out = {}
    for name in ("a", "b", "d_c", "k", "residual_rms", "residual_relative"):
        x = np.array([getattr(f, name) for f in fits])
        out[name] = {
            "mean": float(x.mean()) if x.size else None,
            "spread": float(x.std(ddof=1)) if x.size > 1 else 0.0,
        }
    return out


def save(a, stem, info, fits, extra=None) -> dict:
    """The table of the steps (their values, standard errors and whether each was kept) and the
    summary over the steps kept; returns the summary."""
    kept = [f for f in fits if not f.flags]
    s = summary(kept)
    cols = {
        "step": np.arange(1, len(fits) + 1),
        "v_1": [f.v_1 for f in fits],
        "v_2": [f.v_2 for f in fits],
        **{name: [getattr(f, name) for f in fits] for name in ("a", "b", "d_c", "k")},
        **{f"{name}_error": [f.errors[name] for f in fits] for name in ("a", "b", "d_c", "k")},
        "kept": np.array([not f.flags for f in fits], dtype=np.uint8),
        "residual_rms": [f.residual_rms for f in fits],
        "residual_relative": [f.residual_relative for f in fits],
    }
    units = {"step": "1", "v_1": "m/s", "v_2": "m/s", "a": "1", "b": "1", "d_c": "m", "k": "N/m", "kept": "1",
             "residual_rms": "1", "residual_relative": "1"}  # fmt: skip
    units.update({f"{n}_error": units[n] for n in ("a", "b", "d_c", "k")})
    note = {
        "law": a.law,
        "normal_force_N": a.normal_force,
        "summary": s,
        "errors": [f.errors for f in fits],
        "flags": [f.flags for f in fits],
        **(extra or {}),
    }
    title = f"velocity steps fitted with the {a.law} law"
    write_table(f"{stem}.h5", cols, units, info, title, "a", "step", note)
    return s


def report(a, stem, info, fits) -> int:
    s = save(a, stem, info, fits)
    pl = plt()
    fig, axes = pl.subplots(1, 2, figsize=(10, 4), dpi=110, sharey=False)
    for i, f in enumerate(fits):
        ax = axes[0] if f.v_2 > f.v_1 else axes[1]
        ax.plot(f.time, f.mu, ".", ms=1.5, color=f"C{i}", alpha=0.5)
        ax.plot(f.time, f.mu_fit, "--" if f.flags else "-", lw=1.2, color=f"C{i}",
                label=f"step {i + 1}" + (" (not kept)" if f.flags else ""))  # fmt: skip
    for ax, title in zip(axes, ("up", "down")):
        ax.set_xlabel("time from the record's start (s)")
        ax.set_ylabel("friction coefficient F_l / F_n")
        ax.set_title(f"steps {title}: data (dots) and {a.law}-law fit (lines)", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    pl.close(fig)
    print(f"{len(fits)} velocity steps at F_n = {a.normal_force:g} N, fitted with the {a.law} law "
          "(+- the standard errors of the fit)")  # fmt: skip
    for i, f in enumerate(fits):
        e = f.errors
        print(
            f"  step {i + 1}: {f.v_1 * 1e6:g} -> {f.v_2 * 1e6:g} um/s  a {f.a:.5g} +- {e['a']:.2g}  "
            f"b {f.b:.5g} +- {e['b']:.2g}  D_c {f.d_c * 1e6:.4g} +- {e['d_c'] * 1e6:.2g} um  "
            f"k {f.k:.4g} N/m  residual {f.residual_rms:.2g} "
            f"({100 * f.residual_relative:.2g}% of a ln(v2/v1))"
        )
        for why in f.flags:
            print(f"    not kept: {why}")
    kept = sum(not f.flags for f in fits)
    print(f"wrote {stem}.h5 and {stem}.png")
    if not kept:
        print("error: no step gave values that describe the contact (see 'not kept' above)", file=sys.stderr)
        return 3
    spread = "the spread over the steps" if kept > 1 else "one step: repeat it for a spread"
    print(
        f"  over the {kept} steps kept ({spread}): "
        + ", ".join(
            f"{n} = {s[n]['mean'] * sc:.5g} +- {s[n]['spread'] * sc:.2g}{u}"
            for n, sc, u in (("a", 1, ""), ("b", 1, ""), ("d_c", 1e6, " um"), ("k", 1, " N/m"))
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
