"""What an experimenter computes from recorded channels: regime, period, excursions.

Only the measured channels are used (never the simulator's truth), so the
same functions judge a real instrument's data.  The criterion for
stick-slip, over the second half of a record:

1. smooth the lateral force over 10 ms (a moving average) to take out the
   head noise and the loop's kHz chatter;
2. take out the straight line fitted to it (the slow drift of the heads and
   of the load they hold);
3. stick-slip when the peak-to-peak of what is left exceeds both 8% of the
   mean force and thirty times the noise (the rms of the raw signal about
   the smoothed one), and the oscillation is sustained: the peak-to-peak of
   the last quarter is at least 70% of that of the third.

Head noise in the loop makes the load, and so the friction, wander: at
sub-mN loads by a few percent, or 8-17 times the noise over a 5 s record
(measured on the ``fig6`` instrument), while stick-slip away from the
stability boundary stands 200-900 times above the noise.  The two
thresholds sit between those.
"""

from __future__ import annotations

import numpy as np


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Moving average over ``n`` samples (same length, edges shortened)."""
    if n <= 1 or x.size < n:
        return x.copy()
    c = np.cumsum(np.insert(x, 0, 0.0))
    mid = (c[n:] - c[:-n]) / n
    pad_l = (n - 1) // 2
    pad_r = x.size - mid.size - pad_l
    return np.concatenate([np.full(pad_l, mid[0]), mid, np.full(pad_r, mid[-1])])


def detrend(x: np.ndarray) -> np.ndarray:
    """``x`` less the straight line fitted to it by least squares."""
    if x.size < 2:
        return x.copy()
    t = np.arange(x.size, dtype=float)
    slope, intercept = np.polyfit(t, x, 1)
    return x - (slope * t + intercept)


def regime(lateral_force: np.ndarray, sample_rate: float, whole: bool = False) -> dict:
    """``{"regime", "period_s", "amplitude_N", "noise_N"}`` of the second half of a record.

    ``whole``: the record given is already the part to judge.
    """
    half = lateral_force if whole else lateral_force[lateral_force.size // 2 :]
    n = max(1, int(round(10e-3 * sample_rate)))
    s = smooth(half, n)
    noise = float(np.std(half - s))
    mean = float(np.mean(np.abs(s))) if s.size else 0.0
    s = detrend(s)
    q = s.size // 2
    amp3 = float(np.ptp(s[:q])) if q > 1 else 0.0
    amp4 = float(np.ptp(s[q:])) if q > 1 else 0.0
    big = amp4 > max(0.08 * mean, 30.0 * noise)
    sustained = amp4 >= 0.7 * amp3
    slip = bool(big and sustained)
    period = None
    if slip:
        m = 0.5 * (s.max() + s.min())
        up = np.nonzero((s[:-1] < m) & (s[1:] >= m))[0]
        if up.size >= 2:
            frac = (m - s[up]) / (s[up + 1] - s[up])
            period = float(np.median(np.diff(up + frac))) / sample_rate
    return {
        "regime": "stick-slip" if slip else "steady",
        "period_s": period,
        "amplitude_N": amp4,
        "noise_N": noise,
    }


def normal_force_excursion(normal_force: np.ndarray, setpoint: float, whole: bool = False) -> float:
    """``max |F_n - setpoint| / setpoint`` over the second half (1) (``whole``: over all given)."""
    half = normal_force if whole else normal_force[normal_force.size // 2 :]
    return float(np.max(np.abs(half - setpoint)) / setpoint)


__all__ = ["regime", "normal_force_excursion", "smooth", "detrend"]
