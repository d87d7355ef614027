"""The instrument assembled from its components, and how its true constants scatter.

A scene holds the *nominal* instrument (what the calibration believes and the
data are computed with); :func:`draw_true` makes the instrument as it really
is, each constant scattered within a stated relative tolerance by a seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..quantity import quantity
from .controller import FeedbackLoop
from .daq import Acquisition
from .heads import FocusErrorHead
from .piezo import Piezo
from .springs import LeafSprings
from .stage import Stage


@dataclass(frozen=True)
class Approach:
    """Where the sample is along the piezo's travel, and how the tip comes down to it."""

    surface_at: float = quantity(
        30e-6, "m", 1e-7, 1e-3, "piezo extension where the unloaded tip touches the sample"
    )
    approach_speed: float = quantity(20e-6, "m/s", 1e-8, 1e-3, "piezo extension speed while approaching")
    approach_start: float = quantity(
        2e-6, "m", 1e-8, 1e-4, "height above the surface the approach starts from"
    )


@dataclass(frozen=True)
class Instrument:
    """Everything around the contact, in SI units."""

    springs: LeafSprings = field(default_factory=LeafSprings)
    lateral_head: FocusErrorHead = field(default_factory=FocusErrorHead)
    normal_head: FocusErrorHead = field(default_factory=FocusErrorHead)
    daq: Acquisition = field(default_factory=Acquisition)
    piezo: Piezo = field(default_factory=Piezo)
    loop: FeedbackLoop = field(default_factory=FeedbackLoop)
    stage: Stage = field(default_factory=Stage)
    approach: Approach = field(default_factory=Approach)


@dataclass(frozen=True)
class Tolerances:
    """Relative half-widths within which the true constants lie around the nominal ones."""

    spring_constants: float = quantity(0.05, "1", 0.0, 0.5, "relative tolerance of k_l and k_n")
    cross_coupling: float = quantity(0.3, "1", 0.0, 0.9, "relative tolerance of cross_nl and cross_ln")
    head_sensitivity: float = quantity(0.05, "1", 0.0, 0.5, "relative tolerance of the head sensitivities")


def draw_true(nominal: Instrument, seed: int, tol: Tolerances | None = None) -> Instrument:
    """The instrument as it really is: nominal constants scattered by ``tol`` (seeded)."""
    tol = tol or Tolerances()
    rng = np.random.default_rng([seed, 7])

    def scatter(x, t):
        return float(x * (1.0 + t * rng.uniform(-1.0, 1.0)))

    s = nominal.springs
    springs = replace(
        s,
        k_l=scatter(s.k_l, tol.spring_constants),
        k_n=scatter(s.k_n, tol.spring_constants),
        cross_nl=scatter(s.cross_nl, tol.cross_coupling),
        cross_ln=scatter(s.cross_ln, tol.cross_coupling),
    )
    lh, nh = nominal.lateral_head, nominal.normal_head
    lat = replace(lh, sensitivity=scatter(lh.sensitivity, tol.head_sensitivity))
    nor = replace(nh, sensitivity=scatter(nh.sensitivity, tol.head_sensitivity))
    return replace(nominal, springs=springs, lateral_head=lat, normal_head=nor)


__all__ = ["Approach", "Instrument", "Tolerances", "draw_true"]
