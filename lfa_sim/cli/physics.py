"""The physics commands: ``steady``, ``stability-boundary``, ``stability-map``, ``figures``."""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from .. import schema
from ..errors import ParameterError, SolverError
from ..writers import write_map_csv
from .common import (
    add_json,
    add_model_set,
    announce_compile,
    emit,
    model_params,
    number_list,
    operating_help,
    value_range,
)


def _scene_of(args, extra=()):
    """The scene of ``--scene``, with ``--set SECTION.KEY=VALUE`` and the operating point given."""
    from .. import scenes

    sc = scenes.load(args.scene)
    sets = list(args.set or [])
    for name in ("normal_force", "drive_speed"):
        v = getattr(args, name, None)
        if v is not None:
            sets.append(f"operating.{name}={v}")
    return scenes.with_overrides(sc, sets + list(extra))


def _rate_state_steady(args, p, fn, vs, k, source) -> int:
    """Steady sliding of a rate-and-state spring-slider and its linear stability, in closed form."""
    from ..physics import rate_state as rs

    mu, th1, th2 = rs.steady_state(p, vs)
    kc = rs.critical_stiffness(p, fn)
    stable, lam = rs.stability(p, fn, k, vs)
    lam_m = rs.stability(p, fn, k, vs, p.m)[1]
    two = p.b2 != 0.0
    payload = {
        "model": "rate-and-state spring-slider",
        "law": p.law,
        "source": source,
        "normal_force_N": fn,
        "drive_speed_m_s": vs,
        "stiffness_N_m": k,
        "friction_coefficient": float(mu),
        "friction_force_N": float(mu) * fn,
        "state_s": [float(th1)] + ([float(th2)] if two else []),
        "dmu_dlnv": p.a - p.b - p.b2,
        "regime": "velocity-weakening" if p.a - p.b - p.b2 < 0 else "velocity-strengthening",
        "critical_stiffness_N_m": kc,
        "eigenvalues": [[float(z.real), float(z.imag)] for z in lam],
        "eigenvalues_with_inertia": [[float(z.real), float(z.imag)] for z in lam_m],
        "eigenvalue_units": "1/s",
        "stable": stable,
        "parameters": p.as_dict(),
    }
    form = "F_n (b - a) / D_c" if not two else "the Hurwitz root of the linearised system"
    lines = [
        f"steady sliding of the {p.law}-law spring-slider ({source}) at F_n = {fn:.4g} N, "
        f"v_s = {vs:.4g} m/s, k = {k:.4g} N/m",
        f"  friction coefficient  {float(mu):.6g}   (mu0 + (a - b{' - b2' if two else ''}) ln(v_s / v_ref))",
        f"  friction force        {float(mu) * fn:.4g} N",
        "  state variable        " + ", ".join(f"{t:.4g} s" for t in payload["state_s"]) + "  (D_c / v_s)",
        f"  critical stiffness    {kc:.4g} N/m   ({form})",
        "  eigenvalues (1/s)     " + ", ".join(f"{z.real:.4g}{z.imag:+.4g}i" for z in lam),
        f"  steady sliding is     {'STABLE' if stable else 'UNSTABLE (stick-slip or runaway expected)'}",
    ]
    emit(args, payload, "\n".join(lines))
    return 0


def _instrument_steady(args) -> int:
    from ..engine import linear
    from ..physics import rate_state as rs

    sc = _scene_of(args)
    if rs.is_rate_state(sc.contact.law):
        k = sc.nominal.springs.k_l
        return _rate_state_steady(args, sc.contact, sc.normal_force, sc.drive_speed, k, f"scene {sc.name}")
    fn, vs = sc.normal_force, sc.drive_speed
    lin = linear.scan(sc, [fn])[0]
    lam = lin.dominant()
    ch = lin.channels
    rho_a, no_derivation = None, None
    try:
        M = linear.analytic_ideal(lin) if sc.nominal.loop.ideal else linear.analytic(lin)
        rho_a = float(np.max(np.abs(np.linalg.eigvals(M))))
    except SolverError as exc:  # a component the derivation does not take (creep, hysteresis): said
        no_derivation = str(exc)
    payload = {
        "model": "instrument",
        "scene": sc.name,
        "normal_force_N": fn,
        "drive_speed_m_s": vs,
        "penetration_depth_m": ch["true_depth"],
        "friction_force_N": ch["lateral_force"],
        "eigenvalues": [
            [float(z.real), float(z.imag)] for z in sorted(lin.continuous_rates(), key=lambda z: -z.real)[:4]
        ],
        "eigenvalue_units": "1/s",
        "spectral_radius": lin.spectral_radius,
        "spectral_radius_analytic": rho_a,
        "spectral_radius_analytic_absent_because": no_derivation,
        "stable": bool(lin.stable),
        "growth_rate_1_s": lam.real,
        "frequency_Hz": abs(lam.imag) / (2 * np.pi),
        "fixed_point_residual": lin.residual,
    }
    lines = [
        f"the instrument ({sc.name}) in steady sliding at F_n = {fn:.4g} N, v_s = {vs:.4g} m/s",
        f"  friction force      {ch['lateral_force']:.4g} N (measured)",
        f"  penetration depth   {ch['true_depth']:.4g} m",
        f"  spectral radius of the one-period map  {lin.spectral_radius:.8f}"
        + (f" (derived: {rho_a:.8f})" if rho_a is not None else f" (not derived: {no_derivation})"),
        f"  its slowest mode: growth {lam.real:.4g} 1/s at {abs(lam.imag) / (2 * np.pi):.4g} Hz",
        f"  steady sliding is   {'STABLE' if lin.stable else 'UNSTABLE (stick-slip expected)'}",
    ]
    emit(args, payload, "\n".join(lines))
    return 0


def cmd_steady(args) -> int:
    from ..physics import rate_state as rs
    from ..physics import stability, steady

    if args.scene:
        return _instrument_steady(args)
    p = model_params(args)
    fn = schema.model_value("normal_force", args.normal_force if args.normal_force is not None else 7.2e-3)
    vs = schema.model_value("drive_speed", args.drive_speed if args.drive_speed is not None else 28e-6)
    if rs.is_rate_state(p.law):
        return _rate_state_steady(args, p, fn, vs, p.k_l, "--set")
    st = steady.steady_state(p, fn, vs)
    lam = stability.eigenvalues(p, fn, vs)
    stable = bool(stability.is_stable(p, fn, vs))
    depth = float(st.penetration_depth)
    warnings = schema.domain_warnings(p, depth)
    payload = {
        "normal_force_N": fn,
        "drive_speed_m_s": vs,
        "penetration_depth_m": depth,
        "minimum_depth_z0_m": float(p.z0),
        "friction_force_N": float(st.friction_force),
        "spring_extension_m": float(st.spring_extension),
        "dF_dv_N_s_per_m": float(st.dF_dv),
        "regime": "velocity-weakening" if st.dF_dv < 0 else "velocity-strengthening",
        "eigenvalues": [[float(z.real), float(z.imag)] for z in lam],
        "eigenvalue_units": "1/s",
        "stable": stable,
        "in_domain": not warnings,
        "warnings": warnings,
        "parameters": p.as_dict(),
    }
    lines = [
        f"steady sliding at F_n = {fn:.4g} N, v_s = {vs:.4g} m/s",
        f"  penetration depth   {depth:.4g} m   (z0 = {float(p.z0):.3g} m)",
        f"  friction force      {float(st.friction_force):.4g} N",
        f"  dF_f/dv_s           {float(st.dF_dv):.4g} N s/m   ({payload['regime']})",
        "  eigenvalues (1/s)   " + ", ".join(f"{z.real:.4g}{z.imag:+.4g}i" for z in lam),
        f"  steady sliding is   {'STABLE' if stable else 'UNSTABLE (stick-slip expected)'}",
    ]
    lines += [f"  warning: {w}" for w in warnings]
    emit(args, payload, "\n".join(lines))
    return 0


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
    sc0 = _scene_of(argparse.Namespace(scene=args.scene, set=args.set))
    if rs.is_rate_state(sc0.contact.law):
        k = sc0.nominal.springs.k_l
        return _rate_state_boundary(args, sc0.contact, k, speeds, f"scene {sc0.name}")
    fname, family = _scene_family(args.family)
    rows = []
    for member in family:
        extra = [] if member is None else [f"{fname}={member}"]
        for v in speeds:
            sc = _scene_of(argparse.Namespace(scene=args.scene, set=args.set, drive_speed=v), extra)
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


def cmd_loop(args) -> int:
    from ..engine import linear

    sc = _scene_of(args)
    if args.out and os.path.splitext(args.out)[1].lower() not in (".png", ".svg", ".pdf"):
        raise ParameterError("--out", args.out, "a picture file: .png, .svg or .pdf")
    L, lin = linear.loop(sc)
    m = L.margins()
    # the heads' white noise as force on the measured F_n: the normal head's through K_nn, the
    # lateral one's through K_nl (the nominal stiffness the instrument computes F_n with)
    from ..instrument.springs import K_NL, K_NN

    kn = sc.nominal.springs.pack_stiffness()
    true = sc.true
    sigma = math.hypot(kn[K_NN] * true.normal_head.white_noise, kn[K_NL] * true.lateral_head.white_noise)
    on_measured, on_true = L.noise(sigma)
    payload = {
        "scene": sc.name,
        "normal_force_N": sc.normal_force,
        "drive_speed_m_s": sc.drive_speed,
        "loop_gain_m_per_N": L.gain,
        "loop_integral_time_s": L.integral_time,
        **m,
        "sliding_stable": bool(lin.stable),
        "spectral_radius": lin.spectral_radius,
        "head_noise_as_force_N": sigma,
        "noise_on_measured_normal_force_N": on_measured,
        "noise_on_true_normal_force_N": on_true,
        "slip_excursion": None,
        "slip_excursion_note": SLIP_NOTE,
    }

    def fmt(v, unit, digits=4):
        return "none up to the Nyquist frequency" if v is None else f"{v:.{digits}g} {unit}"

    lines = [
        f"the normal-force loop of {sc.name} in steady sliding at F_n = {sc.normal_force:.4g} N, "
        f"v_s = {sc.drive_speed:.4g} m/s (P-gain {L.gain:.3g} m/N, T_i {L.integral_time:.3g} s)",
        f"  crossover        {fmt(m['crossover_Hz'], 'Hz')}",
        f"  phase margin     {fmt(m['phase_margin_deg'], 'deg', 3)}",
        f"  gain margin      {fmt(m['gain_margin_dB'], 'dB', 3)}"
        + ("" if m["phase_crossover_Hz"] is None else f" (at {m['phase_crossover_Hz']:.4g} Hz)"),
        f"  bandwidth        {fmt(m['bandwidth_Hz'], 'Hz')} (closed loop, -3 dB)",
        f"  the heads' white noise ({sigma * 1e6:.3g} uN rms per sample as force): "
        f"{on_measured * 1e6:.3g} uN rms on the measured F_n, {on_true * 1e6:.3g} uN rms on the true F_n "
        "(1/f noise and drift not counted)",
        f"  steady sliding   {'stable' if lin.stable else 'UNSTABLE'} "
        f"(spectral radius {lin.spectral_radius:.8f})"
        + (
            ""
            if lin.stable
            else ": the margins above describe a linearisation about an unstable state, "
            "which the instrument leaves for stick-slip; take them below the stability boundary"
        ),
        f"  F_n during a slip: {SLIP_NOTE}",
    ]
    if args.out:
        _bode(L, m, args.out, sc)
        payload["out"] = args.out
        lines.append(f"wrote {args.out}")
    emit(args, payload, "\n".join(lines))
    return 0


SLIP_NOTE = (
    "not predicted: a slip moves the contact far from steady sliding (the depth and the lateral "
    "force change by tens of percent), outside what a linear model holds; measure it "
    "(scripts/tune_feedback.py)"
)


def _bode(L, m, path, sc):
    from ..plots import _plt

    plt = _plt()
    f = np.geomspace(0.01, 0.499 / L.period_s, 2000)
    lo = L.open_loop(f)
    fig, ax = plt.subplots(2, 1, figsize=(6.4, 5.6), dpi=110, sharex=True)
    ax[0].loglog(f, np.abs(lo), label="open loop L")
    ax[0].loglog(f, np.abs(lo / (1 + lo)), "--", label="closed loop L/(1+L)")
    ax[0].axhline(1.0, color="0.6", lw=0.8)
    ax[0].set_ylabel("|gain|")
    ax[0].legend(fontsize=8)
    ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(lo))))
    ax[1].axhline(-180.0, color="0.6", lw=0.8)
    ax[1].set_ylabel("phase of L (deg)")
    ax[1].set_xlabel("frequency (Hz)")
    if m["crossover_Hz"]:
        for a in ax:
            a.axvline(m["crossover_Hz"], color="r", lw=0.8)
    ax[0].set_title(f"{sc.name}: crossover {m['crossover_Hz'] or 0:.3g} Hz, phase margin "
                    f"{m['phase_margin_deg'] or 0:.0f} deg", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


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


def _add_scene(p):
    p.add_argument(
        "--scene", default=None, metavar="NAME",
        help="the instrument of a scene (fig6, table1 or a .toml file): its steady sliding and its "
        "stability as a sampled-data system (the tick loop's one-period map: springs, piezo, heads, "
        "filters, the digital PI); --set then takes the scene's SECTION.KEY=VALUE. Without it: Eq. (26)",
    )  # fmt: skip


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
            sc = _scene_of(argparse.Namespace(scene=args.scene, set=args.set, drive_speed=float(v)), extra)
            b = linear.boundary(sc)
            fb.append(np.nan if b is None else b)
        curves.append((member, np.array(fb)))
    sc = _scene_of(argparse.Namespace(scene=args.scene, set=args.set))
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
        from ..plots import _plt

        plt = _plt()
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
        _scene_of(argparse.Namespace(scene=args.scene, set=args.set)).contact.law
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
        from ..plots import plot_stability_map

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


def cmd_figures(args) -> int:
    from ..plots import paper_figures

    os.makedirs(args.out, exist_ok=True)
    written = paper_figures(args.out, which=args.only)
    emit(args, {"written": written}, "\n".join(f"wrote {w}" for w in written))
    return 0


def cmd_velocity_step(args) -> int:
    """Velocity steps on the rate-and-state spring-slider (a scene's contact or --set)."""
    from ..trajectory.rate_state import MODELS, LoadPoint, velocity_steps

    if args.scene:
        sc = _scene_of(argparse.Namespace(scene=args.scene, set=args.set))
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
    from ..plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.plot(r.load_point_displacement * 1e6, r.friction, "k-", lw=1)
    ax.set_xlabel("load-point displacement (µm)")
    ax.set_ylabel("friction coefficient")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def register(sub) -> None:
    """The physics commands' parsers."""
    s = sub.add_parser(
        "steady",
        help="steady sliding and its linear stability at one operating point",
        description="Steady sliding (Eqs. 27-29) and the eigenvalues of the Jacobian of "
        "Eq. (26) at one operating point.",
    )
    s.add_argument("--normal-force", default=None, metavar="N", help=operating_help("normal_force"))
    s.add_argument("--drive-speed", default=None, metavar="M_S", help=operating_help("drive_speed"))
    _add_scene(s)
    add_model_set(s)
    s.set_defaults(func=cmd_steady)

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
    _add_scene(b)
    b.add_argument(
        "--family", metavar="SECTION.KEY=V1,V2,...",
        help="with --scene: one boundary per value of a scene value, e.g. loop.gain=5e-5,1e-4,2e-4",
    )  # fmt: skip
    add_model_set(b)
    b.set_defaults(func=cmd_boundary)

    lp = sub.add_parser(
        "loop",
        help="the normal-force loop at steady sliding: margins, crossover, bandwidth, a Bode plot",
        description="Linearise the instrument of a scene at its steady sliding (the tick loop's one-period "
        "map, the loop opened at the piezo command) and give the normal-force loop's gain and phase margins, "
        "its crossover and closed-loop bandwidth; --out draws the Bode plot.",
    )
    lp.add_argument("--scene", default="fig6", help="fig6 (default), table1 or a .toml file")
    lp.add_argument(
        "--normal-force", default=None, metavar="N", help="the operating point (default: the scene's)"
    )
    lp.add_argument(
        "--drive-speed", default=None, metavar="M_S", help="the operating point (default: the scene's)"
    )
    lp.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="change a scene value, e.g. loop.gain=1e-4",
    )
    lp.add_argument("--out", default=None, metavar="BODE.png", help="draw the Bode plot")
    add_json(lp)
    lp.set_defaults(func=cmd_loop)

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
    _add_scene(m)
    add_model_set(m)
    m.set_defaults(func=cmd_map)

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

    f = sub.add_parser(
        "figures",
        help="regenerate the paper's figures into a folder",
        description="Regenerate Figs. 7, 8(a-d), 9 and 10 of the paper as PNG files "
        "(Figs. 9 and 10 integrate Eq. (26): about a second).",
    )
    f.add_argument(
        "--out", default="figures", help="output folder (default figures; the README's are in docs/)"
    )
    f.add_argument(
        "--only",
        nargs="+",
        action="extend",
        help="only these figures: fig7, fig8a-fig8d, fig9, fig10 (space-separated, repeatable)",
    )
    add_json(f)
    f.set_defaults(func=cmd_figures)
