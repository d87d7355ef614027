"""Velocity steps on the classical rate-and-state spring-slider, on the compiled Radau IIA.

The load point moves at a piecewise-constant speed (``speeds[i]`` from ``times[i]``), a
spring of stiffness ``k`` pulls the slider, and the contact's friction is ``mu F_n``
(:mod:`lfa_sim.physics.rate_state`).  Without inertia (the quasistatic tier) the
slider's speed follows from the logarithmic law's inverse; with it (``model="inertial"``)
the slider has the contact's mass ``m`` and the law's regularised form.  The contact starts
in steady sliding at ``initial_speed`` (by default the first load-point speed), as rsfmodel
starts at its reference speed.

Runaway, where the slider's speed grows without bound, ends the run with ``status =
"runaway"``, its time and a message; the arrays then hold the samples before it, each a
value the equations give, never a placeholder.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..numerics import kernels, radau, toolbox
from ..numerics.toolbox import N_STATS, S_JAC, S_REJECTED, S_RHS, S_STEPS
from ..physics import rate_state as rs
from ..physics.parameters import I_FN, I_KL, I_VS, Parameters, kernel_vector

MODELS = ("quasistatic", "inertial")
#: samples integrated between checks for runaway
CHUNK = 2000


@dataclass
class VelocityStepRun:
    """The result of :func:`velocity_steps` (SI units; ``states`` has a column per state variable)."""

    time: np.ndarray  # s
    load_point_displacement: np.ndarray  # m
    slider_displacement: np.ndarray  # m
    friction: np.ndarray  # 1 (mu = F_l / F_n)
    slider_velocity: np.ndarray  # m/s
    states: np.ndarray  # s
    lateral_force: np.ndarray  # N
    status: str = "ok"  # or "runaway"
    message: str = ""
    runaway_time: float = math.nan  # s
    stats: dict = field(default_factory=dict)
    seconds: float = 0.0  # solve time (s)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def load_point(times, speeds, t):
    """Load-point speed (m/s) and displacement (m) at times ``t``: ``speeds[i]`` from ``times[i]``."""
    times = np.asarray(times, float)
    speeds = np.asarray(speeds, float)
    t = np.asarray(t, float)
    idx = np.searchsorted(times, t, side="right") - 1
    idx = np.clip(idx, 0, speeds.size - 1)
    start = np.concatenate([[0.0], np.cumsum(np.diff(times) * speeds[:-1])])
    return speeds[idx], start[idx] + speeds[idx] * (t - times[idx])


@dataclass(frozen=True)
class LoadPoint:
    """The load point's history: ``speeds`` (m/s) from ``times`` (s, the first 0) until
    ``duration`` (s), sampled at ``sample_rate`` (Hz) on the grid ``k / sample_rate``."""

    speeds: tuple
    times: tuple
    duration: float
    sample_rate: float = 100.0


def _check(params, normal_force, stiffness, load, model, rtol):
    speeds, times, duration, sample_rate = load.speeds, load.times, load.duration, load.sample_rate
    if not rs.is_rate_state(params.law):
        raise ParameterError("contact.law", params.law, f"a rate-and-state law ({', '.join(rs.CODES)})")
    if model not in MODELS:
        raise ParameterError("model", model, f"one of {', '.join(MODELS)}")
    for name, value in (("normal_force", normal_force), ("stiffness", stiffness)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(name, value, "a finite number > 0")
    speeds = np.asarray(speeds, float)
    times = np.asarray(times, float)
    if speeds.ndim != 1 or speeds.size < 1 or speeds.shape != times.shape:
        raise ParameterError("speeds", speeds.tolist(), "one speed per step time")
    if not np.all(np.isfinite(speeds)) or np.any(speeds <= 0):
        raise ParameterError("speeds", speeds.tolist(), "load-point speeds > 0 m/s")
    if times[0] != 0.0 or np.any(np.diff(times) <= 0):
        raise ParameterError("times", times.tolist(), "step times rising from 0 s")
    if not (math.isfinite(duration) and duration > times[-1]):
        raise ParameterError("duration", duration, f"a time after the last step ({times[-1]:g} s)")
    if not (math.isfinite(rtol) and 1e-14 <= rtol <= 0.1):
        raise ParameterError("rtol", rtol, "a relative tolerance from 1e-14 to 0.1")
    if not (math.isfinite(sample_rate) and sample_rate > 0 and duration * sample_rate <= 5e7):
        raise ParameterError("sample_rate", sample_rate, "> 0 Hz, at most 5e7 samples in all")
    return speeds, times


def velocity_steps(
    params: Parameters,
    normal_force: float,
    stiffness: float,
    load: LoadPoint,
    model: str = "quasistatic",
    rtol: float = 1e-10,
    initial_speed: float | None = None,
    runaway_speed: float | None = None,
) -> VelocityStepRun:
    """Load-point velocity steps on the spring-slider; samples on the grid ``k / sample_rate``.

    ``normal_force`` (N) and ``stiffness`` (N/m, the spring between load point and slider);
    ``load`` the load point's speeds and the output grid (:class:`LoadPoint`).  ``runaway_speed``
    (m/s, default 1e4 times the largest load-point speed): a slider faster than that has run
    away (the spring cannot stop it), and the run ends there.
    """
    speeds, times = _check(params, normal_force, stiffness, load, model, rtol)
    duration, sample_rate = float(load.duration), float(load.sample_rate)
    v_init = float(speeds[0] if initial_speed is None else initial_speed)
    v_run = float(runaway_speed if runaway_speed is not None else 1e4 * speeds.max())
    tier = kernels.RS_QUASISTATIC if model == "quasistatic" else kernels.RS_INERTIAL
    n = kernels.SIZE[tier]
    p = kernel_vector(params, normal_force, float(speeds[0]), rs.CODES[params.law])
    p[I_KL] = stiffness
    p[I_FN] = normal_force
    mu_ss, th1, th2 = rs.steady_state(params, v_init)
    y = np.zeros(n + 2)
    y[0] = -float(mu_ss) * normal_force / stiffness
    if model == "quasistatic":
        y[1], y[2] = th1, th2
    else:
        y[1] = v_init - speeds[0]
        y[2], y[3] = th1, th2
    # the tolerances: the spring's stretch on the scale of a's share of the force, speed, states
    scale_x = max(params.a, 1e-3) * normal_force / stiffness
    v_scale = float(speeds.max())
    th_scale = [params.d_c / v_scale, params.d_c2 / v_scale]
    atol = np.array([scale_x] + ([] if model == "quasistatic" else [v_scale]) + th_scale) * rtol
    n_samples = int(math.floor(duration * sample_rate + 1e-9)) + 1
    y_out = np.empty((n_samples, n), order="F")  # column-major, as Run's (one compile of Radau)
    stats = np.zeros(N_STATS, np.int64)
    ext = np.array([math.inf, -math.inf])
    srate = float(sample_rate)
    bounds = list(times[1:]) + [float(duration)]
    k_out = 0
    h = 1e-3 / srate
    status, message, t_run = "ok", "", math.nan
    tick = _time.perf_counter()
    t = 0.0
    seg = 0
    while seg < len(bounds) and status == "ok":
        p[I_VS] = speeds[seg]
        t_end = bounds[seg]
        while t < t_end:
            t_next = min(t_end, (k_out + CHUNK) / srate) if k_out + CHUNK < n_samples else t_end
            k_before = k_out
            r = radau.radau_run(
                tier, y, t, t_next, 0.0, srate, k_out, y_out, p, rtol, atol, n, h, t_next - t,
                10_000_000, stats, ext,
            )  # fmt: skip
            k_out = r.k_out
            v_max, k_bad = _fastest(tier, y_out, k_before, k_out, p, v_run)
            if k_bad >= 0 or r.status != toolbox.OK:
                status = "runaway"
                k_out = k_bad if k_bad >= 0 else k_out
                t_run = k_out / srate if k_bad >= 0 else float(r.t)
                why = (
                    f"the slider's speed exceeded {v_run:.3g} m/s"
                    if k_bad >= 0
                    else f"the integration stopped ({toolbox.STATUS_TEXT.get(r.status, 'failed')})"
                )
                message = (
                    f"runaway at t = {t_run:.6g} s: {why}; the spring (k = {stiffness:.4g} N/m) is "
                    f"below the critical stiffness or the step too large to be caught "
                    f"(k_c = {rs.critical_stiffness(params, normal_force):.4g} N/m)"
                )
                break
            h, t = r.h, t_next
        seg += 1
    seconds = _time.perf_counter() - tick
    y_out = y_out[:k_out]
    tt = np.arange(k_out) / srate
    vlp, xlp = load_point(times, speeds, tt)
    x1 = y_out[:, 0]
    if model == "quasistatic":
        th = y_out[:, 1:3]
        v = _qs_speeds(y_out, p)
    else:
        th = y_out[:, 2:4]
        v = y_out[:, 1] + vlp
    ncol = 1 if params.b2 == 0.0 else 2
    fl = -stiffness * x1
    return VelocityStepRun(
        time=tt,
        load_point_displacement=xlp,
        slider_displacement=xlp + x1 - x1[0] if k_out else xlp,
        friction=fl / normal_force,
        slider_velocity=v,
        states=th[:, :ncol].copy(),
        lateral_force=fl,
        status=status,
        message=message,
        runaway_time=t_run,
        stats={
            "steps": int(stats[S_STEPS]),
            "rejected": int(stats[S_REJECTED]),
            "rhs_evaluations": int(stats[S_RHS]),
            "jacobians": int(stats[S_JAC]),
            "rtol": rtol,
            "method": "radau",
            "model": model,
        },
        seconds=seconds,
    )


def _qs_speeds(y_out, p):
    """The quasistatic tier's speeds (m/s) along its states (the law's one compiled inverse)."""
    x1 = np.ascontiguousarray(y_out[:, 0])
    return rs.quasistatic_speeds(x1, y_out[:, 1].copy(), y_out[:, 2].copy(), p, False, np.zeros(x1.size))


def _fastest(tier, y_out, k0, k1, p, v_run):
    """``(largest speed, first sample index above v_run or -1)`` among ``y_out[k0:k1]``."""
    if k1 <= k0:
        return 0.0, -1
    block = y_out[k0:k1]
    if tier == kernels.RS_QUASISTATIC:
        v = _qs_speeds(block, p)
    else:
        v = block[:, 1] + p[I_VS]
    bad = np.flatnonzero(~np.isfinite(v) | (np.abs(v) > v_run))
    if bad.size:
        return math.inf, k0 + int(bad[0])
    return float(np.max(np.abs(v))), -1


__all__ = ["velocity_steps", "VelocityStepRun", "LoadPoint", "load_point", "MODELS"]
