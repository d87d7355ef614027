"""A velocity step on the rate-and-state spring-slider: lfa-sim against scipy, at equal error.

rsfmodel is the code friction labs use for this; it does not install from the package registry
here, so the baseline is what a user writes with scipy on the same equations: ``solve_ivp``
with DOP853 (rsfmodel's equations are not stiff at its examples' parameters; LSODA, which
rsfmodel's ``odeint`` wraps, is measured too) and a numpy right-hand side in ``(mu, theta)``.
Each method runs at a ladder of tolerances; its error is the largest ``|mu - mu_ref|`` on the
output grid against scipy's Radau at rtol 1e-13, and the times to reach 1e-6, 1e-8 and 1e-10
are read off each method's work-precision curve (median of repeats, side by side in one run).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..physics.parameters import Parameters
from ..trajectory.rate_state import LoadPoint, velocity_steps

#: rsfmodel's velocity-step examples (aging law, one state; slip law, one state), in SI with F_n = 1 N
CASES = {
    "aging": dict(a=0.005, b=0.01, d_c=10e-6, k=1e3),
    "slip": dict(a=0.01, b=0.005, d_c=10e-6, k=1e3),
}
TARGETS = (1e-6, 1e-8, 1e-10)


def _scipy_run(law, c, t_eval, method, rtol):
    from scipy.integrate import solve_ivp

    a, b, dc, k = c["a"], c["b"], c["d_c"], c["k"]

    def rhs(t, w, vlp):
        mu, th = w
        with np.errstate(invalid="ignore", over="ignore"):  # a trial step the control rejects
            v = 1e-6 * np.exp((mu - 0.6 - b * np.log(1e-6 * th / dc)) / a)
            x = v * th / dc
            return [k * (vlp - v), 1.0 - x if law == "aging" else -x * np.log(x)]

    kw = dict(method=method, rtol=rtol, atol=rtol * 1e-3)
    s1 = solve_ivp(rhs, (0.0, 10.0), [0.6, dc / 1e-6], args=(1e-6,), **kw)
    s2 = solve_ivp(rhs, (10.0, 40.0), s1.y[:, -1], args=(1e-5,), t_eval=t_eval[t_eval >= 10.0], **kw)
    return np.concatenate([np.full(int(np.sum(t_eval < 10.0)), 0.6), s2.y[0]])


def _lfa_run(law, c, rtol, rate):
    p = Parameters(law=law, mu0=0.6, a=c["a"], b=c["b"], d_c=c["d_c"], v_ref=1e-6)
    r = velocity_steps(p, 1.0, c["k"], LoadPoint((1e-6, 1e-5), (0.0, 10.0), 40.0, rate), "quasistatic", rtol)
    return r.friction


def _timed(fn, repeats):
    out, times = None, []
    for _ in range(repeats):
        tick = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - tick)
    return out, float(np.median(times))


def _at_error(points, target):
    """Seconds to reach ``target`` on a curve of (error, seconds), interpolated in log-log; None
    if the curve never gets there."""
    pts = sorted((e, s) for e, s in points if e > 0 and math.isfinite(e))
    if not pts or pts[0][0] > target:
        return None
    for (e0, s0), (e1, s1) in zip(pts, pts[1:]):
        if e0 <= target <= e1:
            w = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(s0) + w * (math.log(s1) - math.log(s0)))
    return pts[-1][1] if pts[-1][0] <= target else None


def velocity_step_bench(repeats: int = 5, rate: float = 100.0, progress=None) -> dict:
    """Work-precision of a velocity step (40 s on a ``rate`` Hz grid) for each case."""
    from scipy.integrate import solve_ivp  # noqa: F401 - fail early without scipy

    t_eval = np.arange(int(40.0 * rate) + 1) / rate
    out = {"cases": {}, "repeats": repeats, "sample_rate_Hz": rate, "targets": list(TARGETS)}
    for law, c in CASES.items():
        _lfa_run(law, c, 1e-6, rate)  # compiled once
        ref = _scipy_run(law, c, t_eval, "Radau", 1e-13)
        curves = {}
        for name, tols in (("lfa-sim", (1e-4, 1e-6, 1e-8, 1e-10, 1e-12)),
                           ("DOP853", (1e-4, 1e-6, 1e-8, 1e-10, 1e-12)),
                           ("LSODA", (1e-4, 1e-6, 1e-8, 1e-10, 1e-12))):  # fmt: skip
            pts = []
            for tol in tols:
                if name == "lfa-sim":
                    mu, s = _timed(lambda tol=tol, law=law, c=c: _lfa_run(law, c, tol, rate), repeats)
                else:
                    mu, s = _timed(
                        lambda tol=tol, m=name, law=law, c=c: _scipy_run(law, c, t_eval, m, tol), repeats
                    )
                pts.append((float(np.max(np.abs(mu - ref))), s))
                if progress:
                    progress(f"{law} {name} rtol {tol:g}: error {pts[-1][0]:.2e}, {s * 1e3:.2f} ms")
            curves[name] = pts
        at = {name: {f"{t:g}": _at_error(pts, t) for t in TARGETS} for name, pts in curves.items()}
        ratio = {}
        for base in ("DOP853", "LSODA"):
            ratio[base] = {
                k: (at[base][k] / at["lfa-sim"][k] if at[base][k] and at["lfa-sim"][k] else None)
                for k in at["lfa-sim"]
            }
        out["cases"][law] = {"curves": curves, "seconds_at_error": at, "speedup": ratio}
    return out


__all__ = ["velocity_step_bench", "CASES"]
