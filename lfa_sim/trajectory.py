"""Trajectories of the contact: choose a tier, integrate, check the energy balance.

``simulate`` is the one entry point: it builds the kernel parameters, plans
the cheapest tier whose dropped effects stay below the error target (see
:func:`plan`), runs the compiled integrator on the 10 kHz output grid, and
reports the relative residual of the energy balance of Eqs. (2)-(3).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError, SolverError
from .numerics import dopri, kernels, rodas
from .physics import material, stability, steady
from .physics.contact import friction_area
from .physics.parameters import Parameters, kernel_vector

MODELS = ("auto", "full", "reduced", "quasistatic")


@dataclass
class Plan:
    """The tier chosen for a scene, and the estimated error of each effect dropped."""

    model: str
    law: str
    error_target: float
    dropped: dict = field(default_factory=dict)  # effect -> estimated relative error
    reasons: list = field(default_factory=list)


@dataclass
class Trajectory:
    time: np.ndarray  # (n,) s
    spring_extension: np.ndarray  # x1 = x - v_s t (m)
    sliding_speed: np.ndarray  # x_dot (m/s)
    penetration_depth: np.ndarray  # z (m)
    lateral_force: np.ndarray  # F_l = -k_l x1 (N)
    plan: Plan
    energy_residual: float
    stats: dict
    seconds: float
    warnings: list


def _inertia_time(p: Parameters, depth):
    """Relaxation time of the sliding speed, ``m L / (eta (A_rx + c A_rz))`` (s)."""
    return p.m * p.L / (p.eta * friction_area(np.maximum(depth, 1e-300), p.R, p.c))


def plan(
    p: Parameters, normal_force, drive_speed, duration, error_target=1e-4, model="auto", sample_rate=10e3
) -> Plan:
    """Pick the cheapest tier whose neglected effects stay below ``error_target``.

    Estimates (relative errors of the output on the sample grid):

    * **normal inertia** (full -> reduced): the feedback loop carries it; the
      paper's Eq. (26) is the reduced tier, so it is never an error against
      the paper's model (0).
    * **tangential inertia** (reduced -> quasistatic): the speed relaxes on
      ``tau = m L / (eta A)``; with ``A`` at the shallowest depth that occurs,
      the quasistatic tier lags by ``tau`` in every fast phase.  Steady
      sliding (linearly stable): the error is ``tau |lambda_slow|`` of the
      transient.  Stick-slip: each cycle's slip is shifted by about
      ``30 tau`` (the measured constant for this model), so over ``N`` cycles
      the error on the grid is ``30 N tau / t_slip``, capped at 1.
    * **regularisation** (arctan -> exact Bingham): ``v_c`` against the
      slowest speed, ``(4/pi^2) v_c / v_min``.
    """
    pl = Plan(model=model, law="arctan", error_target=error_target)
    st = steady.steady_state(p, normal_force, drive_speed)
    stable = bool(stability.is_stable(p, normal_force, drive_speed))
    lam = stability.eigenvalues(p, normal_force, drive_speed)
    slow = float(np.abs(lam[0]))
    z_ss = float(st.penetration_depth)
    if stable:
        tau = float(_inertia_time(p, z_ss))
        inertia = min(1.0, tau * slow)
        v_min = drive_speed
        pl.reasons.append(
            f"steady sliding is linearly stable: the transient decays at {-lam[0].real:.3g} 1/s"
        )
    else:
        # Stick-slip: the shallowest depth approaches z0; bound it below by z0.
        z_min = max(float(p.z0), 1e-12)
        tau = float(_inertia_time(p, 5.0 * z_min))
        period = 2 * math.pi / max(abs(lam[0].imag), 1e-300)
        cycles = max(duration / period, 1.0)
        t_slip = max(period * 0.02, 10.0 / sample_rate)
        inertia = min(1.0, 30.0 * cycles * tau / t_slip)
        v_min = 0.0
        pl.reasons.append(
            f"steady sliding is unstable: stick-slip, about {cycles:.0f} cycles of {period:.3g} s"
        )
    # None: the slowest speed of a stick-slip cycle is not known before the run
    regular = (4 / math.pi**2) * p.crossover_speed / v_min if v_min > 0 else None
    if model == "auto":
        if inertia <= error_target:
            pl.model = "quasistatic"
            pl.law = "bingham"
            pl.dropped = {
                "normal inertia": 0.0,
                "tangential inertia": inertia,
                "regularisation (exact Bingham used)": 0.0,
            }
        else:
            pl.model = "reduced"
            pl.dropped = {"normal inertia": 0.0}
            pl.reasons.append(f"tangential inertia would cost ~{inertia:.2g} > target {error_target:g}")
    else:
        pl.law = "bingham" if model == "quasistatic" else "arctan"
        if model == "quasistatic":
            pl.dropped = {"normal inertia": 0.0, "tangential inertia": inertia}
        elif model == "reduced":
            pl.dropped = {"normal inertia": 0.0}
    if pl.law == "arctan":
        pl.dropped["exact Bingham stick (arctan, v_c)"] = regular
    return pl


def state_scales(p: Parameters, normal_force, drive_speed) -> dict:
    """Typical sizes of the state variables, from steady sliding, for error control.

    ``x1``: spring extension (m), ``v``: speed (m/s), ``z``: depth (m).
    """
    st = steady.steady_state(p, normal_force, drive_speed)
    return {
        "x1": max(abs(float(st.spring_extension)), 1e-12),
        "v": drive_speed,
        "z": max(float(st.penetration_depth), float(p.z0)),
    }


def initial_state(p: Parameters, normal_force, drive_speed, start="steady", perturbation=0.01):
    """``(x1, x2, z, z_dot)``: steady sliding with the spring stretched by ``perturbation``,
    or ``start="rest"``: spring relaxed, tip at rest at the steady depth."""
    st = steady.steady_state(p, normal_force, drive_speed)
    z = float(st.penetration_depth)
    if start == "steady":
        return np.array([float(st.spring_extension) * (1 + perturbation), 0.0, z, 0.0])
    if start == "rest":
        return np.array([0.0, -drive_speed, z, 0.0])
    raise ParameterError("start", start, "'steady' or 'rest'")


def simulate(
    p: Parameters,
    normal_force,
    drive_speed,
    duration,
    model="auto",
    sample_rate=10e3,
    rtol=None,
    error_target=1e-4,
    start="steady",
    perturbation=0.01,
    y0=None,
    max_steps=50_000_000,
) -> Trajectory:
    if model not in MODELS:
        raise ParameterError("model", model, "one of " + ", ".join(MODELS))
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration", duration, "a finite number > 0 s")
    if not (1.0 <= sample_rate <= 1e7):
        raise ParameterError("sample_rate", sample_rate, "a number from 1 to 1e7 Hz")
    pl = plan(p, normal_force, drive_speed, duration, error_target, model, sample_rate)
    tier = kernels.TIER_CODES[pl.model]
    law = material.LAWS[pl.law]
    k = kernel_vector(p, normal_force, drive_speed, law)
    if y0 is None:
        y0 = initial_state(p, normal_force, drive_speed, start, perturbation)
    y0 = np.asarray(y0, dtype=float)
    n = kernels.SIZE[tier]
    if tier == kernels.FULL:
        ys = y0[:4]
    elif tier == kernels.REDUCED:
        ys = y0[:3]
    else:
        ys = y0[[0, 2]]
    y = np.concatenate([ys, [0.0, 0.0]])
    rtol = rtol if rtol is not None else max(min(error_target * 1e-2, 1e-6), 1e-12)
    sc = state_scales(p, normal_force, drive_speed)
    scales = {
        kernels.FULL: [sc["x1"], sc["v"], sc["z"], sc["v"]],
        kernels.REDUCED: [sc["x1"], sc["v"], sc["z"]],
        kernels.QUASISTATIC: [sc["x1"], sc["z"]],
    }[tier]
    atol = np.array(scales) * rtol
    n_out = int(math.floor(duration * sample_rate + 1e-9)) + 1
    t_out = np.arange(n_out) / sample_rate
    y_out = np.full((n_out, n + 2), np.nan)
    stats = np.zeros(rodas.N_STATS, dtype=np.int64)
    e0 = kernels.mechanical_energy(tier, y, k)
    t_start = time.perf_counter()
    if tier == kernels.QUASISTATIC:
        status, _, k_out, _ = dopri.dopri_integrate(
            y,
            0.0,
            duration,
            t_out,
            0,
            y_out,
            k,
            rtol,
            atol,
            n,
            1e-6,
            duration,
            max_steps,
            stats,
            kernels.MODE_AUTO,
        )
    else:
        status, _, k_out = rodas.rodas_integrate(
            tier, y, 0.0, duration, t_out, 0, y_out, k, rtol, atol, n, 1e-7, duration, max_steps, stats
        )
    seconds = time.perf_counter() - t_start
    if status != rodas.OK or k_out != n_out or not np.all(np.isfinite(y_out)):
        raise SolverError(
            f"{pl.model} integration failed at rtol {rtol:g}: "
            f"{rodas.STATUS_TEXT.get(status, 'incomplete output')}"
        )
    work = y[n]
    diss = y[n + 1]
    e1 = kernels.mechanical_energy(tier, y, k)
    residual = abs(work - diss - (e1 - e0)) / max(abs(work), 1e-300)
    x1 = y_out[:, 0]
    if tier == kernels.QUASISTATIC:
        z = y_out[:, 1]
        v = kernels.quasistatic_speeds(x1, z, k)
    else:
        z = y_out[:, 2]
        v = y_out[:, 1] + drive_speed
    from .scene import domain_warnings

    warnings = domain_warnings(p, float(np.max(z)), what="largest penetration depth")
    st = {
        "steps": int(stats[0]),
        "rejected": int(stats[1]),
        "rhs_evaluations": int(stats[2]),
        ("events" if tier == kernels.QUASISTATIC else "jacobians"): int(stats[3]),
        "rtol": rtol,
    }
    return Trajectory(
        time=t_out,
        spring_extension=x1,
        sliding_speed=v,
        penetration_depth=z,
        lateral_force=-p.k_l * x1,
        plan=pl,
        energy_residual=float(residual),
        stats=st,
        seconds=seconds,
        warnings=warnings,
    )


def analyse(tr: Trajectory) -> dict:
    """Regime and limit-cycle numbers over the second half of a run."""
    n = tr.time.size
    half = slice(n // 2, None)
    fl = tr.lateral_force[half]
    z = tr.penetration_depth[half]
    t = tr.time[half]
    q = fl.size // 2
    amp3 = float(np.ptp(fl[:q])) if q > 1 else 0.0
    amp4 = float(np.ptp(fl[q:])) if q > 1 else 0.0
    mean = float(np.mean(np.abs(fl))) or 1e-300
    sustained = amp4 > 1e-6 * mean and amp4 >= 0.98 * amp3
    period = None
    if sustained:
        m = 0.5 * (fl.max() + fl.min())
        up = np.nonzero((fl[:-1] < m) & (fl[1:] >= m))[0]
        if up.size >= 2:
            # linear interpolation of the crossing times
            tc = t[up] + (m - fl[up]) / (fl[up + 1] - fl[up]) * (t[up + 1] - t[up])
            period = float(np.median(np.diff(tc)))
    return {
        "regime": "stick-slip" if sustained else "steady",
        "period_s": period,
        "lateral_force_min_N": float(fl.min()),
        "lateral_force_max_N": float(fl.max()),
        "depth_min_m": float(z.min()),
        "depth_max_m": float(z.max()),
        "amplitude_growth": (amp4 / amp3) if amp3 > 0 else None,
    }
