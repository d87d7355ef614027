"""Where the tip touches the film, found as a real instrument finds it: from the measured signals.

The depth channel is the piezo monitor's extension less the measured normal deflection, with
its zero at the contact point.  :class:`ContactFinder` finds that point at every approach from
the measured normal force and piezo monitor only (never the simulator's truth):

1. **the noise first**: the mean and the spread of the normal force, averaged over
   :data:`SMOOTH` samples, from the free tip before the approach (or, if the tip had not been
   parked long enough, from the approach's first :data:`BASELINE` samples);
2. **a threshold from it**: :data:`SIGMAS` spreads above that mean (at least :data:`FLOOR`);
3. **confirmed over a window**: the averaged force stays above the threshold for
   :data:`CONFIRM` samples, and over them the force rises with the extension (a slope of
   force against the piezo monitor's extension at least :data:`T_SLOPE` of its standard errors
   above zero; the free tip's force does not change with the extension);
4. **the onset**: the hinge of a least-squares fit of the force in time (the piezo moves at
   the approach speed), a level and then a line rising from it, from :data:`HINGE` samples
   before the confirming window to :data:`POST` after it (or until the force passes half the
   setpoint, where the loop takes over); the zero is the free approach's depth signal (a line through the
   :data:`FIT` samples before the onset) at the onset.

With the default heads (10 nm of white noise per sample on a 1000 N/m spring: 10 uN) the
threshold is about 12 uN and the onset is found within a few nanometres of indentation.
"""

from __future__ import annotations

import numpy as np

SMOOTH = 20  # samples of the moving average the thresholds apply to
SIGMAS = 5.0  # the threshold, in spreads of the averaged force above its free mean
FLOOR = 1e-6  # N: the least threshold above the free mean (a noiseless instrument)
CONFIRM = 30  # samples the averaged force must stay above the threshold
T_SLOPE = 5.0  # the force-extension slope over them, in its standard errors above zero
BASELINE = 200  # samples of the approach taken as the free baseline if none came before
FIT = 300  # samples of the free approach before the onset the zero is fitted to
KEEP = 5000  # samples of the free tip kept for the next approach's baseline
CANDIDATES = 64  # windows looked at per block (the first ones above the threshold)
HINGE = 90  # samples before the confirming window the onset's fit spans
POST = 90  # ... and after it (while the force stays below half the setpoint)
#: samples of the approach kept: the span the onset's fit needs, the line before it and a block
TAIL = HINGE + CONFIRM + POST + FIT + 2 * SMOOTH + 2000


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving mean of ``n`` samples (the same length as ``x``; shorter at the ends)."""
    if x.size < n:
        return np.full(x.size, x.mean()) if x.size else x.copy()
    c = np.concatenate(([0.0], np.cumsum(x)))
    inner = (c[n:] - c[:-n]) / n
    head = n // 2
    return np.concatenate((np.full(head, inner[0]), inner, np.full(x.size - inner.size - head, inner[-1])))


class ContactFinder:
    """The contact point of each approach, from blocks of measured samples.

    :meth:`free` takes samples of the parked tip, :meth:`arm` starts an approach,
    :meth:`feed` takes its samples and returns ``(index, zero)`` once the contact is found
    (``index`` counts the samples fed since :meth:`arm`), None before.
    """

    def __init__(self):
        self._free = np.zeros(0)
        self.armed = False
        self.found: tuple | None = None  # (sample index since arm, zero of the depth signal)
        self._fn = np.zeros(0)
        self._raw = np.zeros(0)
        self._ext = np.zeros(0)
        self._baseline: tuple | None = None  # (mean, spread) of the averaged force
        self._setpoint = 0.0
        self._need = 0  # samples to wait for before looking again
        self._base = 0  # the index (since arm) of the buffers' first sample
        self.gave_up = False  # the approach ended without a contact found (see give_up)

    def free(self, fn: np.ndarray) -> None:
        """Normal force samples with the tip parked (retracted): the next baseline's."""
        self._free = np.concatenate((self._free, fn))[-KEEP:]

    def arm(self, setpoint: float) -> None:
        """An approach to ``setpoint`` (N) begins: its contact point is looked for anew."""
        self.armed, self.found, self.gave_up = True, None, False
        self._setpoint = float(setpoint)
        self._need, self._base = 0, 0
        self._fn, self._raw, self._ext = np.zeros(0), np.zeros(0), np.zeros(0)
        self._baseline = self._stats(self._free) if self._free.size >= BASELINE else None
        self._free = np.zeros(0)

    def disarm(self) -> None:
        self.armed = False
        self._fn, self._raw, self._ext = np.zeros(0), np.zeros(0), np.zeros(0)

    def give_up(self) -> None:
        """The approach is over (the loop holds the setpoint) and no contact was found: a setpoint
        below the threshold, or a sample that never rose; the depth's zero stays the last one."""
        self.disarm()
        self.gave_up = True

    @staticmethod
    def _stats(fn: np.ndarray) -> tuple:
        m = _moving_mean(fn, SMOOTH)
        inner = m[SMOOTH // 2 : m.size - SMOOTH // 2] if m.size > 2 * SMOOTH else m
        return float(np.mean(fn)), float(np.std(inner))

    def feed(self, fn: np.ndarray, raw_depth: np.ndarray, extension: np.ndarray) -> tuple | None:
        """Samples of the approach: the measured normal force (N), the depth signal without its
        zero (the piezo monitor's extension less the measured normal deflection, m) and the
        piezo monitor's extension (m).  ``(index, zero)`` when the contact is found."""
        if not self.armed or self.found is not None:
            return self.found
        self._fn = np.concatenate((self._fn, fn))
        self._raw = np.concatenate((self._raw, raw_depth))
        self._ext = np.concatenate((self._ext, extension))
        if self._baseline is None:
            if self._fn.size < BASELINE + CONFIRM:
                return None
            self._baseline = self._stats(self._fn[:BASELINE])
        self._trim()
        if self._base + self._fn.size < self._need:
            return None
        mean, spread = self._baseline
        threshold = mean + max(SIGMAS * spread, FLOOR)
        m = _moving_mean(self._fn, SMOOTH)
        above = m > threshold
        # a window of CONFIRM samples all above, whose centre's averages are complete
        usable = m.size - SMOOTH // 2
        run = np.convolve(above[:usable].astype(np.int64), np.ones(CONFIRM, np.int64), "valid")
        for start in np.flatnonzero(run == CONFIRM)[:CANDIDATES]:
            if self._rising(int(start)):
                if self._fn.size < start + CONFIRM + POST and m[-1] < 0.5 * self._setpoint:
                    self._need = self._base + int(start) + CONFIRM + POST  # the rise's fit wants more
                    return None
                onset = self._onset(int(start))
                self.found = (self._base + onset, self._zero(onset))
                self._fn, self._raw, self._ext = np.zeros(0), np.zeros(0), np.zeros(0)
                return self.found
        return None

    def _trim(self) -> None:
        """Keep the last :data:`TAIL` samples: an onset is found within them, and a slow approach
        (or one that never touches) costs no more each block than a fast one."""
        cut = self._fn.size - TAIL
        if cut > 0:
            self._fn, self._raw, self._ext = self._fn[cut:], self._raw[cut:], self._ext[cut:]
            self._base += cut

    def _rising(self, start: int) -> bool:
        """Whether the force rises with the extension over the window from ``start``."""
        x = self._ext[start : start + CONFIRM]
        y = self._fn[start : start + CONFIRM]
        dx = x - x.mean()
        sxx = float(np.dot(dx, dx))
        if sxx <= 0.0:
            return False
        slope = float(np.dot(dx, y - y.mean())) / sxx
        resid = y - y.mean() - slope * dx
        se = float(np.sqrt(np.dot(resid, resid) / max(CONFIRM - 2, 1) / sxx))
        return slope > T_SLOPE * se

    def _onset(self, start: int) -> int:
        """The sample where the force leaves its free level: the hinge of a least-squares fit of
        the force against the extension, a level before it and a line rising from that level
        after it (level and slope fitted for every hinge in the span: the confirming window and
        the :data:`HINGE` samples before it; the level is the free tip's just before the contact,
        which may have wandered from the baseline's by the heads' slow noise)."""
        lo, hi = max(0, start - HINGE), min(self._fn.size, start + CONFIRM + POST)
        m = _moving_mean(self._fn[start:hi], SMOOTH)
        high = np.flatnonzero(m > 0.5 * self._setpoint)  # the loop takes over near the setpoint
        if high.size:
            hi = max(start + CONFIRM, start + int(high[0]))
        x, y = np.arange(lo, hi, dtype=float), self._fn[lo:hi]
        best, onset = np.inf, start
        for c in range(2, x.size - 3):
            a = np.maximum(x - x[c], 0.0)  # the hinge's regressor
            n, sa, saa = float(x.size), float(a.sum()), float(np.dot(a, a))
            sy, say = float(y.sum()), float(np.dot(a, y))
            det = n * saa - sa * sa
            if det <= 0.0:
                continue
            level = (saa * sy - sa * say) / det
            slope = (n * say - sa * sy) / det
            if slope <= 0.0:
                continue
            r = y - level - slope * a
            sse = float(np.dot(r, r))
            if sse < best:
                best, onset = sse, lo + c
        return onset

    def _zero(self, onset: int) -> float:
        """The depth signal at the onset: a line through the free approach before it."""
        lo = max(0, onset - FIT)
        if onset - lo < 2:
            return float(self._raw[onset])
        t = np.arange(lo, onset, dtype=float)
        slope, intercept = np.polyfit(t, self._raw[lo:onset], 1)
        return float(slope * onset + intercept)


__all__ = ["ContactFinder"]
