"""A value's metadata, declared once next to the dataclass field that holds it.

Every settable value of lfa-sim (the contact's Table I, the operating point,
each instrument component's settings) is a dataclass field made by
:func:`quantity`: its default, unit, limits (both ends, finite wherever a
physical or instrument range exists), kind and a one-line help.
:mod:`lfa_sim.config.schema` collects these fields into the one schema from which
scene validation, ``--set``, the device's ``describe``, the recording's units
and the command-line help are derived.

This module imports nothing of lfa-sim, so every room may use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from dataclasses import fields as dc_fields

KINDS = ("float", "int", "bool", "enum", "str")


class OutOfSchema(ValueError):
    """A value its quantity refuses: ``expected`` says what would do."""

    def __init__(self, value, expected: str):
        super().__init__(expected)
        self.value = value
        self.expected = expected


@dataclass(frozen=True)
class Quantity:
    """Unit, limits, kind and help of one value.

    ``low``/``high`` are inclusive unless ``low_open``/``high_open``; ``None``
    means no limit on that side (only where no range exists, e.g. a seed).
    ``kind`` is ``float``, ``int``, ``bool``, ``enum`` (then ``choices``) or ``str``
    (a text of at most ``high`` characters, if given).
    """

    units: str
    help: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    kind: str = "float"
    choices: tuple = ()

    def _u(self) -> str:
        return f" {self.units}" if self.units not in ("", "1") else ""

    def expected(self) -> str:
        """What an acceptable value is, in words: ``a number from 7 to 1000 N/m``."""
        if self.kind == "bool":
            return "true or false"
        if self.kind == "enum":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "str":
            return "a text" + (f" of at most {self.high:d} characters" if self.high is not None else "")
        what = "a whole number" if self.kind == "int" else "a number"
        fmt = (lambda x: f"{x:d}") if self.kind == "int" else (lambda x: f"{x:g}")
        lo, hi = self.low, self.high
        if lo is not None and hi is not None and not (self.low_open or self.high_open):
            return f"{what} from {fmt(lo)} to {fmt(hi)}{self._u()}"
        parts = []
        if lo is not None:
            parts.append(f"{'>' if self.low_open else '>='} {fmt(lo)}")
        if hi is not None:
            parts.append(f"{'<' if self.high_open else '<='} {fmt(hi)}")
        if not parts:
            return f"a finite {what[2:]}{self._u()}"
        return f"{what} {' and '.join(parts)}{self._u()}"

    def check(self, value, *, text: bool = False):
        """``value`` as its kind (float, int, bool or str), or :class:`OutOfSchema`.

        ``text``: the value may be a string to parse (a command line); otherwise
        it must already be of its kind (a TOML file, a request).  Never clipped.
        """
        if self.kind == "bool":
            return self._check_bool(value, text)
        if self.kind in ("enum", "str"):
            ok = isinstance(value, str) and (
                value in self.choices if self.kind == "enum" else self.high is None or len(value) <= self.high
            )
            if not ok:
                raise OutOfSchema(value, self.expected())
            return value
        return self._check_number(value, text)

    def _check_bool(self, value, text: bool) -> bool:
        if isinstance(value, bool):
            return value
        if text and isinstance(value, str) and value.strip().lower() in ("true", "false"):
            return value.strip().lower() == "true"
        raise OutOfSchema(value, self.expected())

    def _check_number(self, value, text: bool):
        if isinstance(value, bool):
            raise OutOfSchema(value, self.expected())
        if text and isinstance(value, str):
            try:
                value = int(value.strip()) if self.kind == "int" else float(value.strip())
            except ValueError:
                raise OutOfSchema(value, self.expected()) from None
        if self.kind == "int" and not isinstance(value, int):
            raise OutOfSchema(value, self.expected())
        if not isinstance(value, (int, float)) or (isinstance(value, float) and not math.isfinite(value)):
            raise OutOfSchema(value, self.expected())
        try:
            x = value if self.kind == "int" else float(value)
        except OverflowError:
            raise OutOfSchema(value, self.expected()) from None
        lo, hi = self.low, self.high
        if lo is not None and (x < lo or (self.low_open and x == lo)):
            raise OutOfSchema(value, self.expected())
        if hi is not None and (x > hi or (self.high_open and x == hi)):
            raise OutOfSchema(value, self.expected())
        return x

    def metadata(self) -> dict:
        """Bluesky-style keys: ``units``, ``limits``, ``dtype``, ``shape``, ``description``."""
        dtype = {"float": "number", "int": "integer", "bool": "boolean", "enum": "string", "str": "string"}[
            self.kind
        ]
        out = {
            "units": self.units,
            "limits": [self.low, self.high],
            "dtype": dtype,
            "shape": [],
            "description": self.help,
        }
        if self.low_open or self.high_open:
            out["limits_open"] = [self.low_open, self.high_open]
        if self.kind == "enum":
            out["choices"] = list(self.choices)
        if self.kind == "float":
            out["precision"] = self.precision()
        return out

    def precision(self) -> int:
        """Decimal places a display shows (Bluesky's ``precision``): two significant digits of
        the smallest value allowed, or four of the largest, or six."""
        import math

        if self.low is not None and self.low > 0:
            return max(0, 1 - math.floor(math.log10(self.low)))
        if self.high is not None and self.high > 0:
            return max(0, 4 - math.floor(math.log10(self.high)))
        return 6


def quantity(
    default,
    units: str,
    low=None,
    high=None,
    help: str = "",
    *,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple = (),
):
    """A dataclass field holding ``default``, with its :class:`Quantity` in the field's metadata."""
    if isinstance(default, bool):
        kind = "bool"
    elif choices:
        kind = "enum"
    elif isinstance(default, int):
        kind = "int"
    else:
        kind = "float"
    q = Quantity(units, help, low, high, low_open, high_open, kind, tuple(choices))
    if kind in ("float", "int"):
        q.check(default)  # a default outside its own limits is a bug
    return field(default=default, metadata={"quantity": q})


def quantities(cls) -> dict:
    """``{field name: Quantity}`` of a dataclass whose fields were made by :func:`quantity`."""
    return {f.name: f.metadata["quantity"] for f in dc_fields(cls) if "quantity" in f.metadata}


__all__ = ["Quantity", "OutOfSchema", "quantity", "quantities", "KINDS"]
