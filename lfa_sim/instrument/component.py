"""What a component declares about its state, for the instrument's linear analysis.

The one-period map of :mod:`lfa_sim.engine.linear` takes the state at one sample to the state
at the next. Every component whose state moves inside the period belongs in it, or the map
holds that state frozen and the stability and the loop's margins it gives are those of another
instrument. A component says so once, beside its settings, as a class attribute:

    @dataclass(frozen=True)
    class Lowpass:
        period_map: ClassVar[Carried] = Carried(scales=(1e-6,), controller_input=LP_OUT)

and the map, the loop's plant and the differences' steps are built from these declarations.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Carried:
    """How the one-period map carries a component's state.

    ``scales``: the smallest scale of each carried slot, in the slot's unit (SI): a central
    difference's step is relative to ``max(|x|, scale)``, so a slot that sits at zero still gets
    a step that its dynamics resolve. ``slots``: which slots of the state are carried (default:
    all, one scale each). ``state``: the name of the tick loop's ``State`` field holding it, if
    it is not the component's field name in ``Instrument``. ``frozen_when_ideal``: the state does
    not move when the loop is ideal (F_n held exactly: the piezo and the controller), and is left
    out of the map there. ``controller``: this is the controller (its state is not part of the
    normal-force loop's plant). ``controller_input``: the slot the controller reads as the
    measured normal force (N), for a component on the loop's path after the ADC: the plant's
    output is then this slot, not the calibrated channel."""

    scales: tuple[float, ...]
    slots: tuple[int, ...] | None = None
    state: str | None = None
    frozen_when_ideal: bool = False
    controller: bool = False
    controller_input: int | None = None

    def __post_init__(self):
        n = len(self.slots) if self.slots is not None else len(self.scales)
        if len(self.scales) != n or not all(s > 0 for s in self.scales):
            raise ValueError(f"Carried: one positive scale per carried slot, got {self.scales!r}")
        ci = self.controller_input
        if ci is not None and ci not in self.indices():
            raise ValueError(f"Carried: controller_input {ci} is not a carried slot")

    def indices(self) -> list[int]:
        return list(self.slots) if self.slots is not None else list(range(len(self.scales)))


__all__ = ["Carried"]
