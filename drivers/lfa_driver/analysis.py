"""What an experimenter computes from measured channels: the regime of a slide.

numpy only, and only the measured channels (never a simulator's truth), so that
the same function judges a real instrument's data, in the acquisition scripts
and in ``lfa-sim run`` alike.

A record is judged on its **sliding part after the loading transient**:

1. the sliding part is where the stage moves at (more than half) its top speed,
   from the stage position, smoothed over 10 ms;
2. the loading transient is the stage travel until the lateral force (smoothed
   over 10 ms) first reaches 90% of its largest value in the sliding part: the
   springs loading up to the first static peak, or to steady friction;
3. what follows must last at least twice the transient, 0.2 s, and twice the
   slowest growth or decay time of steady sliding when the caller knows it (the
   linear analysis's: a run shorter than that has not shown whether its
   oscillation grows or dies); otherwise the regime is ``undetermined``, with
   the reason (:func:`too_short`, the rule ``lfa-sim simulate`` applies too);
4. its second half is judged, unless a flag says the measured F_l is not the
   force there (the lateral head past its peak, its ADC over range, the tip
   out of contact): then ``undetermined``, and why.  Judging it (the first slip, down from the static peak, is
   transient too): take out the straight line fitted to it (the slow drift of
   the heads and of the load they hold); stick-slip when the peak-to-peak left
   exceeds both 8% of the mean force and thirty times the noise (the rms of
   the raw signal about the smoothed one), and the oscillation is sustained:
   the peak-to-peak of the second half is at least 70% of that of the first.

Head noise in the loop makes the load, and so the friction, wander: at sub-mN
loads by a few percent, or 8-17 times the noise over a 5 s record, while
stick-slip away from the stability boundary stands 200-900 times above the
noise.  The two thresholds sit between those.
"""

from __future__ import annotations

import numpy as np

SMOOTH = 10e-3  # s
LOADED = 0.9  # of the largest smoothed lateral force: the end of the loading transient
MIN_JUDGED = 0.2  # s
#: flag bits (``describe()["flags"]``) under which the measured F_l does not say the force
UNRELIABLE = {
    1: "the lateral ADC is over its range",
    4: "the lateral head reads at or past its peak (the S-curve no longer says the deflection)",
    128: "the tip is out of contact",
}


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Moving average over ``n`` samples (same length, the edges held)."""
    x = np.asarray(x, dtype=float)
    if n <= 1 or x.size < n:
        return x.copy()
    c = np.cumsum(np.insert(x, 0, 0.0))
    mid = (c[n:] - c[:-n]) / n
    left = (n - 1) // 2
    return np.concatenate([np.full(left, mid[0]), mid, np.full(x.size - mid.size - left, mid[-1])])


def detrend(x: np.ndarray) -> np.ndarray:
    """``x`` less the straight line fitted to it by least squares."""
    if x.size < 2:
        return x.copy()
    t = np.arange(x.size, dtype=float)
    slope, intercept = np.polyfit(t, x, 1)
    return x - (slope * t + intercept)


def sliding_part(stage_position: np.ndarray, sample_rate: float) -> slice | None:
    """The samples where the stage moves at more than half its top speed (first to last);
    None if it does not move."""
    p = np.asarray(stage_position, dtype=float)
    n = max(1, int(round(SMOOTH * sample_rate)))
    if p.size < 2 * n + 2:
        return None
    v = smooth(np.gradient(p) * sample_rate, n)
    top = float(np.max(np.abs(v)))
    if not np.isfinite(top) or top <= 0.0:
        return None
    moving = np.nonzero(np.abs(v) > 0.5 * top)[0]
    # the stage moving at all: a micrometre over the record (far above the stage's noise, none)
    if moving.size < 2 or abs(p[moving[-1]] - p[moving[0]]) < 1e-6:
        return None
    return slice(int(moving[0]), int(moving[-1]) + 1)


def oscillation(lateral_force: np.ndarray, sample_rate: float) -> dict:
    """Step 4 on a part already chosen: ``regime`` (steady or stick-slip), ``period_s``,
    ``amplitude_N``, ``noise_N``."""
    x = np.asarray(lateral_force, dtype=float)
    n = max(1, int(round(SMOOTH * sample_rate)))
    s = smooth(x, n)
    noise = float(np.std(x - s)) if x.size else 0.0
    mean = float(np.mean(np.abs(s))) if s.size else 0.0
    s = detrend(s)
    q = s.size // 2
    a1 = float(np.ptp(s[:q])) if q > 1 else 0.0
    a2 = float(np.ptp(s[q:])) if q > 1 else 0.0
    slip = bool(a2 > max(0.08 * mean, 30.0 * noise) and a2 >= 0.7 * a1)
    period = None
    if slip:
        m = 0.5 * (s.max() + s.min())
        up = np.nonzero((s[:-1] < m) & (s[1:] >= m))[0]
        if up.size >= 2:
            frac = (m - s[up]) / (s[up + 1] - s[up])
            period = float(np.median(np.diff(up + frac))) / sample_rate
    regime = "stick-slip" if slip else "steady"
    return {"regime": regime, "period_s": period, "amplitude_N": a2, "noise_N": noise}


def too_short(after_s: float, transient_s: float, slowest_s: float | None = None) -> str:
    """Why ``after_s`` seconds after a loading transient of ``transient_s`` are too few to tell
    steady sliding from stick-slip ("" if they are enough): they must last twice the transient,
    :data:`MIN_JUDGED`, and twice ``slowest_s``, the slowest growth or decay time of steady
    sliding (1 / ``|Re|`` of the eigenvalue with the largest real part), if known."""
    need = max(2.0 * transient_s, MIN_JUDGED, 2.0 * slowest_s if slowest_s else 0.0)
    if after_s >= need:
        return ""
    parts = [f"twice the transient ({2 * transient_s:.3g} s)"] if transient_s > 0 else []
    parts.append(f"at least {MIN_JUDGED:g} s")
    if slowest_s:
        parts.append(f"twice the slowest growth or decay time of steady sliding ({2 * slowest_s:.3g} s)")
    after = (
        f"{after_s:.3g} s after a loading transient of {transient_s:.3g} s"
        if transient_s > 0
        else f"{after_s:.3g} s"
    )
    needs = f"telling steady sliding from stick-slip needs {need:.3g} s ({', '.join(parts)})"
    return f"{after}; {needs}: record or run longer"


def loading_transient(lateral_force: np.ndarray, sample_rate: float) -> int:
    """The samples of a slide's loading transient: until the lateral force (smoothed over
    :data:`SMOOTH`) first reaches :data:`LOADED` of its largest value (the springs loaded up
    to the first static peak, or to steady friction)."""
    f = smooth(np.asarray(lateral_force, dtype=float), max(1, int(round(SMOOTH * sample_rate))))
    if f.size == 0:
        return 0
    top = float(np.max(np.abs(f)))
    loaded = np.nonzero(np.abs(f) >= LOADED * top)[0]
    return int(loaded[0]) if loaded.size else f.size


def slowest_time(eigenvalues) -> float | None:
    """The slowest growth or decay time of steady sliding (s), 1 / ``|Re lambda|`` of the eigenvalue
    with the largest real part (None if there are none; inf at the stability boundary)."""
    lam = np.asarray(eigenvalues, dtype=complex)
    if lam.size == 0:
        return None
    re = float(np.max(lam.real))
    return float("inf") if re == 0.0 else 1.0 / abs(re)


def regime(data: dict, sample_rate: float, slowest_s: float | None = None) -> dict:
    """The regime of a record (``data``: channel name -> array, with ``lateral_force`` and
    ``stage_position``, and ``flags`` if there are any, as ``LFA.acquire`` returns them);
    ``slowest_s``: the slowest growth or decay time of steady sliding, if known (s).

    Returns ``regime`` ("steady", "stick-slip" or "undetermined"), ``why`` (for undetermined),
    ``period_s``, ``amplitude_N``, ``noise_N``, ``judged_s`` (the seconds judged: the end of the
    record) and ``transient_s`` (the loading transient found).
    """
    fl = np.asarray(data["lateral_force"], dtype=float)
    out = {"regime": "undetermined", "why": "", "period_s": None, "amplitude_N": None, "noise_N": None,
           "judged_s": 0.0, "transient_s": None}  # fmt: skip
    part = sliding_part(data["stage_position"], sample_rate)
    if part is None:
        out["why"] = "the stage does not slide in this record"
        return out
    start = loading_transient(fl[part], sample_rate)
    transient = start / sample_rate
    left = (fl[part].size - start) / sample_rate
    out["transient_s"] = transient
    out["why"] = too_short(left, transient, slowest_s)
    if out["why"]:
        return out
    rest = fl[part][start:]
    judged = rest[rest.size // 2 :]  # the first slip (from the static peak) is transient too
    if "flags" in data:
        flags = np.asarray(data["flags"]).astype(np.int64)[part][start:][rest.size // 2 :]
        for bit, what in UNRELIABLE.items():
            share = float(np.mean((flags & bit) != 0)) if flags.size else 0.0
            if share > 0.0:
                out["why"] = f"{what} in {100 * share:.3g}% of the samples judged"
                return out
    out.update(oscillation(judged, sample_rate))
    out["judged_s"] = judged.size / sample_rate
    return out


__all__ = [
    "regime",
    "oscillation",
    "sliding_part",
    "smooth",
    "detrend",
    "too_short",
    "slowest_time",
    "loading_transient",
]
