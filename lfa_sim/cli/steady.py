"""The ``steady`` command: steady sliding and its linear stability at one operating point (the
contact, a rate-and-state spring-slider, or the whole instrument of a scene)."""

from __future__ import annotations

import numpy as np

from ..config import schema
from ..errors import SolverError
from .common import (
    add_model_set,
    add_scene,
    emit,
    model_params,
    operating_help,
    scene_of,
)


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

    sc = scene_of(args)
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


def register(sub) -> None:
    """The parser of ``steady``."""
    s = sub.add_parser(
        "steady",
        help="steady sliding and its linear stability at one operating point",
        description="Steady sliding (Eqs. 27-29) and the eigenvalues of the Jacobian of "
        "Eq. (26) at one operating point.",
    )
    s.add_argument("--normal-force", default=None, metavar="N", help=operating_help("normal_force"))
    s.add_argument("--drive-speed", default=None, metavar="M_S", help=operating_help("drive_speed"))
    add_scene(s)
    add_model_set(s)
    s.set_defaults(func=cmd_steady)
