"""The one schema: every value of lfa-sim, declared once, and what is derived from it.

Each value is a dataclass field made by :func:`lfa_sim.quantity.quantity`, in
the component it belongs to: the contact (Table I, :class:`Parameters`), the
operating point, the leaf springs, the two heads, the acquisition, the piezo,
the loop, the stage, the approach, the calibration's draw and tolerances, the
integration.  This module gathers them into *sections* (a scene file's tables)
and derives from them:

* scene validation (:func:`validate_section`), with errors that name the
  value (``springs.k_l``), what was given and what was expected;
* ``--set`` on the command line (:func:`parse_assignment`, :func:`model_parameters`);
* metadata in the field names of Bluesky's data keys (:func:`describe`),
  which the device's ``describe`` passes on;
* the unit of every value (:func:`units_of`), for recordings and help texts.

Nothing is ever clipped: a value out of range is an error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace

from ..errors import ParameterError
from ..instrument.assembly import Instrument, Tolerances
from ..physics.parameters import Parameters, domain_warnings
from ..quantity import OutOfSchema, Quantity, quantities, quantity


@dataclass(frozen=True)
class OperatingPoint:
    """Where the instrument works: the load its loop holds and the speed of its stage."""

    normal_force: float = quantity(
        7.2e-3, "N", 400e-9, 150e-3, "normal force F_n held by the feedback loop (the LFA's range)"
    )
    drive_speed: float = quantity(
        28e-6, "m/s", 0.0, 1e-2, "drive speed v_s of the stage (the real LFA: 1-40 um/s)"
    )


@dataclass(frozen=True)
class Draw:
    """The seed from which the true constants and the noise are drawn."""

    seed: int = quantity(0, "1", 0, 2**63 - 1, "draws the true constants and the noise")


@dataclass(frozen=True)
class Integration:
    """How tightly the instrument integrates the contact."""

    rtol: float = quantity(1e-5, "1", 1e-10, 1e-2, "relative tolerance of the contact integration")


@dataclass(frozen=True)
class Section:
    """One table of a scene file: its name, the dataclasses whose fields it holds, and keys left out."""

    name: str
    classes: tuple
    applies: str  # what part of the instrument it sets: contact, springs, heads, daq, ...
    exclude: tuple = ()
    help: str = ""

    def quantities(self) -> dict:
        out = {}
        for cls in self.classes:
            for key, q in quantities(cls).items():
                if key not in self.exclude:
                    out[key] = q
        return out

    def defaults(self) -> dict:
        out = {}
        for cls in self.classes:
            for f in fields(cls):
                if f.name in self.quantities():
                    out[f.name] = f.default
        return out


#: the instrument's components under the names their scene tables have (the rest: the field's name)
INSTRUMENT_SECTIONS = {"lateral_head": "heads.lateral", "normal_head": "heads.normal"}
_HELP = {
    "springs": ("springs", "the leaf-spring unit, Eq. (18)"),
    "heads.lateral": ("heads", "focus-error head on the lateral springs"),
    "heads.normal": ("heads", "focus-error head on the normal springs"),
    "daq": ("DAQ", "sampling, anti-alias filters, ADC"),
    "piezo": ("piezo", "moves the leaf-spring unit along z"),
    "loop": ("loop", "digital PI on the measured normal force"),
    "stage": ("stage", "the sample stage"),
    "approach": ("approach", "where the sample is, how the tip comes down"),
}


def _instrument_sections() -> tuple:
    """One section per component of :class:`Instrument`, in its order: a new component is a new
    field of ``Instrument`` and, with it, a new table of the scene."""
    out = []
    for f in fields(Instrument):
        name = INSTRUMENT_SECTIONS.get(f.name, f.name)
        applies, text = _HELP.get(name, (name, f.type if isinstance(f.type, str) else ""))
        out.append(Section(name, (f.default_factory,), applies, help=text))
    return tuple(out)


SECTIONS: tuple[Section, ...] = (
    (
        Section(
            "contact", (Parameters,), "contact", exclude=("k_l",),
            help="the film and the tip, Table I (k_l belongs to [springs])",
        ),
        Section("operating", (OperatingPoint,), "operating point", help="setpoint of the loop, drive speed"),
    )
    + _instrument_sections()
    + (
        Section(
            "calibration", (Draw, Tolerances), "calibration",
            help="the true instrument differs from the nominal one",
        ),
        Section("integration", (Integration,), "clock", help="integration of the contact"),
    )
)  # fmt: skip
SECTION = {s.name: s for s in SECTIONS}


@dataclass(frozen=True)
class Value:
    """One value of the schema: ``path`` is ``section.key`` (``springs.k_l``)."""

    path: str
    section: str
    key: str
    default: object
    quantity: Quantity

    def check(self, value, *, text: bool = False, name: str | None = None):
        """``value`` validated (parsed if ``text``); :class:`ParameterError` naming it otherwise."""
        try:
            return self.quantity.check(value, text=text)
        except OutOfSchema as exc:
            raise ParameterError(name or self.path, value, exc.expected) from None

    def metadata(self) -> dict:
        out = self.quantity.metadata()
        out["default"] = self.default
        out["applies_to"] = SECTION[self.section].applies
        return out


def _values() -> dict:
    out = {}
    for s in SECTIONS:
        defaults = s.defaults()
        for key, q in s.quantities().items():
            path = f"{s.name}.{key}"
            out[path] = Value(path, s.name, key, defaults[key], q)
    return out


#: every scene value, by path
VALUES: dict[str, Value] = _values()

#: the paper's model (the physics commands' ``--set``), by name: Table I with k_l
MODEL: dict[str, Value] = {
    f.name: Value(f.name, "contact", f.name, f.default, f.metadata["quantity"]) for f in fields(Parameters)
}


def _sliding(v: Value) -> Value:
    """The drive speed of steady sliding: as the stage's, but > 0."""
    q = replace(v.quantity, low_open=True, help=v.quantity.help + "; steady sliding needs v_s > 0")
    return Value(v.key, v.section, v.key, v.default, q)


#: the operating point of the physics commands (steady sliding: the drive speed > 0)
OPERATING: dict[str, Value] = {
    "normal_force": replace(VALUES["operating.normal_force"], path="normal_force"),
    "drive_speed": _sliding(VALUES["operating.drive_speed"]),
}


def value(path: str) -> Value:
    """The schema's entry for ``path`` (``section.key``), or a :class:`ParameterError`."""
    try:
        return VALUES[path]
    except KeyError:
        raise ParameterError(path, None, "a value of the schema, e.g. springs.k_l") from None


def units_of(path: str) -> str:
    """The unit of a value (``"N/m"`` for ``springs.k_l``); ``"1"`` if the schema does not know it."""
    v = VALUES.get(path) or MODEL.get(path)
    return v.quantity.units if v is not None and v.quantity.units else "1"


def validate_section(section: str, table, *, where: str | None = None) -> dict:
    """Check a table of ``key = value`` against a section; returns the validated changes."""
    where = where or section
    if not isinstance(table, dict):
        raise ParameterError(where, table, "a table of key = value")
    known = SECTION[section].quantities()
    out = {}
    for key, raw in table.items():
        if key not in known:
            raise ParameterError(f"{where}.{key}", raw, "one of " + ", ".join(known))
        out[key] = VALUES[f"{section}.{key}"].check(raw, name=f"{where}.{key}")
    return out


def model_value(name: str, value, *, text: bool = True):
    """One model parameter or operating value (the physics commands), validated."""
    v = MODEL.get(name) or OPERATING.get(name)
    if v is None:
        known = ", ".join([*MODEL, *OPERATING])
        raise ParameterError(name, value, "a known parameter: " + known)
    return v.check(value, text=text, name=name)


def parse_assignment(text: str, names: dict) -> tuple[str, object]:
    """``"name=value"`` into a validated pair; ``names`` (name -> :class:`Value`) are the keys allowed."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        example = next(iter(names))
        raise ParameterError(text, text, f"NAME=VALUE, e.g. {example}={names[example].default!r}")
    if name not in names:
        raise ParameterError(name, raw, "one of " + ", ".join(names))
    return name, names[name].check(raw, text=True, name=name)


def model_parameters(overrides: dict | None = None) -> Parameters:
    """Table I with validated overrides of model parameters."""
    values = {}
    for name, raw in (overrides or {}).items():
        if name not in MODEL:
            raise ParameterError(name, raw, "a model parameter: " + ", ".join(MODEL))
        values[name] = MODEL[name].check(raw, text=isinstance(raw, str), name=name)
    return Parameters(**values)


def describe() -> dict:
    """Metadata of every scene value, by path (units, limits, dtype, shape, description, default)."""
    return {path: v.metadata() for path, v in VALUES.items()}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def scene_toml(scene: dict) -> str:
    """A scene (:meth:`~lfa_sim.config.scenes.Scene.as_dict`) as a scene file listing every value, each
    with its unit and its help: the listing generated from this schema, which a new value or a
    new component joins with nothing written by hand."""
    lines = [f"# lfa-sim scene {scene.get('name', '')!r}: every value, in SI units"]
    for s in SECTIONS:
        table = scene
        for part in s.name.split("."):
            table = table[part]
        lines += ["", f"[{s.name}]" + (f"  # {s.help}" if s.help else "")]
        for key in s.quantities():
            q = VALUES[f"{s.name}.{key}"].quantity
            unit = f" ({q.units})" if q.units and q.units != "1" else ""
            lines.append(f"{key} = {_toml_value(table[key])}  # {q.help}{unit}")
    for fault in scene.get("faults", ()):  # the schedule, as written (lfa_sim.engine.faults)
        lines += ["", "[[faults]]"]
        lines += [f"{key} = {_toml_value(v)}" for key, v in fault.items() if v != float("inf")]
    return "\n".join(lines) + "\n"


__all__ = [
    "scene_toml",
    "SECTIONS",
    "SECTION",
    "VALUES",
    "MODEL",
    "OPERATING",
    "OperatingPoint",
    "Draw",
    "Integration",
    "Value",
    "value",
    "units_of",
    "validate_section",
    "model_value",
    "parse_assignment",
    "model_parameters",
    "describe",
    "domain_warnings",
]
