"""The instrument around the contact: one small component per module.

Each component is a frozen dataclass of settings (SI units, each field a
:func:`~lfa_sim.quantity.quantity` with its unit, limits and help) and a few
scalar kernels: a state and a pure update, compiled so that the engine's
tick loop runs without Python in it.  A compiled component owns the layout
of its packed arrays, next to its dataclass: named slots and a ``pack()``.
"""

from .assembly import Approach, Instrument, Tolerances, draw_true
from .controller import FeedbackLoop
from .daq import Acquisition
from .heads import FocusErrorHead
from .piezo import Piezo
from .springs import LeafSprings
from .stage import Stage

__all__ = [
    "Acquisition",
    "Approach",
    "FeedbackLoop",
    "FocusErrorHead",
    "Instrument",
    "LeafSprings",
    "Piezo",
    "Stage",
    "Tolerances",
    "draw_true",
]
