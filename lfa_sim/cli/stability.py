"""The stability commands: ``stability-boundary`` (the lowest unstable normal force per drive
speed) and ``stability-map`` (the (v_s, F_n) map of Fig. 8)."""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ..config import schema
from ..errors import ParameterError
from ..outputs.writers import write_map_csv
from .common import (
    add_model_set,
    add_scene,
    emit,
    model_params,
    number_list,
    scene_of,
    value_range,
)


def _rate_state_boundary(args, p, k, speeds, source) -> int:
    """The lowest unstable F_n of a rate-and-state spring-slider: k_c(F_n) = k, whatever v_s."""
    from ..physics import rate_state as rs

    kc1 = rs.critical_stiffness(p, 1.0)  # k_c is proportional to F_n
    f = k / kc1 if kc1 > 0 else None
    rows = [
        {"drive_speed_m_s": v, "normal_force_N": f, "model": "rate-and-state spring-slider", "source": source}
        for v in speeds
    ]
    lines = [
        f"the {p.law}-law spring-slider ({source}, k = {k:.4g} N/m): lowest F_n at which steady sliding "
        "is unstable, k_c(F_n) = k (the same at every v_s)",
        f"  {'v_s (m/s)':>12}  {'F_n (N)':>12}",
    ]
    for r in rows:
        txt = "stable at every F_n (b <= a)" if f is None else f"{f:.7g}"
        lines.append(f"  {r['drive_speed_m_s']:>12.4g}  {txt}")
    emit(args, rows, "\n".join(lines))
    return 0


def _instrument_boundary(args) -> int:
    from ..engine import linear
    from ..physics import rate_state as rs

    speeds = number_list(args.drive_speed, "drive_speed")
    sc0 = scene_of(argparse.Namespace(scene=args.scene, set=args.set))
    if rs.is_rate_state(sc0.contact.law):
        k = sc0.nominal.springs.k_l
        return _rate_state_boundary(args, sc0.contact, k, speeds, f"scene {sc0.name}")
    fname, family = _scene_family(args.family)
    rows = []
    for member in family:
        extra = [] if member is None else [f"{fname}={member}"]
        for v in speeds:
            sc = scene_of(argparse.Namespace(scene=args.scene, set=args.set, drive_speed=v), extra)
            f = linear.boundary(sc)
            row = {"drive_speed_m_s": v, "normal_force_N": f, "model": "instrument", "scene": sc.name}
            if fname:
                row[fname] = member
            rows.append(row)
    lines = [f"the instrument ({args.scene}): lowest F_n at which steady sliding is unstable (rho = 1)"]
    head = f"  {'v_s (m/s)':>12}  {'F_n (N)':>12}" + (f"  {fname}" if fname else "")
    lines.append(head)
    for r in rows:
        f = r["normal_force_N"]
        txt = "stable up to 0.15 N" if f is None else f"{f:.5g}"
        lines.append(f"  {r['drive_speed_m_s']:>12.4g}  {txt:>12}" + (f"  {r[fname]}" if fname else ""))
    emit(args, rows, "\n".join(lines))
    return 0


def cmd_boundary(args) -> int:
    from ..physics import rate_state as rs
    from ..physics import stability, steady

    if args.scene:
        return _instrument_boundary(args)
    p = model_params(args)
    speeds = number_list(args.drive_speed, "drive_speed")
    if rs.is_rate_state(p.law):
        return _rate_state_boundary(args, p, p.k_l, speeds, "--set")
    frange = value_range(args.normal_force_range, "normal_force", stability.NORMAL_FORCE_RANGE)
    force, at_lower = stability.stability_boundary(p, speeds, frange, rtol=args.rtol)
    rows = []
    for v, f, low in zip(speeds, force, at_lower):
        row = {
            "drive_speed_m_s": v,
            "normal_force_N": None if np.isnan(f) else float(f),
            "at_lower_limit": bool(low),
            "warnings": [],
        }
        if not np.isnan(f):
            z = float(steady.steady_depth(p, f, v))
            row["penetration_depth_m"] = z
            row["warnings"] = schema.domain_warnings(p, z)
        rows.append(row)
    lines = [
        f"lowest unstable F_n in {frange[0]:.3g}-{frange[1]:.3g} N (relative precision {args.rtol:g})",
        f"  {'v_s (m/s)':>12}  {'F_n (N)':>12}",
    ]
    for r in rows:
        f = r["normal_force_N"]
        txt = "stable over the whole range" if f is None else f"{f:.7g}"
        if r["at_lower_limit"]:
            txt += "  (unstable already at the lower limit)"
        if r["warnings"]:
            txt += "  (outside the model's domain: depth)"
        lines.append(f"  {r['drive_speed_m_s']:>12.4g}  {txt}")
    emit(args, rows, "\n".join(lines))
    return 0


def _grid(text: str) -> tuple[int, int]:
    a, sep, b = text.lower().partition("x")
    try:
        nv, nf = int(a), int(b) if sep else int(a)
    except ValueError:
        raise ParameterError("--points", text, "NVxNF, e.g. 400x300, each from 2 to 4000") from None
    if not (2 <= nv <= 4000 and 2 <= nf <= 4000):
        raise ParameterError("--points", text, "NVxNF, each from 2 to 4000")
    return nv, nf


def _parse_family(text: str | None):
    if not text:
        return None, [None]
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or name not in schema.MODEL:
        raise ParameterError("--family", text, "NAME=V1,V2,... with NAME one of " + ", ".join(schema.MODEL))
    return name, number_list(values, name)


def _instrument_map(args) -> int:
    """The instrument's boundary over a range of drive speeds (one curve per --family value),
    drawn over Eq. (26)'s for the scene's nominal contact, or written as a table."""
    from ..engine import linear
    from ..physics import stability

    vrange = value_range(args.drive_speed_range, "drive_speed", (2e-6, 1e-4))
    nv, _ = _grid(args.points if args.points != "400x300" else "8x2")
    out = args.out
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".png", ".csv", ".svg", ".pdf"):
        raise ParameterError("--out", out, "a file name ending in .png, .svg, .pdf or .csv")
    fname, family = _scene_family(args.family)
    speeds = np.geomspace(*vrange, nv)
    t0 = time.perf_counter()
    curves = []
    for member in family:
        extra = [] if member is None else [f"{fname}={member}"]
        fb = []
        for v in speeds:
            sc = scene_of(argparse.Namespace(scene=args.scene, set=args.set, drive_speed=float(v)), extra)
            b = linear.boundary(sc)
            fb.append(np.nan if b is None else b)
        curves.append((member, np.array(fb)))
    sc = scene_of(argparse.Namespace(scene=args.scene, set=args.set))
    eq26, _ = stability.stability_boundary(sc.contact, speeds)
    elapsed = time.perf_counter() - t0
    if ext == ".csv":
        import csv

        with open(out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["drive_speed_m_s", fname or "scene", "instrument_boundary_N", "eq26_boundary_N"])
            for member, fb in curves:
                for v, b, e in zip(speeds, fb, eq26):
                    w.writerow(
                        [f"{v:.6g}", member if member is not None else args.scene, f"{b:.6g}", f"{e:.6g}"]
                    )
    else:
        from ..outputs.plots import pyplot

        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
        for k, (member, fb) in enumerate(curves):
            label = f"instrument, {fname} = {member}" if member is not None else f"instrument ({sc.name})"
            ax.plot(speeds * 1e6, fb * 1e3, "o-", color=f"C{k}", label=label)
        ax.plot(speeds * 1e6, eq26 * 1e3, "k--", label="Eq. (26), ideal loop")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("drive speed $v_s$ (µm/s)")
        ax.set_ylabel("lowest unstable $F_n$ (mN)")
        ax.set_title("steady sliding below each curve, stick-slip above", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out)
        plt.close(fig)
    payload = {"out": out, "speeds_m_s": speeds.tolist(), "family": fname, "seconds": elapsed,
               "boundaries_N": [[None if np.isnan(b) else float(b) for b in fb] for _, fb in curves],
               "eq26_boundary_N": [float(e) for e in eq26]}  # fmt: skip
    emit(
        args,
        payload,
        f"wrote {out}: the instrument's boundary at {nv} speeds x {len(curves)} in {elapsed:.1f} s",
    )
    return 0


def _scene_family(text):
    if not text:
        return None, [None]
    name, _, vals = text.partition("=")
    name = name.strip()
    if name not in schema.VALUES or not vals:
        raise ParameterError("--family", text, "SECTION.KEY=V1,V2,... of the scene, e.g. loop.gain=5e-5,2e-4")
    family = [x.strip() for x in vals.split(",") if x.strip()]
    for x in family:
        schema.VALUES[name].check(x, text=True, name=name)
    return name, family


def cmd_map(args) -> int:
    from ..physics import rate_state as rs
    from ..physics import stability

    law = (
        scene_of(argparse.Namespace(scene=args.scene, set=args.set)).contact.law
        if args.scene
        else model_params(args).law
    )
    if rs.is_rate_state(law):
        raise ParameterError(
            "contact.law", law,
            "a film law for a map: a rate-and-state spring-slider's boundary is one normal force at "
            "every drive speed (`lfa-sim stability-boundary` gives it)",
        )  # fmt: skip
    if args.scene:
        return _instrument_map(args)
    base = model_params(args)
    vrange = value_range(args.drive_speed_range, "drive_speed", (1e-8, 1e-3))
    frange = value_range(args.normal_force_range, "normal_force", stability.NORMAL_FORCE_RANGE)
    nv, nf = _grid(args.points)
    fam_name, fam_values = _parse_family(args.family)
    out = args.out
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".png", ".csv", ".svg", ".pdf"):
        raise ParameterError("--out", out, "a file name ending in .png, .svg, .pdf or .csv")
    v = np.geomspace(*vrange, nv)
    f = np.geomspace(*frange, nf)
    maps = []
    t0 = time.perf_counter()
    for val in fam_values:
        p = base if val is None else base.with_(**{fam_name: val})
        maps.append((val, stability.stability_map(p, v, f)))
    elapsed = time.perf_counter() - t0
    if ext == ".csv":
        write_map_csv(out, fam_name, maps)
    else:
        from ..outputs.plots import plot_stability_map

        plot_stability_map(out, base, maps, fam_name)
    n = nv * nf * len(maps)
    payload = {
        "out": out,
        "points": n,
        "seconds": elapsed,
        "family": fam_name,
        "family_values": [x for x in fam_values if x is not None],
        "unstable_fraction": [float((~m.stable).mean()) for _, m in maps],
    }
    text = f"wrote {out}: {n:,} points evaluated in {elapsed:.3f} s"
    for val, m in maps:
        label = "Table I" if val is None else f"{fam_name} = {val:g}"
        text += f"\n  {label}: unstable on {100 * (~m.stable).mean():.1f}% of the map"
    emit(args, payload, text)
    return 0


def register(sub) -> None:
    """The parsers of ``stability-boundary``, ``stability-map``."""
    b = sub.add_parser(
        "stability-boundary",
        help="lowest unstable normal force per drive speed",
        description="For each drive speed, the lowest F_n in the force range at which "
        "steady sliding is linearly unstable, refined by bisection.",
    )
    b.add_argument(
        "--drive-speed",
        required=True,
        metavar="V1,V2,...",
        help="comma-separated drive speeds in m/s, e.g. 1e-6,1e-5,2.8e-5",
    )
    b.add_argument(
        "--normal-force-range",
        metavar="LOW:HIGH",
        help="force range in N (default 4e-7:0.15, the LFA's range)",
    )
    b.add_argument("--rtol", type=float, default=1e-6, help="relative precision of F_n (default 1e-6)")
    add_scene(b)
    b.add_argument(
        "--family", metavar="SECTION.KEY=V1,V2,...",
        help="with --scene: one boundary per value of a scene value, e.g. loop.gain=5e-5,1e-4,2e-4",
    )  # fmt: skip
    add_model_set(b)
    b.set_defaults(func=cmd_boundary)

    m = sub.add_parser(
        "stability-map",
        help="(v_s, F_n) map of linear stability, as in Fig. 8",
        description="Evaluate linear stability on a log grid of drive speeds and normal "
        "forces; mark where dF_f/dv_s > 0; draw boundaries for a parameter family.",
    )
    m.add_argument("--drive-speed-range", metavar="LOW:HIGH", help="m/s (default 1e-8:1e-3)")
    m.add_argument("--normal-force-range", metavar="LOW:HIGH", help="N (default 4e-7:0.15)")
    m.add_argument(
        "--points", default="400x300", metavar="NVxNF", help="grid size, speeds x forces (default 400x300)"
    )
    m.add_argument(
        "--family",
        metavar="NAME=V1,V2,...",
        help="draw one boundary per value of a model parameter, e.g. k_l=8,137,1000 (with --scene: of a "
        "scene value, e.g. loop.gain=5e-5,2e-4)",
    )
    m.add_argument("--out", required=True, help="output file: .png/.svg/.pdf picture or .csv table")
    add_scene(m)
    add_model_set(m)
    m.set_defaults(func=cmd_map)
