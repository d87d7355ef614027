"""What a trajectory shows: the regime and the limit cycle, and differences between runs."""

from __future__ import annotations

import numpy as np
from lfa_driver.analysis import loading_transient, slowest_time, too_short


def relative_difference(a, b) -> float:
    """Largest ``|a - b|`` relative to the range of ``b`` (1e-3 of its size if ``b`` is flat)."""
    scale = max(float(np.ptp(b)), 1e-3 * float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


def analyse(tr) -> dict:
    """Regime and limit-cycle numbers over the second half of a run (a :class:`~.run.Trajectory`).

    ``regime`` is "undetermined" (and ``regime_why`` says why) when the run is too short to
    tell: after its loading transient it must last twice the transient and twice the slowest
    growth or decay time of steady sliding from the linear analysis (the rule of ``lfa-sim run``
    and the acquisition scripts, :func:`lfa_driver.analysis.too_short`)."""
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
    rate = (n - 1) / float(tr.time[-1] - tr.time[0]) if n > 1 else 1.0
    start = loading_transient(tr.lateral_force, rate)
    lam = getattr(tr.plan, "slow_eigenvalue", None)
    slowest = slowest_time([lam]) if lam is not None else None
    why = too_short((n - start) / rate, start / rate, slowest)
    return {
        "regime": "undetermined" if why else ("stick-slip" if sustained else "steady"),
        "regime_why": why,
        "slowest_time_s": slowest,
        "period_s": period,
        "lateral_force_min_N": float(fl.min()),
        "lateral_force_max_N": float(fl.max()),
        "depth_min_m": float(z.min()),
        "depth_max_m": float(z.max()),
        "amplitude_growth": (amp4 / amp3) if amp3 > 0 else None,
    }


__all__ = ["analyse", "relative_difference"]
