"""lfa-zmq/1.2 (and 1.1, 1.0): the wire contract between an LFA (real or simulated) and its clients.

Sans-I/O: bytes in, validated messages out, and back.  Both the server and
the driver import this module and nothing else of each other.  See
``protocols/SPEC.md`` for the specification a person reads.

* Every message is one msgpack map with string keys, unpacked with hard
  limits (:data:`LIMITS`) and ``strict_map_key``; a frame longer than
  :data:`MAX_MESSAGE` is refused before it is unpacked.
* numpy arrays travel as ``{"~nd": [dtype, shape, raw little-endian bytes]}``
  with the dtype from a short allow-list; never pickle.
* Requests: ``{"v", "id", "op", ...}``; replies: ``{"v", "id", "ok", ...}``,
  errors carry a class from :data:`ERROR_CLASSES` (SECoP's), a text and,
  where one is to blame, the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgpack
import numpy as np

V1_0 = "lfa-zmq/1.0"
V1_1 = "lfa-zmq/1.1"
V1_2 = "lfa-zmq/1.2"
VERSION = V1_2
#: the versions this codec reads; a reply is in the version of its request
VERSIONS = (V1_0, V1_1, V1_2)
#: data blocks are as in 1.0 and say so, so that 1.0 clients read them; events as in 1.1
BLOCK_VERSION = V1_0
EVENT_VERSION = V1_1


def speaks_1_1(v: str) -> bool:
    """Whether a request (or a server) of version ``v`` has what 1.1 added (SPEC.md): time stamps
    on replies, events, ``wait_until``, ``acquire(start=)``, recording commands, command
    arguments and help in ``describe``, and ``versions`` in ``identify``."""
    return v != V1_0


def speaks_1_2(v: str) -> bool:
    """Whether a request (or a server) of version ``v`` has what 1.2 added (SPEC.md): faults on
    demand (``do inject``, ``do clear_injected``, the kinds in ``describe``, ``injected`` in
    ``status`` and its event)."""
    return v not in (V1_0, V1_1)


#: a normal force has settled at its target when within this fraction of it, or within
#: SETTLED_ABS (N) for small targets: what "done" means for a client that sets the normal force
#: (the SECoP node's BUSY, the ophyd-async device's status) (SPEC.md)
SETTLED = 0.02
SETTLED_ABS = 20e-6


def settled(measured: float, target: float) -> bool:
    """Whether a measured normal force (N, a mean over the last 0.1 s or more) has settled at
    ``target`` (N): within :data:`SETTLED` of it, or :data:`SETTLED_ABS`."""
    return abs(measured - target) <= max(SETTLED * abs(target), SETTLED_ABS)


MAX_MESSAGE = 1 << 14  # bytes, a request frame: refused before it is unpacked
MAX_BLOCK = 64 << 20  # bytes, a data block frame, or a reply (fetch returns blocks)
MAX_FETCH = 48 << 20  # bytes of blocks one fetch returns at most (a client asks for fewer blocks)
MAX_TEXT = 1000  # characters of an error text
LIMITS = dict(
    max_str_len=MAX_MESSAGE,  # a string in a request is bounded by its frame (sim.load_scene's TOML)
    max_bin_len=MAX_BLOCK,
    max_array_len=1 << 12,
    max_map_len=1 << 10,
    max_ext_len=0,
)
DTYPES = {"<f8", "<f4", "<i8", "<i4", "<u2", "|u1", "|b1"}
OPS = ("identify", "describe", "read", "change", "do", "status", "ping", "lease", "fetch", "wait_until")
#: operations new in 1.1
OPS_1_1 = ("wait_until",)
ID_MAX = 64  # a request id is an int >= 0 or a string of at most this many characters

#: SECoP's error classes and ours; the text says what went wrong, the field where
ERROR_CLASSES = (
    "ProtocolError",  # the frame is not a valid lfa-zmq message
    "NoSuchCommand",
    "NoSuchParameter",
    "ReadOnly",
    "WrongType",
    "RangeError",
    "IsBusy",  # the command is not allowed in the instrument's state
    "NotControlling",  # a write without the control lease
    "Fault",  # an interlock tripped; latched until cleared
    "HardwareError",
    "Timeout",  # raised by clients: no reply in time
    "SessionChanged",  # raised by clients: the instrument started a new session (a new scene, a reset)
)


def cut(text, limit: int = MAX_TEXT) -> str:
    """``text`` as a string of at most ``limit`` characters (an error never echoes a whole input)."""
    text = str(text)
    return text if len(text) <= limit else text[: limit - 20] + f"... ({len(text)} chars)"


class LFAError(Exception):
    """An error reply (or a client-side failure) with its protocol class; the text and the field
    are cut to the protocol's limits, so that an error can always be sent."""

    def __init__(self, error_class: str, text: str, field: str | None = None):
        if error_class not in ERROR_CLASSES:
            error_class = "HardwareError"
        text = cut(text)
        field = None if field is None else cut(field, 128)
        super().__init__(f"{error_class}: {text}" + (f" (field {field!r})" if field else ""))
        self.error_class = error_class
        self.text = text
        self.field = field
        #: set where a request frame is decoded: the id and the version of the request it answers
        self.request_id: int | str | None = None
        self.version: str | None = None

    def as_dict(self) -> dict:
        out = {"class": self.error_class, "text": self.text}
        if self.field:
            out["field"] = self.field
        return out


class ProtocolError(LFAError):
    def __init__(self, text: str, field: str | None = None, request_id=None):
        super().__init__("ProtocolError", text, field)
        self.request_id = request_id  # the id of the refused request, when it could be read


# -- arrays -----------------------------------------------------------------------------------
def _default(obj):
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        dt = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
        a = a.astype(dt, copy=False)
        if dt.str not in DTYPES:
            raise TypeError(f"arrays of dtype {dt.str} are not part of {VERSION}")
        return {"~nd": [dt.str, list(a.shape), a.tobytes()]}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} cannot be sent in {VERSION}")


def _object_hook(d):
    if "~nd" in d:
        spec = d["~nd"]
        if len(d) != 1 or not isinstance(spec, list) or len(spec) != 3:
            raise ProtocolError("an array is {'~nd': [dtype, shape, bytes]}", "~nd")
        dtype, shape, raw = spec
        if dtype not in DTYPES:
            raise ProtocolError(f"array dtype {dtype!r} not allowed", "~nd")
        if (
            not isinstance(shape, list)
            or len(shape) > 4
            or not all(isinstance(n, int) and n >= 0 for n in shape)
        ):
            raise ProtocolError("array shape must be a list of at most 4 whole numbers >= 0", "~nd")
        if not isinstance(raw, bytes):
            raise ProtocolError("array data must be bytes", "~nd")
        dt = np.dtype(dtype)
        if math.prod(shape) * dt.itemsize != len(raw):
            raise ProtocolError("array data length does not match dtype and shape", "~nd")
        return np.frombuffer(raw, dtype=dt).reshape(shape)
    return d


def pack(obj, limit: int = MAX_MESSAGE) -> bytes:
    """One msgpack frame (arrays as raw bytes); refuses to build a frame over ``limit``."""
    out = msgpack.packb(obj, default=_default, use_bin_type=True)
    if len(out) > limit:
        raise ProtocolError(f"message of {len(out)} bytes exceeds {limit}")
    return out


def unpack(frame: bytes, limit: int = MAX_MESSAGE):
    """Decode one frame with the limits; every failure is a :class:`ProtocolError`."""
    if not isinstance(frame, (bytes, bytearray, memoryview)):
        raise ProtocolError("a frame must be bytes")
    if len(frame) > limit:
        raise ProtocolError(f"frame of {len(frame)} bytes exceeds {limit}")
    try:
        return msgpack.unpackb(
            bytes(frame), raw=False, strict_map_key=True, object_hook=_object_hook, **LIMITS
        )
    except LFAError:
        raise
    except Exception as exc:  # msgpack raises several types for hostile input
        raise ProtocolError(f"not a valid msgpack frame ({type(exc).__name__})") from None


# -- requests and replies ---------------------------------------------------------------------
@dataclass
class Request:
    id: int | str
    op: str
    name: str | None = None
    value: object = None
    args: dict = field(default_factory=dict)
    client: str | None = None  # who asks: the lease holder's token, or None for an observer
    v: str = VERSION  # the protocol version the request speaks (its reply speaks it too)


def _check_id(rid):
    if isinstance(rid, bool) or not (
        (isinstance(rid, int) and 0 <= rid < 2**63) or (isinstance(rid, str) and 0 < len(rid) <= ID_MAX)
    ):
        raise ProtocolError(
            f"the request id must be a whole number >= 0 or a string of 1-{ID_MAX} characters", "id"
        )


def encode_request(req: Request) -> bytes:
    """A request frame; one the other end would refuse (over the size or string limits) is
    refused here, with the reason, rather than sent."""
    msg: dict[str, object] = {"v": req.v, "id": req.id, "op": req.op}
    if req.name is not None:
        msg["name"] = req.name
    if req.value is not None:
        msg["value"] = req.value
    if req.args:
        msg["args"] = req.args
    if req.client is not None:
        msg["client"] = req.client
    frame = pack(msg)
    unpack(frame)  # within the limits the instrument unpacks with
    return frame


def decode_request(frame: bytes) -> Request:
    """A validated request; otherwise an :class:`LFAError` whose ``request_id`` is the request's
    id where it could be read (the frame is unpacked once, or its first keys read again when it
    breaks the limits)."""
    try:
        msg = unpack(frame)
    except LFAError as exc:
        exc.request_id = _leading_id(frame)
        exc.version = leading_version(frame)
        raise
    rid = None
    version = VERSION
    if isinstance(msg, dict):
        try:
            _check_id(msg.get("id"))
            rid = msg.get("id")
        except LFAError:
            pass
        if msg.get("v") in VERSIONS:
            version = msg["v"]
    try:
        return _request(msg)
    except LFAError as exc:
        exc.request_id = rid
        exc.version = version  # the error reply is in the version the client spoke, if it did
        raise


def _request(msg) -> Request:
    if not isinstance(msg, dict):
        raise ProtocolError("a request is a map")
    unknown = set(msg) - {"v", "id", "op", "name", "value", "args", "client"}
    if unknown:
        raise ProtocolError(f"unknown request keys {sorted(unknown)}", sorted(unknown)[0])
    v = msg.get("v")
    if v not in VERSIONS:
        raise ProtocolError(f"protocol version {str(v)[:40]!r}: this end speaks {', '.join(VERSIONS)}", "v")
    _check_id(msg.get("id"))
    op = msg.get("op")
    if op not in OPS or (not speaks_1_1(v) and op in OPS_1_1):
        raise LFAError("NoSuchCommand", f"unknown operation {op!r}: one of {', '.join(OPS)}", "op")
    name = msg.get("name")
    if name is not None and (not isinstance(name, str) or not 0 < len(name) <= 128):
        raise ProtocolError("name must be a string of 1-128 characters", "name")
    args = msg.get("args", {})
    if not isinstance(args, dict):
        raise ProtocolError("args must be a map", "args")
    client = msg.get("client")
    if client is not None and (not isinstance(client, str) or not 0 < len(client) <= ID_MAX):
        raise ProtocolError("client must be a token string", "client")
    return Request(id=msg["id"], op=op, name=name, value=msg.get("value"), args=args, client=client, v=v)


def _leading(frame, name: str):
    """The value of key ``name`` of a map whose first few keys hold it, read without unpacking
    the rest; None where it cannot be read."""
    try:
        u = msgpack.Unpacker(raw=False, max_buffer_size=len(frame) + 1, **LIMITS)
        u.feed(bytes(frame))
        n = u.read_map_header()
        for _ in range(min(n, 8)):
            key = u.unpack()
            if key == name:
                return u.unpack()
            u.skip()
    except Exception:  # noqa: BLE001 - hostile input: nothing then
        return None
    return None


def _leading_id(frame) -> int | str | None:
    """The ``id`` of a map whose first few keys hold it, read without unpacking the rest."""
    rid = _leading(frame, "id")
    try:
        _check_id(rid)
    except LFAError:
        return None
    return rid


def leading_version(frame) -> str:
    """The version a request frame says it speaks (read as :func:`_leading_id`), or :data:`VERSION`."""
    v = _leading(frame, "v")
    return v if v in VERSIONS else VERSION


def request_id_of(frame: bytes):
    """The id of a (possibly invalid) request, for the error reply; None if unreadable."""
    try:
        msg = unpack(frame)
        rid = msg.get("id") if isinstance(msg, dict) else None
        _check_id(rid)
        return rid
    except LFAError:
        return None


def encode_reply(rid, value=None, error: LFAError | None = None, v: str = VERSION, **extra) -> bytes:
    """A reply frame in version ``v``; replies may carry data (``fetch``), so they may be up to
    ``MAX_BLOCK``.  ``extra``: keys beside the value (1.1: ``t`` and ``wall``)."""
    msg = {"v": v, "id": rid, "ok": error is None}
    if error is not None:
        msg["error"] = error.as_dict()
    else:
        msg["value"] = value
    msg.update(extra)
    return pack(msg, limit=MAX_BLOCK)


def encode_blocks_reply(rid, frames: list, v: str = VERSION) -> bytes:
    """The reply to ``fetch`` from the blocks' frames as published (:func:`encode_block`), spliced
    in without unpacking them: the same bytes as ``encode_reply(rid, [block, ...])`` would give."""
    p = msgpack.Packer(use_bin_type=True)
    head = p.pack_map_header(4) + p.pack("v") + p.pack(v) + p.pack("id") + p.pack(rid)
    head += p.pack("ok") + p.pack(True) + p.pack("value") + p.pack_array_header(len(frames))
    out = b"".join([head, *frames])
    if len(out) > MAX_BLOCK:
        raise ProtocolError(f"reply of {len(out)} bytes exceeds {MAX_BLOCK}")
    return out


def decode_reply(frame: bytes) -> dict:
    """``{"id", "ok", "value" | "error", ...}``; raises :class:`ProtocolError` if malformed."""
    msg = unpack(frame, limit=MAX_BLOCK)
    if not isinstance(msg, dict) or msg.get("v") not in VERSIONS or "ok" not in msg or "id" not in msg:
        raise ProtocolError("not an lfa-zmq reply")
    if not msg["ok"]:
        err = msg.get("error")
        if not isinstance(err, dict) or "class" not in err or "text" not in err:
            raise ProtocolError("error reply without class and text")
    return msg


def error_from_reply(msg: dict) -> LFAError:
    err = msg["error"]
    return LFAError(str(err["class"]), str(err["text"]), err.get("field"))


# -- data blocks ------------------------------------------------------------------------------
TOPIC_DATA = b"data"
TOPIC_EVENT = b"event"


def encode_block(session: str, seq: int, t0: float, rate: float, channels: dict, state=None) -> bytes:
    """A data block: ``state``, the instrument's state at the block's end, where the sender knows it."""
    msg = {"v": BLOCK_VERSION, "session": session, "seq": seq, "t0": t0, "rate": rate, "channels": channels}
    if state is not None:
        msg["state"] = state
    return pack(msg, limit=MAX_BLOCK)


def decode_block(frame: bytes) -> dict:
    msg = unpack(frame, limit=MAX_BLOCK)
    if not isinstance(msg, dict) or msg.get("v") not in VERSIONS or not isinstance(msg.get("channels"), dict):
        raise ProtocolError("not an lfa-zmq data block")
    for key in ("session", "seq", "t0", "rate"):
        if key not in msg:
            raise ProtocolError(f"data block without {key}", key)
    return msg


def encode_event(session: str, name: str, value, t: float, wall: float) -> bytes:
    """An event (1.1, topic ``event``): a parameter or the state changed to ``value`` at instrument
    time ``t`` (s), wall time ``wall`` (s since the epoch)."""
    msg = {"v": EVENT_VERSION, "session": session, "name": name, "value": value, "t": t, "wall": wall}
    return pack(msg, limit=MAX_MESSAGE)


def decode_event(frame: bytes) -> dict:
    msg = unpack(frame)
    if not isinstance(msg, dict) or msg.get("v") not in VERSIONS or "name" not in msg or "t" not in msg:
        raise ProtocolError("not an lfa-zmq event")
    return msg


__all__ = [
    "V1_0",
    "V1_1",
    "V1_2",
    "speaks_1_1",
    "speaks_1_2",
    "settled",
    "SETTLED",
    "SETTLED_ABS",
    "VERSION",
    "VERSIONS",
    "BLOCK_VERSION",
    "EVENT_VERSION",
    "encode_event",
    "decode_event",
    "MAX_MESSAGE",
    "ERROR_CLASSES",
    "MAX_BLOCK",
    "MAX_FETCH",
    "MAX_TEXT",
    "cut",
    "encode_blocks_reply",
    "LFAError",
    "ProtocolError",
    "Request",
    "pack",
    "unpack",
    "encode_request",
    "decode_request",
    "request_id_of",
    "encode_reply",
    "decode_reply",
    "error_from_reply",
    "encode_block",
    "decode_block",
    "TOPIC_DATA",
    "TOPIC_EVENT",
]
