"""The instrument as a device: the sans-I/O core (:mod:`.core`: states, commands, parameters,
the ring of data blocks) and its faces side by side, lfa-zmq over ZeroMQ (:mod:`.zmq`) and
SECoP over TCP (:mod:`.secop`)."""

from .core import COMMANDS, PARAMETERS, SLIDING, STATES, Device

__all__ = ["Device", "STATES", "COMMANDS", "PARAMETERS", "SLIDING"]
