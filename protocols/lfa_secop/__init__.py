"""SECoP on the wire, sans-I/O: lines in, messages out, and back.

SECoP (the Sample Environment Communication Protocol) is line-based JSON over
TCP: one message per line, ``ACTION[ SPECIFIER[ JSON]]``, ended by LF.  This
module splits and joins such lines, checks them against limits before any
JSON is parsed, and builds the pieces every node needs: the identification,
values with their qualifiers, error replies, and datainfo.  It knows nothing
of the instrument; ``lfa_sim.device.secop.node`` is the node.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

#: the answer to ``*IDN?``: SECoP's fixed prefix, then the specification version implemented
IDN = "ISSE&SINE2020,SECoP,V2019-09-16,v1.0"
MAX_LINE = 1 << 16  # bytes: a longer line is refused (and the connection closed by the shell)
REQUESTS = ("*IDN?", "describe", "activate", "deactivate", "read", "change", "do", "ping", "help")
REPLY = {
    "describe": "describing",
    "activate": "active",
    "deactivate": "inactive",
    "read": "reply",
    "change": "changed",
    "do": "done",
    "ping": "pong",
    "help": "helping",
}
#: SECoP's error classes
ERRORS = (
    "NoSuchModule", "NoSuchParameter", "NoSuchCommand", "CommandFailed", "CommandRunning", "ReadOnly",
    "BadValue", "CommunicationFailed", "Timeout", "HardwareError", "IsBusy", "IsError", "Disabled",
    "ProtocolError", "InternalError", "BadJSON", "WrongType", "RangeError", "Impossible", "OutOfRange",
)  # fmt: skip
#: an lfa-zmq error class as SECoP says it (the others are the same words)
FROM_LFA = {"NotControlling": "Impossible", "Fault": "IsError", "Timeout": "Timeout"}
#: status codes
IDLE, WARN, BUSY, ERROR = 100, 200, 300, 400
STATUS_DATAINFO = {
    "type": "tuple",
    "members": [
        {"type": "enum", "members": {"IDLE": IDLE, "WARN": WARN, "BUSY": BUSY, "ERROR": ERROR}},
        {"type": "string"},
    ],
}


class SecopError(Exception):
    """An error reply: its SECoP class and text."""

    def __init__(self, error_class: str, text: str):
        if error_class not in ERRORS:
            error_class = FROM_LFA.get(error_class, "InternalError")
        super().__init__(f"{error_class}: {text}")
        self.error_class = error_class
        self.text = "".join(ch if ch.isprintable() else " " for ch in text[:1000])
        self.action = "protocol"  # the request's action and specifier, when they could be read
        self.specifier: str | None = None


@dataclass(frozen=True)
class Message:
    action: str
    specifier: str | None = None
    data: object = None


def echo(text: str, limit: int = 63) -> str:
    """A part of a request as an error reply may repeat it: printable ASCII without spaces, at
    most ``limit`` characters (never a control character or a megabyte back to the client)."""
    return "".join(ch for ch in text[: 4 * limit] if "!" <= ch <= "~")[:limit]


def parse(line: bytes) -> Message:
    """One request line (without its LF) as a :class:`Message`; :class:`SecopError` if it is not
    one, naming the request's action and specifier as far as they can be read (the error reply
    is ``error_<action> <specifier> [...]``, as the specification's examples answer
    ``meas:volt?`` with ``error_meas:volt?  ["ProtocolError", ...]``)."""
    head = line[:256].decode("latin-1").strip("\r\n ")
    action, _, rest = head.partition(" ")
    specifier = rest.partition(" ")[0]

    def refused(cls: str, text: str) -> SecopError:
        exc = SecopError(cls, text)
        exc.action, exc.specifier = echo(action) or "protocol", echo(specifier, 127) or None
        return exc

    if len(line) > MAX_LINE:
        raise refused("ProtocolError", f"a line of {len(line)} bytes: at most {MAX_LINE}")
    try:
        text = line.decode("utf-8").strip("\r\n ")
    except UnicodeDecodeError:
        raise refused("ProtocolError", "a line that is not UTF-8") from None
    if not text:
        raise refused("ProtocolError", "an empty line")
    action, _, rest = text.partition(" ")
    specifier, _, data = rest.partition(" ")
    if action not in REQUESTS:
        raise refused("ProtocolError", f"unknown action {echo(action)!r}: one of {', '.join(REQUESTS)}")
    value = None
    if data:
        try:
            value = json.loads(data, parse_constant=_no_constant)
        except (ValueError, RecursionError):
            raise refused("BadJSON", f"{echo(data, 80)!r} is not JSON") from None
    return Message(action, specifier or None, value)


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")


def line(action: str, specifier: str | None = None, data=None) -> bytes:
    """A message as one line, LF included (no NaN or infinity: SECoP's JSON has none).  An empty
    ``specifier`` is sent as such (``pong  [...]``: two spaces), None with data as ``.``."""
    parts = [action]
    if specifier is not None or data is not None:
        parts.append(specifier if specifier is not None else ".")
    if data is not None:
        parts.append(json.dumps(data, allow_nan=False, separators=(",", ":")))
    return (" ".join(parts) + "\n").encode("utf-8")


def value(v, t: float, **qualifiers) -> list:
    """A value with its qualifiers (``t``: the time stamp, s since the epoch)."""
    if isinstance(v, float) and not math.isfinite(v):
        v = None
    return [v, {"t": t, **qualifiers}]


def error(action: str, specifier: str | None, exc: SecopError, t: float) -> bytes:
    """The error reply to a request of ``action`` (an empty specifier stays empty, as the
    specification's ``error_meas:volt?  [...]``)."""
    return line("error_" + action, specifier or "", [exc.error_class, exc.text, {"t": t}])


def double(units: str, low: float | None = None, high: float | None = None, resolution: float | None = None,
           relative: float | None = None) -> dict:  # fmt: skip
    """A double's datainfo; ``resolution`` and ``relative`` are its ``absolute_resolution`` and
    ``relative_resolution`` (the changes a client need not be told of)."""
    d: dict = {"type": "double", "unit": units}
    if resolution is not None:
        d["absolute_resolution"] = resolution
    if relative is not None:
        d["relative_resolution"] = relative
    if low is not None and math.isfinite(low):
        d["min"] = low
    if high is not None and math.isfinite(high):
        d["max"] = high
    return d


def enum(members) -> dict:
    return {"type": "enum", "members": {m: i for i, m in enumerate(members)}}


def command(argument: dict | None = None, result: dict | None = None) -> dict:
    d: dict = {"type": "command"}
    if argument is not None:
        d["argument"] = argument
    if result is not None:
        d["result"] = result
    return d


__all__ = [
    "IDN", "MAX_LINE", "REPLY", "ERRORS", "IDLE", "WARN", "BUSY", "ERROR", "STATUS_DATAINFO", "SecopError",
    "Message", "parse", "line", "value", "error", "double", "enum", "command", "echo",
]  # fmt: skip
