"""Errors that name what was wrong, with the value and what was expected."""

from __future__ import annotations


class LfaSimError(Exception):
    """Base class of every error lfa-sim raises on purpose."""


def short(value, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (an error never echoes a whole input)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 13] + f"... ({len(text)} chars)"


class ParameterError(LfaSimError, ValueError):
    """A parameter is unknown, not a number, or out of its allowed range."""

    def __init__(self, name: str, value, expected: str):
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"parameter {short(name, 120)[1:-1]!r} = {short(value)}: expected {expected}")


class SolverError(LfaSimError, RuntimeError):
    """An integration failed; no partial or stale result is returned."""


class UsageError(LfaSimError, ValueError):
    """A command line that does not parse."""
