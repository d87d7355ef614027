"""The calibrations that recover the true constants of an instrument.

A real instrument's constants differ from what its data sheet says.  A scene
therefore holds the *nominal* instrument (what the calibration believes and
the data are computed with) and draws the *true* one from a seed, each
constant within a stated relative tolerance
(:func:`lfa_sim.instrument.draw_true`).

The calibrations run on the instrument as an experimenter would, against a
rigid reference sample with a lateral stop (the sample stage's reference
position):

* **normal head sensitivity, in situ**: pressed on the reference, the piezo
  steps by known amounts; the normal deflection follows the piezo one to
  one, so the slope of the head's voltage is its sensitivity;
* **lateral head sensitivity**: pressed lightly, the stage pushes the tip
  against the stop by known amounts;
* **cross-coupling at F_n = 0**: lifted off the reference (no normal load),
  the stage deflects the lateral springs; the normal head's reading against
  the lateral one is ``c_nl / c_l``.

Each is a ramp recorded at the full sample rate and fitted with a
least-squares line; the paper quotes its calibrations to 10%.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..instrument import Instrument, Tolerances, draw_true
from ..instrument.heads import inverse_scurve
from . import Engine, concatenate


@dataclass(frozen=True)
class Calibration:
    """What the calibrations found."""

    lateral_sensitivity: float  # V/m
    normal_sensitivity: float  # V/m
    cross_nl: float  # c_nl / c_l (1)

    def apply(self, nominal: Instrument) -> Instrument:
        """The nominal instrument with these values in place of its own."""
        return replace(
            nominal,
            lateral_head=replace(nominal.lateral_head, sensitivity=self.lateral_sensitivity),
            normal_head=replace(nominal.normal_head, sensitivity=self.normal_sensitivity),
            springs=replace(nominal.springs, cross_nl=self.cross_nl),
        )

    def as_dict(self) -> dict:
        return {
            "lateral_sensitivity_V_m": self.lateral_sensitivity,
            "normal_sensitivity_V_m": self.normal_sensitivity,
            "cross_nl": self.cross_nl,
        }


def _record(engine: Engine, seconds: float) -> dict:
    return concatenate(engine.run(seconds, block_seconds=min(seconds, 1.0)))


def _slope(x, y) -> float:
    return float(np.polyfit(np.asarray(x), np.asarray(y), 1)[0])


def calibrate(engine: Engine, ramp: float = 1.0) -> Calibration:
    """Run the three calibrations on ``engine`` (its sample is swapped for the reference).

    Each is a ramp of ``ramp`` seconds recorded at the full sample rate and
    fitted by least squares: the piezo by 6 um, the stage by 20 um pressed
    and by 60 um lifted off.
    """
    nom = engine.nominal
    rate = engine.sample_rate
    engine.use_reference_sample(True)
    engine.set_drive_speed(0.0)
    press = nom.approach.surface_at + 3e-6  # a few um into the (nominal) reference surface
    # normal head: the piezo ramps while pressed; the deflection follows the piezo
    engine.set_piezo(press)
    _record(engine, 0.05)
    n = int(ramp * rate / 10)
    span = 6e-6
    chunks = []
    for i in range(n):
        engine.set_piezo(press + span * (i + 1) / n)
        chunks.append(concatenate([engine.advance(10)]))
    d = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    e_mon = d["piezo_monitor"] / engine.piezo_monitor_gain
    s_n = _slope(e_mon, d["normal_head"])
    # lateral head: pressed, the stage pushes against the stop at 20 um/s
    engine.set_piezo(press)
    engine.set_drive_speed(20e-6 / ramp)
    _record(engine, 0.1)  # through the acceleration
    d = _record(engine, ramp)
    s_l = _slope(d["stage_position"], d["lateral_head"])
    # cross-coupling at F_n = 0: lifted off, the stage deflects the lateral springs by 60 um
    engine.set_piezo(nom.approach.surface_at - 5e-6)
    engine.set_drive_speed(60e-6 / ramp)
    _record(engine, 0.1)
    d = _record(engine, ramp)
    engine.set_drive_speed(0.0)
    # deflections through the S-curves: the lateral one is tens of um out, not linear
    dl = np.array([inverse_scurve(v, s_l, nom.lateral_head.peak) for v in d["lateral_head"]])
    dn = np.array([inverse_scurve(v, s_n, nom.normal_head.peak) for v in d["normal_head"]])
    cross = _slope(dl, dn)
    engine.use_reference_sample(False)
    return Calibration(lateral_sensitivity=s_l, normal_sensitivity=s_n, cross_nl=cross)


__all__ = ["Tolerances", "draw_true", "Calibration", "calibrate"]
