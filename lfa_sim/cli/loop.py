"""The ``loop`` command: the normal-force loop at steady sliding, its margins, crossover and
bandwidth, and a Bode plot."""

from __future__ import annotations

import math
import os

import numpy as np

from ..errors import ParameterError
from .common import (
    add_json,
    emit,
    scene_help,
    scene_of,
)


def cmd_loop(args) -> int:
    from ..engine import linear

    sc = scene_of(args)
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
    from ..outputs.plots import pyplot

    plt = pyplot()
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


def register(sub) -> None:
    """The parser of ``loop``."""
    lp = sub.add_parser(
        "loop",
        help="the normal-force loop at steady sliding: margins, crossover, bandwidth, a Bode plot",
        description="Linearise the instrument of a scene at its steady sliding (the tick loop's one-period "
        "map, the loop opened at the piezo command) and give the normal-force loop's gain and phase margins, "
        "its crossover and closed-loop bandwidth; --out draws the Bode plot.",
    )
    lp.add_argument("--scene", default="fig6", help=scene_help("fig6"))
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
