"""Scenes: a contact, an operating point and an instrument, as TOML files.

A scene file has the sections ``[contact]`` (Table I; any field of
:class:`~lfa_sim.physics.parameters.Parameters` except ``k_l``, which
belongs to the springs), ``[operating]`` (``normal_force``, ``drive_speed``),
``[springs]``, ``[heads.lateral]``, ``[heads.normal]``, ``[daq]``,
``[piezo]``, ``[loop]``, ``[stage]``, ``[approach]``, ``[calibration]``
(``seed`` and the tolerances of the true constants) and ``[integration]``
(``rtol``).  Every value is in SI units; everything left out takes the
default documented in ``table1.toml``.  Unknown sections or keys, and values
out of range, are errors that name the key, the value and what was expected.

Built-in scenes: ``table1`` (the default) and ``fig6`` (7.2 mN, 28 um/s,
k_l = 137 N/m, R = 4 um: the stick-slip of Fig. 6).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace

from ..calibration import Tolerances, draw_true
from ..engine import Engine, Instrument
from ..errors import ParameterError
from ..instrument.controller import FeedbackLoop
from ..instrument.daq import Acquisition
from ..instrument.heads import FocusErrorHead
from ..instrument.piezo import Piezo
from ..instrument.springs import LeafSprings
from ..instrument.stage import Stage
from ..physics.parameters import Parameters
from ..scene import MODEL_FIELDS, OPERATING_FIELDS

HERE = os.path.dirname(os.path.abspath(__file__))
BUILTIN = ("table1", "fig6")

# (low, high, unit[, low_open]) per key; None: unbounded on that side. The kind (bool,
# whole number, number) follows the dataclass default.
LIMITS = {
    "springs": {
        "k_l": (7.0, 1000.0, "N/m"),
        "k_n": (20.0, 4000.0, "N/m"),
        "cross_nl": (0.0, 0.1, "1"),
        "cross_ln": (0.0, 0.1, "1"),
    },
    "heads": {
        "sensitivity": (0.0, None, "V/m", True),
        "peak": (0.0, None, "m", True),
        "offset": (-1e-3, 1e-3, "m"),
        "white_noise": (0.0, 1e-6, "m"),
        "pink_noise": (0.0, 1e-6, "m"),
        "drift": (0.0, 1e-6, "m/s^0.5"),
    },
    "daq": {
        "sample_rate": (100.0, 1e6, "Hz"),
        "oversampling": (1, 64, "1"),
        "antialias_cutoff": (0.05, 0.5, "1"),
        "adc_bits": (8, 24, "1"),
        "adc_range": (0.0, None, "V", True),
    },
    "piezo": {
        "range": (0.0, None, "m", True),
        "resonance": (0.0, None, "Hz", True),
        "damping": (0.0, None, "1", True),
        "slew_rate": (0.0, None, "m/s", True),
        "creep": (0.0, 0.5, "1"),
        "creep_time": (0.0, None, "s", True),
        "hysteresis": (0.0, 1e-4, "m"),
        "hysteresis_weight": (0.0, 1.0, "1"),
    },
    "loop": {
        "gain": (0.0, None, "m/N", True),
        "integral_time": (0.0, None, "s", True),
        "output_low": (0.0, None, "m"),
        "output_high": (0.0, None, "m", True),
        "ideal": (None, None, "bool"),
    },
    "stage": {
        "acceleration": (0.0, None, "m/s^2", True),
        "start_delay": (0.0, None, "s"),
        "travel": (0.0, None, "m", True),
    },
    "approach": {
        "surface_at": (0.0, None, "m", True),
        "approach_speed": (0.0, None, "m/s", True),
        "approach_start": (0.0, None, "m", True),
    },
    "calibration": {
        "seed": (0, 2**63 - 1, "1"),
        "spring_constants": (0.0, 0.5, "1"),
        "cross_coupling": (0.0, 0.9, "1"),
        "head_sensitivity": (0.0, 0.5, "1"),
    },
    "integration": {"rtol": (1e-10, 1e-2, "1")},
}


@dataclass(frozen=True)
class Scene:
    """A validated scene: what the engine needs, in SI units."""

    name: str
    contact: Parameters
    normal_force: float  # N, the loop's setpoint
    drive_speed: float  # m/s
    nominal: Instrument
    tolerances: Tolerances = field(default_factory=Tolerances)
    seed: int = 0
    rtol: float = 1e-5

    @property
    def true(self) -> Instrument:
        """The instrument as it really is (drawn from the seed within the tolerances)."""
        return draw_true(self.nominal, self.seed, self.tolerances)

    def engine(self, **changes) -> Engine:
        sc = replace(self, **changes) if changes else self
        return Engine(
            sc.contact, sc.normal_force, sc.drive_speed, nominal=sc.nominal, true=sc.true, seed=sc.seed,
            rtol=sc.rtol,
        )  # fmt: skip

    def as_dict(self) -> dict:
        """The scene as nested plain data (for recordings and ``--json``)."""

        def dc(obj):
            return {f.name: getattr(obj, f.name) for f in fields(obj)}

        inst = self.nominal
        return {
            "name": self.name,
            "contact": self.contact.as_dict(),
            "operating": {"normal_force": self.normal_force, "drive_speed": self.drive_speed},
            "springs": dc(inst.springs),
            "heads": {"lateral": dc(inst.lateral_head), "normal": dc(inst.normal_head)},
            "daq": dc(inst.daq),
            "piezo": dc(inst.piezo),
            "loop": dc(inst.loop),
            "stage": dc(inst.stage),
            "approach": {k: getattr(inst, k) for k in ("surface_at", "approach_speed", "approach_start")},
            "calibration": {"seed": self.seed, **dc(self.tolerances)},
            "integration": {"rtol": self.rtol},
        }


def _check(where: str, key: str, value, default, limits):
    low, high, unit = limits[:3]
    low_open = len(limits) > 3 and limits[3]
    u = f" {unit}" if unit not in ("1", "bool") else ""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParameterError(where, value, "true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int) or not (low <= value <= high):
            raise ParameterError(where, value, f"a whole number from {low} to {high}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(where, value, f"a finite number{u}")
    x = float(value)
    if high is not None and not (low <= x <= high):
        raise ParameterError(where, value, f"a number from {low:g} to {high:g}{u}")
    if low is not None and (x < low or (low_open and x == low)):
        raise ParameterError(where, value, f"a number {'>' if low_open else '>='} {low:g}{u}")
    return x


def _section(obj, table: dict, where: str, limits: dict):
    if not isinstance(table, dict):
        raise ParameterError(where, table, "a table of key = value")
    known = {f.name: f for f in fields(obj)}
    changes = {}
    for key, value in table.items():
        if key not in known or key not in limits:
            raise ParameterError(
                f"{where}.{key}", value, "one of " + ", ".join(k for k in limits if k in known)
            )
        changes[key] = _check(f"{where}.{key}", key, value, getattr(obj, key), limits[key])
    return replace(obj, **changes)


def from_dict(data: dict, name: str = "scene") -> Scene:
    """Validate nested scene data (as parsed from TOML)."""
    sections = {
        "contact", "operating", "springs", "heads", "daq", "piezo", "loop", "stage", "approach",
        "calibration", "integration",
    }  # fmt: skip
    for key in data:
        if key not in sections:
            raise ParameterError(f"[{key}]", data[key], "a section among " + ", ".join(sorted(sections)))
    contact_over = dict(data.get("contact", {}))
    if "k_l" in contact_over:
        raise ParameterError(
            "contact.k_l", contact_over["k_l"], "k_l in [springs] (the unit's lateral spring)"
        )
    for key, value in contact_over.items():
        if key not in MODEL_FIELDS:
            raise ParameterError(f"contact.{key}", value, "one of " + ", ".join(MODEL_FIELDS))
        contact_over[key] = MODEL_FIELDS[key].check(value)
    op = dict(data.get("operating", {}))
    for key in op:
        if key not in ("normal_force", "drive_speed"):
            raise ParameterError(f"operating.{key}", op[key], "normal_force or drive_speed")
    fn = OPERATING_FIELDS["normal_force"].check(op.get("normal_force", 7.2e-3))
    vs = _check("operating.drive_speed", "drive_speed", op.get("drive_speed", 28e-6), 1.0, (0.0, 1e-2, "m/s"))
    springs = _section(LeafSprings(), data.get("springs", {}), "springs", LIMITS["springs"])
    heads = data.get("heads", {})
    for key in heads:
        if key not in ("lateral", "normal"):
            raise ParameterError(f"heads.{key}", heads[key], "heads.lateral or heads.normal")
    lat = _section(FocusErrorHead(), heads.get("lateral", {}), "heads.lateral", LIMITS["heads"])
    nor = _section(FocusErrorHead(), heads.get("normal", {}), "heads.normal", LIMITS["heads"])
    daq = _section(Acquisition(), data.get("daq", {}), "daq", LIMITS["daq"])
    pz = _section(Piezo(), data.get("piezo", {}), "piezo", LIMITS["piezo"])
    loop_table = dict(data.get("loop", {}))
    loop = _section(FeedbackLoop(output_high=pz.range), loop_table, "loop", LIMITS["loop"])
    if loop.output_high > pz.range or loop.output_low >= loop.output_high:
        raise ParameterError(
            "loop.output_high",
            loop.output_high,
            f"above output_low and at most the piezo range {pz.range:g} m",
        )
    stage = _section(Stage(), data.get("stage", {}), "stage", LIMITS["stage"])
    inst = Instrument(
        springs=springs, lateral_head=lat, normal_head=nor, daq=daq, piezo=pz, loop=loop, stage=stage
    )
    inst = _section(inst, data.get("approach", {}), "approach", LIMITS["approach"])
    if not (inst.approach_start < inst.surface_at < pz.range):
        raise ParameterError(
            "approach.surface_at",
            inst.surface_at,
            f"within the piezo range (0, {pz.range:g}) m, above approach_start",
        )
    cal = dict(data.get("calibration", {}))
    seed = cal.pop("seed", 0)
    seed = _check("calibration.seed", "seed", seed, 0, LIMITS["calibration"]["seed"])
    tol = _section(Tolerances(), cal, "calibration", LIMITS["calibration"])
    integ = data.get("integration", {})
    rtol = 1e-5
    for key, value in integ.items():
        if key != "rtol":
            raise ParameterError(f"integration.{key}", value, "rtol")
        rtol = _check("integration.rtol", key, value, 1.0, LIMITS["integration"]["rtol"])
    contact = Parameters(**contact_over).with_(k_l=springs.k_l)
    return Scene(
        name=name, contact=contact, normal_force=fn, drive_speed=vs, nominal=inst, tolerances=tol, seed=seed,
        rtol=rtol,
    )  # fmt: skip


def load(spec: str = "table1") -> Scene:
    """A built-in scene by name, or a TOML file by path."""
    if spec in BUILTIN:
        path = os.path.join(HERE, f"{spec}.toml")
        name = spec
    else:
        path = spec
        name = os.path.splitext(os.path.basename(spec))[0]
        if not os.path.isfile(path):
            raise ParameterError(
                "scene", spec, "a built-in scene (" + ", ".join(BUILTIN) + ") or a TOML file"
            )
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("scene", spec, f"valid TOML ({exc})") from None
    return from_dict(data, name)


__all__ = ["Scene", "load", "from_dict", "BUILTIN", "LIMITS"]
