"""The LFA as a device, sans-I/O: requests and time in, replies and data blocks out.

The states of a real instrument and the commands each allows::

    idle --approach--> approaching --(F_n reached)--> in_contact --start--> sliding
      ^                                                   ^  <---stop----     |
      +------------- retracting <--retract--(any moving state)----------------+
    fault (latched): an interlock tripped or the control lease lapsed; the tip is
    retracted and the stage stopped; clear_fault (once retracted) returns to idle.

Interlocks, checked on every block: the measured F_n above 150 mN, the piezo at
an end stop while approaching or in contact, contact lost while in contact or
sliding, the stage at its travel limit while sliding (``home_stage``, when
idle, sends it back).

One client at a time holds the control lease (``lease acquire``), renewed by
heartbeats (``lease renew``) within ``lease_time``; every write (``change``,
``do``) needs it.  A request is answered once per (peer, id): a retry gets the
first answer again and is not executed twice.  The last blocks are kept in a
bounded ring for ``fetch``.  Tests drive this object without any socket.
"""

from __future__ import annotations

import math
import secrets
from collections import OrderedDict, deque

import numpy as np
from lfa_protocol import VERSION, LFAError, Request

from . import __version__, scenes
from .engine import CHANNEL_UNITS, CHANNELS, FLAG_NO_CONTACT, FLAG_PIEZO_STOP, FLAG_STAGE_LIMIT, SLIDING
from .errors import LfaSimError

F_N_LIMIT = 150e-3  # N, the proven range of the instrument
STATES = ("idle", "approaching", "in_contact", "sliding", "manual", "retracting", "fault")
COMMANDS = {
    # command: states it is allowed in
    "approach": ("idle",),
    "start": ("in_contact",),
    "stop": ("sliding", "in_contact"),
    "retract": ("approaching", "in_contact", "sliding", "manual", "retracting", "idle"),
    "move_piezo": ("in_contact", "manual"),
    "load_calibration": ("idle", "in_contact", "sliding", "manual"),
    "clear_fault": ("fault",),
    "home_stage": ("idle",),
    "sim.reference_sample": ("idle",),
    "sim.load_scene": ("idle", "fault"),
    "sim.reset": STATES,
    "sim.inject_fault": STATES,
    "sim.time_scale": STATES,
}
PARAMETERS = {
    # name: (units, low, high, readonly, description)
    "normal_force_setpoint": ("N", 400e-9, F_N_LIMIT, False, "normal force the feedback loop holds"),
    "drive_speed": ("m/s", 0.0, 1e-3, False, "stage speed while sliding (the real LFA: 1-40 um/s)"),
    "loop_gain": (
        "m/N",
        1e-9,
        1e-2,
        False,
        "P-gain of the normal-force loop: piezo extension per N of error",
    ),
    "loop_integral_time": ("s", 1e-5, 10.0, False, "integral time T_i of the normal-force loop"),
    "sample_rate": ("Hz", None, None, True, "acquisition rate"),
    "block_samples": ("1", None, None, True, "samples per published data block"),
    "state": ("", None, None, True, "instrument state: " + ", ".join(STATES)),
    "fault": ("", None, None, True, "the latched fault, empty if none"),
    "time": ("s", None, None, True, "instrument time of the last sample"),
    "normal_force": ("N", None, None, True, "measured normal force, last sample"),
    "lateral_force": ("N", None, None, True, "measured lateral force, last sample"),
    "depth": ("m", None, None, True, "tip depth (piezo less normal deflection), last sample"),
    "piezo_extension": ("m", None, None, True, "piezo extension, last sample"),
    "stage_position": ("m", None, None, True, "stage position, last sample"),
    "piezo_range": ("m", None, None, True, "travel of the piezo"),
}
DUPLICATE_MEMORY = 256  # replies remembered per device, for retried requests
RING_BLOCKS = 600  # blocks kept for fetch (60 s at 10 blocks per second)


class Device:
    """One simulated LFA.  ``now`` is the caller's clock (s); nothing here reads a clock."""

    def __init__(self, scene: str = "table1", lease_time: float = 2.0, block_seconds: float = 0.1, now=0.0):
        self.lease_time = float(lease_time)
        self.block_seconds = float(block_seconds)
        self._replies: OrderedDict = OrderedDict()
        self._lease_token: str | None = None
        self._lease_until = -math.inf
        self.time_scale = 1.0  # instrument seconds per wall second; inf: as fast as it runs
        self._load(scene)
        self.now = now

    # -- scene ---------------------------------------------------------------------
    def _load(self, scene: str):
        self.scene = scenes.load(scene)
        self.engine = self.scene.engine()
        self.engine.hold()
        self.engine.warm_up()
        self.rate = self.engine.sample_rate
        self.block_samples = max(1, int(round(self.block_seconds * self.rate)))
        self.session = secrets.token_hex(8)  # a new scene or a reset is a new session: seq restarts
        self.seq = 0
        self.ring: deque = deque(maxlen=RING_BLOCKS)
        self.fault = ""
        names = ("normal_force", "lateral_force", "depth", "piezo_extension", "stage_position")
        self._last = {name: 0.0 for name in names}

    # -- state ---------------------------------------------------------------------
    @property
    def state(self) -> str:
        if self.fault:
            return "fault"
        e = self.engine
        phase = e.phase
        if phase == "retracting":
            return "idle" if e.retracted else "retracting"
        if phase == "approaching":
            return "approaching"
        if phase == "sliding":
            return "sliding"
        if phase == "manual piezo":
            return "manual"
        return "in_contact"

    def identify(self) -> dict:
        return {
            "protocol": VERSION,
            "instrument": "lateral force apparatus",
            "simulated": True,
            "software": f"lfa-sim {__version__}",
            "scene": self.scene.name,
            "session": self.session,
            "sample_rate": self.rate,
            "channels": {name: CHANNEL_UNITS[name] for name in CHANNELS if not name.startswith("true_")},
        }

    def describe(self) -> dict:
        out = {}
        for name, (units, low, high, ro, text) in PARAMETERS.items():
            out[name] = {"units": units, "limits": [low, high], "readonly": ro, "description": text}
        out["commands"] = {c: list(allowed) for c, allowed in COMMANDS.items()}
        return out

    def read(self, name: str):
        e = self.engine
        if name == "normal_force_setpoint":
            return e.setpoint
        if name == "drive_speed":
            return e.drive_speed
        if name == "loop_gain":
            return e.loop_gain
        if name == "loop_integral_time":
            return e.loop_integral_time
        if name == "sample_rate":
            return self.rate
        if name == "block_samples":
            return self.block_samples
        if name == "state":
            return self.state
        if name == "piezo_range":
            return self.engine.piezo_range
        if name == "fault":
            return self.fault
        if name == "time":
            return e.time
        if name in self._last:
            return self._last[name]
        raise LFAError("NoSuchParameter", f"no parameter {name!r}: one of {', '.join(PARAMETERS)}", "name")

    def status(self) -> dict:
        return {
            "state": self.state,
            "fault": self.fault,
            "time": self.engine.time,
            "seq": self.seq,
            "controlled": self._lease_token is not None and self.now <= self._lease_until,
        }

    # -- requests ------------------------------------------------------------------
    def handle(self, req: Request, now: float, peer: bytes | str = b"") -> object:
        """Answer ``req``; raises :class:`LFAError` for an error reply.  Retries are not re-run."""
        self.now = now
        self.check_lease(now)
        key = (peer, req.id, req.op, req.name)
        if req.op in ("change", "do", "lease") and key in self._replies:
            ok, value = self._replies[key]
            if ok:
                return value
            raise value
        try:
            value = self._dispatch(req, now)
        except LFAError as exc:
            self._remember(key, (False, exc), req)
            raise
        self._remember(key, (True, value), req)
        return value

    def _remember(self, key, outcome, req):
        if req.op in ("change", "do", "lease"):
            self._replies[key] = outcome
            while len(self._replies) > DUPLICATE_MEMORY:
                self._replies.popitem(last=False)

    def _dispatch(self, req: Request, now: float):
        op = req.op
        if op == "identify":
            return self.identify()
        if op == "describe":
            return self.describe()
        if op == "status":
            return self.status()
        if op == "ping":
            return {"t": now}
        if op == "read":
            if req.name is None:
                raise LFAError("ProtocolError", "read needs a name", "name")
            return self.read(req.name)
        if op == "fetch":
            return self.fetch(req.args)
        if op == "lease":
            return self.lease(req.value, req.client, now)
        # writes
        self._require_lease(req.client, now)
        if op == "change":
            return self.change(req.name, req.value)
        if op == "do":
            return self.do(req.name, req.args)
        raise LFAError("NoSuchCommand", f"unknown operation {op!r}", "op")

    # -- the lease -----------------------------------------------------------------
    def lease(self, action, token, now: float):
        if action == "acquire":
            if self._lease_token is not None and now <= self._lease_until and token != self._lease_token:
                raise LFAError("IsBusy", "another client holds the control lease", "value")
            self._lease_token = token if token and token == self._lease_token else secrets.token_hex(12)
            self._lease_until = now + self.lease_time
            return {"token": self._lease_token, "lease_time": self.lease_time}
        if action == "renew":
            if token is None or token != self._lease_token or now > self._lease_until:
                raise LFAError("NotControlling", "no current control lease for this token", "client")
            self._lease_until = now + self.lease_time
            return {"token": token, "lease_time": self.lease_time}
        if action == "release":
            if token is not None and token == self._lease_token:
                self._lease_token = None
                self._lease_until = -math.inf
            return {"released": True}
        raise LFAError("WrongType", f"lease action {action!r}: acquire, renew or release", "value")

    def _require_lease(self, token, now):
        if token is None or token != self._lease_token or now > self._lease_until:
            raise LFAError(
                "NotControlling", "writes need the control lease (an observer may only read)", "client"
            )

    def check_lease(self, now: float):
        """A lease that lapsed while the tip was in use: go safe and latch the fault."""
        if self._lease_token is not None and now > self._lease_until:
            self._lease_token = None
            if self.state not in ("idle", "fault"):
                self._trip("the control lease lapsed: the stage was stopped and the tip retracted")

    # -- writes --------------------------------------------------------------------
    def change(self, name, value):
        if name not in PARAMETERS:
            raise LFAError("NoSuchParameter", f"no parameter {name!r}", "name")
        units, low, high, ro, _ = PARAMETERS[name]
        if ro:
            raise LFAError("ReadOnly", f"{name} is read-only", "name")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise LFAError("WrongType", f"{name} takes a finite number ({units})", "value")
        if not (low <= value <= high):
            raise LFAError("RangeError", f"{name} = {value!r}: expected {low:g} to {high:g} {units}", "value")
        if self.fault:
            raise LFAError("Fault", f"latched fault: {self.fault}; clear it first", "name")
        e = self.engine
        if name == "normal_force_setpoint":
            e.set_setpoint(float(value))
        elif name == "drive_speed":
            e.set_drive_speed(float(value))
        elif name == "loop_gain":
            e.set_gains(float(value), e.loop_integral_time)
        elif name == "loop_integral_time":
            e.set_gains(e.loop_gain, float(value))
        return self.read(name)

    def do(self, command, args):
        if command not in COMMANDS:
            raise LFAError("NoSuchCommand", f"no command {command!r}: one of {', '.join(COMMANDS)}", "name")
        if self.state not in COMMANDS[command]:
            raise LFAError("IsBusy", f"{command} is not allowed while {self.state}", "name")
        e = self.engine
        if command == "approach":
            fn = args.get("normal_force", e.setpoint)
            if isinstance(fn, bool) or not isinstance(fn, (int, float)) or not (400e-9 <= fn <= F_N_LIMIT):
                raise LFAError(
                    "RangeError", f"normal_force = {fn!r}: expected 4e-07 to 0.15 N", "normal_force"
                )
            e.approach(float(fn))
        elif command == "start":
            e.start()
        elif command == "stop":
            e.stop()
        elif command == "retract":
            e.retract()
        elif command == "move_piezo":
            x = args.get("extension")
            rng = e.piezo_range
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not (0.0 <= x <= rng):
                raise LFAError("RangeError", f"extension = {x!r}: expected 0 to {rng:g} m", "extension")
            e.set_piezo(float(x))  # the loop is off; the stage runs at drive_speed
            e.drive_stage()
        elif command == "load_calibration":
            try:
                e.apply_calibration(
                    float(args["lateral_sensitivity"]),
                    float(args["normal_sensitivity"]),
                    float(args["cross_nl"]),
                )
            except (KeyError, TypeError, ValueError):
                text = "load_calibration needs lateral_sensitivity, normal_sensitivity (V/m) and cross_nl"
                raise LFAError("WrongType", text, "args") from None
            except LfaSimError as exc:
                raise LFAError("RangeError", str(exc), "args") from None
        elif command == "home_stage":
            e.home_stage()
        elif command == "sim.reference_sample":
            e.use_reference_sample(bool(args.get("on", True)))
        elif command == "clear_fault":
            if not e.retracted:
                raise LFAError("IsBusy", "the tip is still retracting", "name")
            self.fault = ""
        elif command == "sim.load_scene":
            name = args.get("scene")
            if not isinstance(name, str):
                raise LFAError("WrongType", "sim.load_scene needs args.scene, a scene name", "scene")
            try:
                self._load(name)
            except LfaSimError as exc:
                raise LFAError("RangeError", str(exc), "scene") from None
        elif command == "sim.reset":
            self._load(self.scene.name if self.scene.name in scenes.BUILTIN else "table1")
        elif command == "sim.inject_fault":
            self._trip(str(args.get("text", "injected fault")))
        elif command == "sim.time_scale":
            f = args.get("factor")
            if f == "max":
                f = float("inf")
            if isinstance(f, bool) or not isinstance(f, (int, float)) or not f > 0:
                raise LFAError("RangeError", "sim.time_scale needs args.factor > 0 or 'max'", "factor")
            self.time_scale = float(f)
        return {"state": self.state}

    def _trip(self, text: str):
        self.fault = text
        self.engine.retract()

    # -- data ----------------------------------------------------------------------
    def advance(self) -> dict:
        """The next data block (a dict ready for the codec), after the interlocks."""
        before = self.state
        try:
            block = self.engine.advance(self.block_samples)
        except LfaSimError as exc:
            # the instrument failed, the device does not: latch it, start over retracted
            text = f"hardware error: {exc}"
            self._load(self.scene.name if self.scene.name in scenes.BUILTIN else "table1")
            self.fault = text
            block = self.engine.advance(self.block_samples)
        d = block.data
        channels = {k: v for k, v in d.items() if k != "flags" and not k.startswith("true_")}
        flags = d["flags"].astype(np.uint16)
        channels["flags"] = flags
        for name in self._last:
            self._last[name] = float(d[name][-1])
        # interlocks
        if not self.fault:
            if float(np.max(d["normal_force"])) > F_N_LIMIT:
                self._trip(f"normal force above {F_N_LIMIT:g} N")
            elif before in ("approaching", "in_contact", "sliding") and np.any(flags & FLAG_PIEZO_STOP):
                self._trip("piezo at its range limit")
            elif before in ("in_contact", "sliding") and np.any(flags & FLAG_NO_CONTACT):
                self._trip("contact lost")
            elif before == "sliding" and np.any(flags & FLAG_STAGE_LIMIT):
                self._trip("stage at its travel limit (home_stage sends it back)")
        out = {"seq": self.seq, "t0": block.t0, "rate": self.rate, "channels": channels, "state": self.state}
        self.ring.append(out)
        self.seq += 1
        return out

    def fetch(self, args: dict):
        """Blocks ``from_seq`` .. ``to_seq`` (inclusive) still in the ring."""
        a, b = args.get("from_seq"), args.get("to_seq")
        for key, v in (("from_seq", a), ("to_seq", b)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise LFAError("WrongType", f"{key} must be a whole number >= 0", key)
        if b < a or b - a >= 100:
            raise LFAError("RangeError", "to_seq must be from from_seq to from_seq + 99", "to_seq")
        have = {blk["seq"]: blk for blk in self.ring}
        missing = [s for s in range(a, b + 1) if s not in have]
        if missing:
            raise LFAError("RangeError", f"blocks {missing[0]}..{missing[-1]} are no longer kept", "from_seq")
        return [have[s] for s in range(a, b + 1)]


__all__ = ["Device", "STATES", "COMMANDS", "PARAMETERS", "SLIDING"]
