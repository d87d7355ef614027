"""Errors that name what was wrong, with the value and what was expected."""

from __future__ import annotations


class LfaSimError(Exception):
    """Base class of every error lfa-sim raises on purpose."""


class ParameterError(LfaSimError, ValueError):
    """A parameter is unknown, not a number, or out of its allowed range."""

    def __init__(self, name: str, value, expected: str):
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"parameter {name!r} = {value!r}: expected {expected}")


class SolverError(LfaSimError, RuntimeError):
    """An integration failed; no partial or stale result is returned."""


class UsageError(LfaSimError, ValueError):
    """A command line that does not parse."""
