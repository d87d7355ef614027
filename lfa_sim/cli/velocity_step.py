"""The ``velocity-step`` command: velocity steps on a rate-and-state spring-slider."""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from ..config import schema
from ..errors import ParameterError
from .common import (
    add_model_set,
    announce_compile,
    emit,
    model_params,
    scene_of,
)


def cmd_velocity_step(args) -> int:
    """Velocity steps on the rate-and-state spring-slider (a scene's contact or --set)."""
    from ..trajectory.rate_state import MODELS, LoadPoint, velocity_steps

    if args.scene:
        sc = scene_of(argparse.Namespace(scene=args.scene, set=args.set))
        p, fn, k = sc.contact, sc.normal_force, sc.nominal.springs.k_l
    else:
        p = model_params(args)
        fn, k = 5e-3, p.k_l
    if args.normal_force is not None:
        fn = schema.model_value("normal_force", args.normal_force)
    speeds = [schema.model_value("drive_speed", x) for x in _floats(args.speeds, "--speeds")]
    if args.times:
        times = _floats(args.times, "--times")
    else:
        times = [i * args.duration / len(speeds) for i in range(len(speeds))]
    if args.model not in MODELS:
        raise ParameterError("--model", args.model, f"one of {', '.join(MODELS)}")
    load = LoadPoint(tuple(speeds), tuple(times), args.duration, args.rate)
    announce_compile("integrators")
    # loaded (or compiled) apart from the solve, so that the solve's time is the solve's
    tick = time.perf_counter()
    velocity_steps(p, fn, k, LoadPoint(load.speeds[:1], (0.0,), 1e-3, 1e3), args.model, 1e-3)
    load_s = time.perf_counter() - tick
    r = velocity_steps(p, fn, k, load, args.model, args.rtol)
    payload = {
        "law": p.law,
        "model": args.model,
        "normal_force_N": fn,
        "stiffness_N_m": k,
        "speeds_m_s": speeds,
        "times_s": times,
        "status": r.status,
        "message": r.message,
        "runaway_time_s": None if r.ok else r.runaway_time,
        "friction_last": float(r.friction[-1]) if r.time.size else None,
        "friction_max": float(r.friction.max()) if r.time.size else None,
        "friction_min": float(r.friction.min()) if r.time.size else None,
        "solve_seconds": r.seconds,
        "load_or_compile_seconds": load_s,
        "stats": r.stats,
    }
    if args.out:
        _write_velocity_step(args.out, r)
        payload["out"] = args.out
    lines = [
        f"velocity steps on the {p.law}-law spring-slider ({args.model}), F_n = {fn:.4g} N, k = {k:.4g} N/m",
        "  load point: " + ", ".join(f"{v:.4g} m/s from {t:g} s" for v, t in zip(speeds, times)),
    ]
    if r.time.size:
        lines.append(
            f"  friction coefficient: {r.friction.min():.6g} .. {r.friction.max():.6g}, "
            f"{r.friction[-1]:.6g} at {r.time[-1]:g} s"
        )
    lines.append(
        f"  solved in {r.seconds * 1e3:.2f} ms ({r.stats['steps']} steps, rtol {args.rtol:g}); "
        f"the integrator loaded in {load_s:.2f} s"
    )
    if not r.ok:
        lines.append(f"  {r.message}")
    if args.out:
        lines.append(f"  wrote {args.out}")
    emit(args, payload, "\n".join(lines))
    return 0 if r.ok else 3


def _floats(text: str, name: str) -> list[float]:
    out = []
    for item in text.split(","):
        try:
            x = float(item)
        except ValueError:
            raise ParameterError(name, text, "a comma-separated list of numbers") from None
        if not math.isfinite(x):
            raise ParameterError(name, text, "finite numbers")
        out.append(x)
    return out


def _write_velocity_step(path, r):
    ext = os.path.splitext(path)[1].lower()
    if ext == ".csv":
        cols = [r.time, r.load_point_displacement, r.slider_velocity, r.friction, r.lateral_force]
        cols += [r.states[:, i] for i in range(r.states.shape[1])]
        head = "time_s,load_point_m,slider_velocity_m_s,friction_1,lateral_force_N"
        head += "".join(f",theta{i + 1}_s" for i in range(r.states.shape[1]))
        np.savetxt(path, np.column_stack(cols), delimiter=",", header=head, comments="")
        return
    if ext not in (".png", ".svg", ".pdf"):
        raise ParameterError("--out", path, "a .csv table or a .png/.svg/.pdf picture")
    from ..outputs.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.plot(r.load_point_displacement * 1e6, r.friction, "k-", lw=1)
    ax.set_xlabel("load-point displacement (µm)")
    ax.set_ylabel("friction coefficient")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def register(sub) -> None:
    """The parser of ``velocity-step``."""
    vsp = sub.add_parser(
        "velocity-step",
        help="velocity steps on a rate-and-state spring-slider (aging or slip law)",
        description="Step the load point's speed on the spring-slider of a rate-and-state contact (a "
        "scene's, with its k_l and F_n, or --set law=aging ...), starting in steady sliding at the first "
        "speed; solved by the compiled Radau IIA. A runaway (the slider's speed without bound) ends the "
        "run with a message and exit status 3.",
    )
    vsp.add_argument("--speeds", required=True, metavar="V1,V2,...", help="load-point speeds, m/s")
    vsp.add_argument(
        "--times", default=None, metavar="0,T1,...",
        help="when each speed starts, s (default: evenly over --duration)",
    )  # fmt: skip
    vsp.add_argument("--duration", type=float, default=40.0, help="s (default 40)")
    vsp.add_argument("--rate", type=float, default=100.0, help="output samples per s (default 100)")
    vsp.add_argument("--model", default="quasistatic", help="quasistatic (default) or inertial")
    vsp.add_argument("--rtol", type=float, default=1e-10, help="relative tolerance (default 1e-10)")
    vsp.add_argument("--normal-force", default=None, metavar="N", help="F_n (default: the scene's, or 5 mN)")
    vsp.add_argument("--scene", default=None, help="a scene with a rate-and-state contact, e.g. rate_state")
    vsp.add_argument("--out", default=None, help="a .csv table or a .png/.svg/.pdf picture")
    add_model_set(vsp)
    vsp.set_defaults(func=cmd_velocity_step)
