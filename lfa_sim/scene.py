"""Parameter schema: defaults (Table I), units, limits and strict validation.

Every value that enters lfa-sim from a person or a file passes through
:func:`validate`.  A value out of range is an error that names the
parameter, the value and the range; nothing is ever clipped.

Each field carries Bluesky-style metadata (``units``, ``limits``, ``dtype``,
``shape``, ``description``) through :func:`describe`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from .errors import ParameterError
from .physics.parameters import Parameters


@dataclass(frozen=True)
class Field:
    """One scalar parameter: its default, unit, description and allowed range.

    ``low``/``high`` are the limits; ``low_open`` makes the lower limit
    exclusive (``> low`` rather than ``>= low``).
    """

    name: str
    default: float
    units: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False

    def expected(self) -> str:
        u = f" {self.units}" if self.units and self.units != "1" else ""
        if self.low is not None and self.high is not None:
            return f"a number from {self.low:g} to {self.high:g}{u}"
        if self.low is not None:
            rel = ">" if self.low_open else ">="
            return f"a finite number {rel} {self.low:g}{u}"
        return f"a finite number{u}"

    def check(self, value) -> float:
        if isinstance(value, bool):
            raise ParameterError(self.name, value, self.expected())
        if isinstance(value, (int, float)):
            x = float(value)
        else:
            try:
                x = float(str(value).strip())
            except ValueError:
                raise ParameterError(self.name, value, self.expected()) from None
        if not math.isfinite(x):
            raise ParameterError(self.name, value, self.expected())
        if self.low is not None:
            if x < self.low or (self.low_open and x == self.low):
                raise ParameterError(self.name, value, self.expected())
        if self.high is not None and x > self.high:
            raise ParameterError(self.name, value, self.expected())
        return x

    def metadata(self) -> dict:
        return {
            "units": self.units,
            "limits": [self.low, self.high],
            "dtype": "number",
            "shape": [],
            "description": self.description,
            "default": self.default,
        }


POSITIVE = dict(low=0.0, low_open=True)

#: Model parameters, keyed by the paper's Table I symbols.
MODEL_FIELDS: dict[str, Field] = {
    f.name: f
    for f in (
        Field("c", 1.0, "1", "tau_eff / sigma_x, shear against ploughing stress", low=0.0),
        Field("L", 1e-6, "m", "length turning sliding speed into strain rate (Eq. 21)", **POSITIVE),
        Field("eta", 20e6, "Pa s", "viscosity of the Bingham film (Eq. 23)", **POSITIVE),
        Field("sigma0", 70e6, "Pa", "yield stress of the film (Eq. 23)", **POSITIVE),
        Field("m", 1e-4, "kg", "moving mass of the probe", **POSITIVE),
        Field("E_star", 4e9, "Pa", "reduced elastic modulus (Eq. 10)", **POSITIVE),
        Field("k_l", 137.0, "N/m", "lateral (driving) spring constant", low=7.0, high=1000.0),
        Field("R", 4e-6, "m", "tip radius", **POSITIVE),
        Field("z0_factor", 0.5, "1", "prefactor of the minimum depth z0, Eq. (13)", **POSITIVE),
        Field("film_thickness", 20e-6, "m", "thickness of the polymer film", **POSITIVE),
        Field(
            "crossover_speed",
            1e-11,
            "m/s",
            "speed at which the regularised yield stress (Eq. 24) sets in",
            **POSITIVE,
        ),
    )
}

#: Operating point of the instrument.
OPERATING_FIELDS: dict[str, Field] = {
    f.name: f
    for f in (
        Field("normal_force", 7.2e-3, "N", "normal force held by the feedback loop", low=400e-9, high=150e-3),
        Field("drive_speed", 28e-6, "m/s", "sliding speed of the stage", **POSITIVE),
        Field("k_n", 1000.0, "N/m", "normal spring constant of the leaf-spring unit", low=20.0, high=4000.0),
    )
}

ALL_FIELDS = {**MODEL_FIELDS, **OPERATING_FIELDS}

assert set(MODEL_FIELDS) == {f.name for f in fields(Parameters)}


def validate(name: str, value) -> float:
    """Check one value against its field; return it as float (SI)."""
    try:
        field = ALL_FIELDS[name]
    except KeyError:
        raise ParameterError(name, value, "a known parameter: " + ", ".join(ALL_FIELDS)) from None
    return field.check(value)


def parse_assignment(text: str) -> tuple[str, float]:
    """Parse ``"name=value"`` (SI units) into a validated pair."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ParameterError(text, text, "NAME=VALUE, e.g. k_l=137")
    return name, validate(name, value)


def make_parameters(overrides: dict | None = None) -> Parameters:
    """Table I with validated overrides of model fields."""
    values = {}
    for name, value in (overrides or {}).items():
        if name not in MODEL_FIELDS:
            raise ParameterError(name, value, "a model parameter: " + ", ".join(MODEL_FIELDS))
        values[name] = validate(name, value)
    return Parameters(**values)


def describe() -> dict:
    """Metadata of every parameter, keyed by name."""
    return {name: f.metadata() for name, f in ALL_FIELDS.items()}


def domain_warnings(p: Parameters, depth: float, *, what: str = "penetration depth") -> list[str]:
    """Where a depth leaves the model's domain, say so (empty list: inside)."""
    out = []
    if depth > p.film_thickness:
        out.append(
            f"{what} {depth:.3g} m exceeds the film thickness {p.film_thickness:.3g} m: "
            "the substrate would be reached, outside the model"
        )
    if depth > p.R:
        out.append(
            f"{what} {depth:.3g} m exceeds the tip radius {p.R:.3g} m: "
            "the paraboloid areas of Eq. (22) no longer hold"
        )
    return out
