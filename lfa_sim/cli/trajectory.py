"""The trajectory commands: ``simulate`` and ``explain``."""

from __future__ import annotations

import os
import subprocess
import time

from ..config import schema
from ..errors import ParameterError
from ..outputs.writers import write_trace
from .common import (
    add_model_set,
    announce_compile,
    emit,
    is_cached,
    model_params,
    operating_help,
    positive,
    scene_help,
)


def _operating_point(args):
    fn = schema.model_value("normal_force", args.normal_force)
    vs = schema.model_value("drive_speed", args.drive_speed)
    return fn, vs


def _plan_lines(pl) -> list[str]:
    lines = [f"model: {pl.model} tier, {pl.law} law (error target {pl.error_target:g})"]
    lines += [f"  because {r}" for r in pl.reasons]
    for effect, err in pl.dropped.items():
        est = "not estimated before the run" if err is None else f"estimated relative error {err:.2g}"
        lines.append(f"  dropped {effect:<40s} {est}")
    return lines


def cmd_explain(args) -> int:
    from ..trajectory import plan

    if args.scene:
        from .. import engine
        from ..config import scenes

        sc = scenes.load(args.scene)
        ip = engine.plan(sc.contact, sc.normal_force, sc.drive_speed, sc.nominal)
        lines = [f"scene {sc.name}: contact model {ip['model']}"]
        lines += [f"  because {r}" for r in ip["reasons"]]
        for effect, err in ip["dropped"].items():
            est = "not estimated before the run" if err is None else f"estimated relative error {err:.2g}"
            lines.append(f"  dropped {effect:<40s} {est}")
        emit(args, {"scene": sc.name, **ip}, "\n".join(lines))
        return 0

    p = model_params(args)
    fn, vs = _operating_point(args)
    duration = positive("--duration", args.duration, "s")
    target = positive("--error-target", args.error_target, "")
    pl = plan(p, fn, vs, duration, target, args.model)
    if args.model == "auto" and pl.model != "quasistatic" and not pl.stable:
        # stick-slip: the inertia error is measured on the run itself
        from ..trajectory import simulate

        pl = simulate(p, fn, vs, duration, model="auto", error_target=target).plan
    payload = {
        "model": pl.model,
        "law": pl.law,
        "error_target": target,
        "dropped": pl.dropped,
        "reasons": pl.reasons,
    }
    emit(args, payload, "\n".join(_plan_lines(pl)))
    return 0


def _compile_aside(p, fn, vs, duration, opts):
    """On a cold kernel cache, a second process compiling the reduced tier's integrators (the
    hybrid and its Radau) while this one compiles DOPRI5; None where that would not help.

    ``model="auto"`` where steady sliding is unstable runs both tiers (the quasistatic
    candidate, then a reduced run to measure it against): their compiles take about 5 s and
    7 s, one after the other.  In two processes they overlap, and the reduced tier's is loaded
    from the cache when this process needs it.  Only with two cores or more, and only when
    neither is compiled yet."""
    import sys

    from ..trajectory import plan

    if opts["model"] != "auto" or (os.cpu_count() or 1) < 2:
        return None
    if is_cached("numerics/dopri.py", "dopri_integrate") or is_cached("numerics/hybrid.py", "reduced_hybrid"):
        return None
    pl = plan(p, fn, vs, duration, opts["error_target"], "auto", opts["sample_rate"])
    if pl.model == "quasistatic" or pl.stable:
        return None  # one tier
    code = (
        "from lfa_sim.physics.parameters import Parameters\n"
        "from lfa_sim.trajectory import simulate\n"
        "simulate(Parameters(), 7.2e-3, 28e-6, 0.001, model='reduced')\n"
    )
    try:
        proc = subprocess.Popen(
            [sys.executable, "-c", code], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
    except OSError:
        return None
    print(
        "lfa-sim: the reduced tier's integrators compile in a second process meanwhile",
        file=sys.stderr,
        flush=True,
    )
    return proc


def cmd_simulate(args) -> int:
    from ..trajectory import analyse, simulate

    p = model_params(args)
    fn, vs = _operating_point(args)
    from ..trajectory.run import MAX_SAMPLES

    rate = positive("--sample-rate", args.sample_rate, "Hz", high=1e7, low=1.0)
    # a trajectory is held whole: at most MAX_SAMPLES samples, at least two
    duration = positive("--duration", args.duration, "s", high=MAX_SAMPLES / rate, low=2.0 / rate)
    target = positive("--error-target", args.error_target, "")
    rtol = None if args.rtol is None else positive("--rtol", args.rtol, "")
    if args.out:
        ext = os.path.splitext(args.out)[1].lower()
        if ext not in (".h5", ".hdf5", ".csv", ".png"):
            raise ParameterError("--out", args.out, "a file name ending in .h5, .csv or .png")
    opts = dict(model=args.model, sample_rate=rate, rtol=rtol, error_target=target, start=args.start)
    aside = _compile_aside(p, fn, vs, duration, opts) if announce_compile("integrators") else None
    # a short run through the same kernels compiles what they need (each tier's integrator is
    # compiled apart, on its first use), so that the time reported for the solve below is the
    # solve's; warm, it takes milliseconds
    tick = time.perf_counter()
    short = min(duration, max(0.01, 2.0 / rate))
    try:
        if aside is not None:
            # DOPRI5 here while the other process compiles the reduced tier; then load it
            simulate(p, fn, vs, short, **{**opts, "model": "quasistatic"})
            try:
                aside.wait(timeout=600)
            except subprocess.TimeoutExpired:
                pass  # compile it here, as without the second process
        simulate(p, fn, vs, short, **opts)
    finally:
        if aside is not None and aside.poll() is None:
            aside.kill()
            aside.wait()
    compile_s = time.perf_counter() - tick
    compile_s = compile_s if compile_s > 0.5 else 0.0
    tr = simulate(p, fn, vs, duration, **opts)
    res = analyse(tr)
    payload = {
        "model": tr.plan.model,
        "law": tr.plan.law,
        **res,
        "energy_residual": tr.energy_residual,
        "solver": tr.stats,
        "solve_seconds": tr.seconds,
        "compile_seconds": compile_s,
        "samples": int(tr.time.size),
        "sample_rate_Hz": rate,
        "warnings": tr.warnings,
    }
    if args.out:
        write_trace(args.out, tr, p, fn, vs, payload)
        payload["out"] = args.out
    per = "-" if res["period_s"] is None else f"{res['period_s']:.6g} s"
    lines = (
        _plan_lines(tr.plan)
        + [
            f"regime: {res['regime']}   period: {per}"
            + (f"\n  why undetermined: {res['regime_why']}" if res["regime_why"] else ""),
            f"  lateral force {res['lateral_force_min_N']:.6g} .. {res['lateral_force_max_N']:.6g} N "
            "(second half)",
            f"  depth         {res['depth_min_m']:.6g} .. {res['depth_max_m']:.6g} m",
            f"  energy balance residual {tr.energy_residual:.2e} (relative to the drive's work)",
            f"  {tr.stats['steps']} steps, rtol {tr.stats['rtol']:g}, {tr.seconds:.3f} s solving"
            + (f" (compiling first took {compile_s:.1f} s)" if compile_s else ""),
        ]
        + [f"  warning: {w}" for w in tr.warnings]
    )
    if args.out:
        lines.append(f"wrote {args.out}")
    emit(args, payload, "\n".join(lines))
    return 0


def register(sub) -> None:
    """The trajectory commands' parsers."""
    for name, func, helptext in (
        ("simulate", cmd_simulate, "integrate a trajectory: stick-slip or steady, limit cycle, energy check"),
        ("explain", cmd_explain, "show which model tier a scene needs and what dropping each effect costs"),
    ):
        x = sub.add_parser(name, help=helptext, description=helptext)
        x.add_argument("--normal-force", default=7.2e-3, metavar="N", help=operating_help("normal_force"))
        x.add_argument("--drive-speed", default=28e-6, metavar="M_S", help=operating_help("drive_speed"))
        x.add_argument("--duration", default="20", metavar="S", help="simulated time in s (default 20)")
        x.add_argument(
            "--model",
            default="auto",
            choices=["auto", "full", "reduced", "quasistatic"],
            help="model tier (default auto: the cheapest within the error target)",
        )
        x.add_argument(
            "--error-target",
            default="1e-4",
            metavar="REL",
            help="relative error the auto model choice must meet (default 1e-4)",
        )
        if name == "explain":
            x.add_argument(
                "--scene",
                default=None,
                help="explain an instrument scene instead (" + scene_help(None) + ")",
            )
        if name == "simulate":
            x.add_argument(
                "--rtol",
                default=None,
                metavar="REL",
                help="integrator tolerance (default: 1e-2 of the error target, at most 1e-6)",
            )
            x.add_argument("--sample-rate", default="10e3", metavar="HZ", help="output rate (default 10e3)")
            x.add_argument(
                "--start",
                default="steady",
                choices=["steady", "rest"],
                help="steady: steady sliding, spring stretched 1%% more; rest: spring "
                "relaxed, tip at rest at the steady depth (default steady)",
            )
            x.add_argument("--out", help="write the trace: .h5, .csv or .png")
        add_model_set(x)
        x.set_defaults(func=func)
