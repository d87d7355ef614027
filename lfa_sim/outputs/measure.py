"""What an experimenter computes from recorded channels: regime, period, excursions.

Only the measured channels are used (never the simulator's truth), so the
same functions judge a real instrument's data.  The criterion lives with the
driver (``lfa_driver.analysis``, numpy only), so that the acquisition scripts
and ``lfa-sim run`` judge a record alike: :func:`record_regime` judges the
sliding part of a record after its loading transient, or says why it cannot;
:func:`regime` applies the oscillation test to the second half of a record
already known to be sliding.
"""

from __future__ import annotations

import numpy as np
from lfa_driver.analysis import detrend, oscillation, smooth
from lfa_driver.analysis import regime as record_regime


def regime(lateral_force: np.ndarray, sample_rate: float, whole: bool = False) -> dict:
    """``{"regime", "period_s", "amplitude_N", "noise_N"}`` of the second half of a record
    (``whole``: of all of it), by the oscillation test of ``lfa_driver.analysis``."""
    x = np.asarray(lateral_force, dtype=float)
    return oscillation(x if whole else x[x.size // 2 :], sample_rate)


def judged_part(reg: dict, n: int, sample_rate: float) -> slice:
    """The samples a :func:`record_regime` result judged (the end of the record), or, where it
    judged none (undetermined), the second half: what the numbers beside a regime are taken over."""
    if reg["judged_s"]:
        return slice(n - int(round(reg["judged_s"] * sample_rate)), None)
    return slice(n // 2, None)


def normal_force_excursion(normal_force: np.ndarray, setpoint: float, whole: bool = False) -> float:
    """``max |F_n - setpoint| / setpoint`` over the second half (1) (``whole``: over all given)."""
    half = normal_force if whole else normal_force[normal_force.size // 2 :]
    return float(np.max(np.abs(half - setpoint)) / setpoint)


__all__ = ["regime", "record_regime", "judged_part", "normal_force_excursion", "smooth", "detrend"]
