"""The instrument commands: ``run``, and ``scene`` (every value of a scene, as a scene file)."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from ..errors import ParameterError
from ..outputs.writers import RunWriter
from .common import add_json, announce_compile, emit, positive, progress_bar, scene_help

#: the longest run (s of instrument time): its judged channels are held in memory (16 B a sample)
MAX_RUN = 3600.0
#: the channels the regime and the numbers printed are computed from
JUDGED = ("lateral_force", "stage_position", "normal_force", "depth", "flags")


def slowest_time_of(sc) -> float | None:
    """The slowest growth or decay time of the scene's steady sliding (s), from the linear
    analysis of Eq. (26) with the unit's lateral spring; None for a rate-and-state contact."""
    from lfa_driver.analysis import slowest_time

    from ..physics import stability
    from ..physics.parameters import RATE_STATE_LAWS

    if sc.contact.law in RATE_STATE_LAWS or sc.drive_speed <= 0:
        return None
    p = sc.contact.with_(k_l=sc.nominal.springs.k_l)
    return slowest_time(stability.eigenvalues(p, sc.normal_force, sc.drive_speed))


def _acquire(eng, duration: float, writer, bar):
    """Run the engine for ``duration``: the judged channels whole, the flags seen, the seconds
    spent writing."""
    kept = {name: [] for name in JUDGED}  # the channels the regime is judged on, whole
    flags = 0
    t_writing = 0.0
    try:
        for block in eng.run(duration):
            if writer:
                tw = time.perf_counter()
                writer.add(block)
                t_writing += time.perf_counter() - tw
            for name in JUDGED:
                kept[name].append(block.data[name].astype(np.float32 if name != "stage_position" else float))
            flags |= int(np.bitwise_or.reduce(block.data["flags"].astype(np.int64)))
            if bar:
                bar.update(block.n / eng.sample_rate)
    finally:
        if bar:
            bar.close()
        if writer:
            tw = time.perf_counter()
            writer.close()
            t_writing += time.perf_counter() - tw
    return {k: np.concatenate(v).astype(float) for k, v in kept.items()}, flags, t_writing


def cmd_run(args) -> int:
    from ..config import scenes
    from ..engine import CHANNEL_UNITS, FLAG_NAMES
    from ..outputs import measure

    sc = scenes.load(args.scene)
    if args.set:
        sc = scenes.with_overrides(sc, args.set)
    duration = positive("--duration", args.duration, "s", high=MAX_RUN, low=1e-3)
    if args.out:
        ext = os.path.splitext(args.out)[1].lower()
        if ext not in (".h5", ".hdf5", ".csv", ".png"):
            raise ParameterError("--out", args.out, "a file name ending in .h5, .csv or .png")
    eng = sc.engine()
    announce_compile("tick loop")
    compile_s = eng.warm_up()
    rate = eng.sample_rate
    n_total = int(round(duration * rate))
    bar = progress_bar(duration, not args.json and sys.stderr.isatty() and duration >= 5)
    writer = RunWriter(args.out, sc, CHANNEL_UNITS) if args.out else None
    t0 = time.perf_counter()
    data, flags, t_writing = _acquire(eng, duration, writer, bar)
    wall = time.perf_counter() - t0
    simulating = max(wall - t_writing, 1e-9)  # the speed of the instrument, not of the disk
    reg = measure.record_regime(data, rate, slowest_s=slowest_time_of(sc))
    # the numbers below are over what was judged, or (undetermined) over the second half
    judged = measure.judged_part(reg, data["lateral_force"].size, rate)
    part = {k: v[judged] for k, v in data.items()}
    payload = {
        "scene": sc.name,
        "duration_s": duration,
        "samples": n_total,
        "sample_rate_Hz": rate,
        "regime": reg["regime"],
        "regime_why": reg["why"],
        "judged_s": reg["judged_s"],
        "loading_transient_s": reg["transient_s"],
        "period_s": reg["period_s"],
        "normal_force_setpoint_N": sc.normal_force,
        "normal_force_excursion_rel": measure.normal_force_excursion(
            part["normal_force"], sc.normal_force, whole=True
        ),
        "lateral_force_min_N": float(part["lateral_force"].min()),
        "lateral_force_max_N": float(part["lateral_force"].max()),
        "depth_min_m": float(part["depth"].min()),
        "depth_max_m": float(part["depth"].max()),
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
    over = (
        f"the last {reg['judged_s']:.3g} s, after a loading transient of {reg['transient_s']:.3g} s"
        if reg["judged_s"]
        else "the second half"
    )
    lines = [f"scene {sc.name}: {duration:g} s at {rate:g} Hz, {eng.phase} at the end"]
    if reg["regime"] == "undetermined":
        lines.append(f"regime (measured): undetermined: {reg['why']}")
    else:
        lines.append(f"regime (measured, sliding part): {reg['regime']}   period: {per}")
    lines += [
        f"  over {over}:",
        f"  lateral force {payload['lateral_force_min_N']:.5g} .. {payload['lateral_force_max_N']:.5g} N",
        f"  normal force  setpoint {sc.normal_force:g} N, largest excursion "
        f"{100 * payload['normal_force_excursion_rel']:.2f} %",
        f"  depth         {payload['depth_min_m']:.4g} .. {payload['depth_max_m']:.4g} m",
        f"  {simulating:.2f} s simulating: {payload['realtime_factor']:.0f}x faster than real time"
        + (f" ({t_writing:.2f} s writing {args.out})" if args.out else "")
        + (f"; compiling first took {compile_s:.1f} s" if compile_s > 1.0 else ""),
    ]
    lines += [f"  flag seen: {f}" for f in payload["flags_seen"]]
    lines += [f"  warning: {w}" for w in eng.warnings]
    if args.out:
        lines.append(f"wrote {args.out}")
    emit(args, payload, "\n".join(lines))
    return 0


def cmd_scene(args) -> int:
    from ..config import scenes, schema

    sc = scenes.load(args.scene)
    if args.set:
        sc = scenes.with_overrides(sc, args.set)
    emit(args, sc.as_dict(), schema.scene_toml(sc.as_dict()).rstrip("\n"))
    return 0


def register(sub) -> None:
    """The instrument commands' parsers."""
    from ..config import schema

    s = sub.add_parser(
        "scene",
        help="every value of a scene, with its unit and its help, as a scene file",
        description="Print a scene (a built-in name or a TOML file, with any --set applied) as a scene file "
        "that lists every value the schema knows, each with its unit and what it means: the starting point "
        "for a scene of your own (lfa-sim scene table1 > mine.toml), or what a scene file resolves to.",
    )
    s.add_argument("scene", nargs="?", default="table1", help=scene_help())
    s.add_argument(
        "--set", action="append", metavar="SECTION.KEY=VALUE", help="change one scene value (repeatable)"
    )
    add_json(s)
    s.set_defaults(func=cmd_scene)

    r = sub.add_parser(
        "run",
        help="run the instrument on a scene: landing, dwell, sliding, 10 kHz data",
        description="Run the virtual LFA on a scene (a built-in name or a TOML file): the tip lands under "
        "the feedback loop, dwells for t0, then the stage drives. Prints the regime found in the measured "
        "data, the normal-force excursion over the second half and the speed against real time.",
    )
    r.add_argument("scene", nargs="?", default="table1", help=scene_help())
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
