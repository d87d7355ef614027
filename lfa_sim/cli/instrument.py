"""The instrument command: ``run``."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from ..errors import ParameterError
from ..writers import RunWriter
from .common import add_json, emit, positive, progress_bar


def cmd_run(args) -> int:
    from .. import measure, scenes
    from ..engine import CHANNEL_UNITS, FLAG_NAMES

    sc = scenes.load(args.scene)
    if args.set:
        sc = scenes.with_overrides(sc, args.set)
    duration = positive("--duration", args.duration, "s")
    if args.out:
        ext = os.path.splitext(args.out)[1].lower()
        if ext not in (".h5", ".hdf5", ".csv", ".png"):
            raise ParameterError("--out", args.out, "a file name ending in .h5, .csv or .png")
    eng = sc.engine()
    compile_s = eng.warm_up()
    rate = eng.sample_rate
    n_total = int(round(duration * rate))
    keep_from = n_total // 2
    bar = progress_bar(duration, not args.json and sys.stderr.isatty() and duration >= 5)
    writer = RunWriter(args.out, sc, CHANNEL_UNITS) if args.out else None
    kept = []
    flags = 0
    done = 0
    t0 = time.perf_counter()
    t_writing = 0.0
    try:
        for block in eng.run(duration):
            if writer:
                tw = time.perf_counter()
                writer.add(block)
                t_writing += time.perf_counter() - tw
            if done + block.n > keep_from:
                start = max(0, keep_from - done)
                kept.append({k: v[start:] for k, v in block.data.items()})
            flags |= int(np.bitwise_or.reduce(block.data["flags"].astype(np.int64)))
            done += block.n
            if bar:
                bar.update(block.n / rate)
    finally:
        if bar:
            bar.close()
        if writer:
            tw = time.perf_counter()
            writer.close()
            t_writing += time.perf_counter() - tw
    wall = time.perf_counter() - t0
    simulating = max(wall - t_writing, 1e-9)  # the speed of the instrument, not of the disk
    half = {k: np.concatenate([b[k] for b in kept]) for k in kept[0]}
    reg = measure.regime(half["lateral_force"], rate, whole=True)
    payload = {
        "scene": sc.name,
        "duration_s": duration,
        "samples": n_total,
        "sample_rate_Hz": rate,
        "regime": reg["regime"],
        "period_s": reg["period_s"],
        "normal_force_setpoint_N": sc.normal_force,
        "normal_force_excursion_rel": measure.normal_force_excursion(
            half["normal_force"], sc.normal_force, whole=True
        ),
        "lateral_force_min_N": float(half["lateral_force"].min()),
        "lateral_force_max_N": float(half["lateral_force"].max()),
        "depth_min_m": float(half["depth"].min()),
        "depth_max_m": float(half["depth"].max()),
        "phase": eng.phase,
        "flags_seen": [name for bit, name in FLAG_NAMES.items() if flags & bit],
        "realtime_factor": duration / simulating,
        "wall_seconds": wall,
        "writing_seconds": t_writing,
        "compile_seconds": compile_s,
        "warnings": eng.warnings,
    }
    if args.out:
        payload["out"] = args.out
    per = "-" if reg["period_s"] is None else f"{reg['period_s']:.4g} s"
    lines = [
        f"scene {sc.name}: {duration:g} s at {rate:g} Hz, {eng.phase} at the end",
        f"regime (second half, measured): {reg['regime']}   period: {per}",
        f"  lateral force {payload['lateral_force_min_N']:.5g} .. {payload['lateral_force_max_N']:.5g} N",
        f"  normal force  setpoint {sc.normal_force:g} N, largest excursion "
        f"{100 * payload['normal_force_excursion_rel']:.2f} %",
        f"  depth         {payload['depth_min_m']:.4g} .. {payload['depth_max_m']:.4g} m",
        f"  {simulating:.2f} s simulating: {payload['realtime_factor']:.0f}x faster than real time"
        + (f" ({t_writing:.2f} s writing {args.out})" if args.out else ""),
    ]
    lines += [f"  flag seen: {f}" for f in payload["flags_seen"]]
    lines += [f"  warning: {w}" for w in eng.warnings]
    if args.out:
        lines.append(f"wrote {args.out}")
    emit(args, payload, "\n".join(lines))
    return 0


def register(sub) -> None:
    """The instrument command's parser."""
    from .. import schema

    r = sub.add_parser(
        "run",
        help="run the instrument on a scene: landing, dwell, sliding, 10 kHz data",
        description="Run the virtual LFA on a scene (a built-in name or a TOML file): the tip lands under "
        "the feedback loop, dwells for t0, then the stage drives. Prints the regime found in the measured "
        "data, the normal-force excursion over the second half and the speed against real time.",
    )
    r.add_argument("scene", nargs="?", default="table1", help="table1 (default), fig6, or a .toml file")
    r.add_argument("--duration", default="10", metavar="S", help="instrument time in s (default 10)")
    r.add_argument("--out", help="write the data: .h5 (the recording layout), .csv, or .png")
    r.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="change one scene value, e.g. loop.gain=1e-4, operating.drive_speed=20e-6 (repeatable; keys: "
        + ", ".join(schema.VALUES)
        + ")",
    )
    add_json(r)
    r.set_defaults(func=cmd_run)
