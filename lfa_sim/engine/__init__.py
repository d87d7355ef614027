"""The engine: the instrument's tick loop, composing the contact and the instrument.

* :mod:`.layout`: the named slots of the packed arrays, the channels, the flag bits;
* :mod:`.ticks`: the compiled tick loop (every component, every sample period);
* :mod:`.plan`: which contact model the instrument runs (``lfa-sim explain --scene``);
* :mod:`.facade`: :class:`Engine`, the only code that touches the arrays;
* :mod:`.contact_point`: the depth's zero found at every approach from the measured signals;
* :mod:`.linear`: the tick loop's one-period map linearised about steady sliding (the
  instrument's own stability), carrying what the components declare;
* :mod:`.loop`: the normal-force loop from it: margins, noise, step (``lfa-sim loop``);
* :mod:`.calibration`: the calibration against a rigid reference sample.

With an ideal loop the contact runs the reduced tier (F_n held exactly) and
the piezo follows it without dynamics: that is the paper's Eq. (26).  Out of
contact the tip hangs at rest from the unit (no deflection, no ringing: the
unit's own lateral oscillation is not modelled); it lands when the piezo
brings it to the surface.  A block is a dict of numpy arrays, one per
channel, with its first sample's time and a sequence number.
"""

from ..instrument.assembly import Instrument
from .facade import Block, Engine, concatenate
from .layout import (
    CHANNEL_SPECS,
    CHANNEL_UNITS,
    CHANNELS,
    FLAG_LOW_LIGHT_LATERAL,
    FLAG_LOW_LIGHT_NORMAL,
    FLAG_NAMES,
    FLAG_NO_CONTACT,
    FLAG_PIEZO_STOP,
    FLAG_STAGE_LIMIT,
    PHASE_NAMES,
    SLIDING,
)
from .plan import plan

__all__ = [
    "Engine",
    "Block",
    "Instrument",
    "concatenate",
    "plan",
    "CHANNELS",
    "CHANNEL_SPECS",
    "CHANNEL_UNITS",
    "FLAG_LOW_LIGHT_LATERAL",
    "FLAG_LOW_LIGHT_NORMAL",
    "FLAG_NAMES",
    "FLAG_NO_CONTACT",
    "FLAG_PIEZO_STOP",
    "FLAG_STAGE_LIMIT",
    "PHASE_NAMES",
    "SLIDING",
]
