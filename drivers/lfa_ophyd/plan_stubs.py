"""Plan stubs for the instrument's commands: ``yield from retract(lfa)`` in a plan.

Each triggers the device's command child and waits for it; a failure raises in the plan (a
``FailedStatus`` with the instrument's error), as a failed move does.
"""

from __future__ import annotations

import bluesky.plan_stubs as bps


def retract(lfa):
    """Retract the tip and wait until the instrument is idle."""
    yield from bps.trigger(lfa.retract, wait=True)


def stop_stage(lfa):
    """Stop the stage (the loop keeps holding the normal force); nothing if it is not sliding."""
    yield from bps.trigger(lfa.stop_stage, wait=True)


def home_stage(lfa):
    """Send the stage back to its origin (the tip retracted)."""
    yield from bps.trigger(lfa.home_stage, wait=True)


def clear_fault(lfa):
    """Clear a latched fault, once the tip is retracted."""
    yield from bps.trigger(lfa.clear_fault, wait=True)


def tare(lfa):
    """Zero the force channels, the tip out of contact."""
    yield from bps.trigger(lfa.tare, wait=True)


__all__ = ["retract", "stop_stage", "home_stage", "clear_fault", "tare"]
