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

import heapq
import itertools
import math
import os
import re
import secrets
from collections import OrderedDict, deque
from dataclasses import dataclass, field, replace

import numpy as np
from lfa_protocol import MAX_FETCH, VERSION, VERSIONS, LFAError, Request, speaks_1_1

from . import __version__, scenes, schema
from .engine import (
    CHANNEL_SPECS,
    CHANNEL_UNITS,
    CHANNELS,
    FLAG_NAMES,
    FLAG_NO_CONTACT,
    FLAG_PIEZO_STOP,
    FLAG_STAGE_LIMIT,
    SLIDING,
)
from .errors import LfaSimError, short
from .quantity import OutOfSchema, Quantity

F_N_LIMIT = schema.VALUES["operating.normal_force"].quantity.high  # N, the proven range
STATES = ("idle", "approaching", "in_contact", "sliding", "manual", "retracting", "fault")


@dataclass(frozen=True)
class Parameter:
    """A parameter of the device: its metadata (from the schema where it is a scene value)."""

    quantity: Quantity
    readonly: bool
    source: str = ""  # the scene value or channel it is


def _scene(path: str, readonly=False, help: str | None = None) -> Parameter:
    q = schema.VALUES[path].quantity
    return Parameter(replace(q, help=help or q.help), readonly, path)


def _measured(channel: str) -> Parameter:
    spec = CHANNEL_SPECS[CHANNELS.index(channel)]
    return Parameter(Quantity(spec.units, f"{spec.help}; the last sample"), True, f"channel {channel}")


PARAMETERS = {
    "normal_force_setpoint": _scene("operating.normal_force", help="normal force the feedback loop holds"),
    "drive_speed": _scene("operating.drive_speed"),
    "loop_gain": _scene("loop.gain", help="P-gain of the normal-force loop: piezo extension per N of error"),
    "loop_integral_time": _scene("loop.integral_time", help="integral time T_i of the normal-force loop"),
    "sample_rate": _scene("daq.sample_rate", readonly=True),
    "block_samples": Parameter(Quantity("1", "samples per published data block", kind="int"), True),
    "state": Parameter(Quantity("", "instrument state", kind="enum", choices=STATES), True),
    "fault": Parameter(Quantity("", "the latched fault, empty if none", kind="str"), True),
    "time": Parameter(Quantity("s", "instrument time of the last sample"), True),
    "normal_force": _measured("normal_force"),
    "lateral_force": _measured("lateral_force"),
    "depth": _measured("depth"),
    "piezo_extension": _measured("piezo_extension"),
    "stage_position": _measured("stage_position"),
    "piezo_range": _scene("piezo.range", readonly=True),
}


@dataclass(frozen=True)
class Command:
    """A command of the device: the states it is allowed in, its arguments (name -> quantity)."""

    states: tuple
    help: str
    args: dict = field(default_factory=dict)


MOVING = ("approaching", "in_contact", "sliding", "manual", "retracting")
COMMANDS = {
    "approach": Command(
        ("idle",), "bring the tip down until the measured F_n reaches the setpoint",
        {"normal_force": PARAMETERS["normal_force_setpoint"].quantity},
    ),
    "start": Command(("in_contact",), "drive the stage at drive_speed"),
    "stop": Command(("sliding", "in_contact"), "stop the stage; the loop keeps holding F_n"),
    "retract": Command(MOVING + ("idle",), "stop the stage, back the piezo up to where the approach began"),
    "move_piezo": Command(
        ("in_contact", "manual"), "the loop off: the piezo to an extension; the stage at drive_speed",
        {"extension": replace(PARAMETERS["piezo_range"].quantity, low=0.0, help="piezo extension")},
    ),
    "load_calibration": Command(
        ("idle", "in_contact", "sliding", "manual"), "compute the data with these constants from now on",
        {
            "lateral_sensitivity": schema.VALUES["heads.lateral.sensitivity"].quantity,
            "normal_sensitivity": schema.VALUES["heads.normal.sensitivity"].quantity,
            "cross_nl": schema.VALUES["springs.cross_nl"].quantity,
        },
    ),
    "clear_fault": Command(("fault",), "clear a latched fault, once the tip is retracted"),
    "home_stage": Command(("idle",), "send the stage back to its origin"),
    "tare": Command(
        ("idle",), "zero the force channels: the mean of the last second, the tip out of contact, reads 0 N"
    ),
    "record": Command(
        STATES, "record every block into the server's data folder, as NAME.h5 (a name, never a path)",
        {"name": Quantity("", "the file's name, without .h5: letters, digits, _ and -", kind="str", high=64)},
    ),
    "stop_recording": Command(STATES, "stop recording; the file is closed"),
    "sim.reference_sample": Command(
        ("idle",), "a rigid reference sample with a lateral stop (calibration)",
        {"on": Quantity("", "true: the reference sample, false: the film", kind="bool")},
    ),
    "sim.load_scene": Command(
        ("idle", "fault"), "load a scene, a new session: one the server offers by name, or TOML text",
        {
            "scene": Quantity("", "the name of a built-in scene or of one in the server's scene folders",
                              kind="str", high=64),
            "toml": Quantity("", "a scene as TOML text", kind="str", high=12_000),
        },
    ),
    "sim.reset": Command(STATES, "start over with the scene: a new session"),
    "sim.inject_fault": Command(
        STATES, "latch a fault, as an interlock would",
        {"text": Quantity("", "the fault's text", kind="str", high=200)},
    ),
    "sim.time_scale": Command(
        STATES, "instrument seconds per wall second",
        {"factor": Quantity("1", "a factor on real time (or 'max': as fast as it runs)", 0.01, 1e4)},
    ),
}  # fmt: skip

#: the channels of a published block (the simulator's truth stays inside)
PUBLISHED = tuple(c for c in CHANNEL_SPECS if not c.simulated)
RETRY_MEMORY = 64  # answers remembered per peer, for retried requests
RETRY_PEERS = 256  # peers remembered (the least recently heard from is forgotten first)
RECORD_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
SCENE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
SCENE_BYTES = 64 << 10  # a scene file of a scene folder is read only up to this size
TARE_BLOCKS = 10  # blocks a tare averages (1 s): the heads' 1/f noise averages down over that
WAITS_PER_PEER = 16  # pending wait_until per client
MAX_WAIT = 1e6  # s of instrument time a wait may reach ahead
RING_BLOCKS = 600  # blocks kept for fetch (60 s at 10 blocks per second)
RING_BYTES = 256 << 20  # ... and at most these bytes of them (at high sample rates, fewer blocks)
FETCH_BLOCKS = 100  # blocks one fetch returns at most
FETCH_BYTES = MAX_FETCH  # bytes one fetch returns at most (a reply frame holds 64 MiB)


class Device:
    """One simulated LFA.  ``now`` is the caller's clock (s); nothing here reads a clock."""

    def __init__(
        self, scene: str = "table1", lease_time: float = 2.0, block_seconds: float = 0.1, now=0.0,
        scene_dirs: tuple = (), encode=None,
    ):  # fmt: skip
        """``scene``: a built-in name or a TOML file (the server's own choice);
        ``scene_dirs``: the folders whose ``NAME.toml`` files ``sim.load_scene`` may name (never a
        path from the wire); ``encode(block) -> object``: what the ring keeps of each block (the
        server keeps the encoded frames, so that a fetch is a splice; default the block itself)."""
        self.lease_time = float(lease_time)
        self.block_seconds = float(block_seconds)
        self.scene_dirs = tuple(scene_dirs)
        self.encode = encode
        self._replies: OrderedDict = OrderedDict()  # peer -> OrderedDict(id -> (digest, outcome))
        self._lease_token: str | None = None
        self._lease_until = -math.inf
        self.time_scale = 1.0  # instrument seconds per wall second; inf: as fast as it runs
        self.recording: dict | None = None  # the server's recording: file, entry, error
        self.recorder_control = None  # the server's hook for do record / stop_recording
        self._waits: dict = {}  # peer -> {request id: version}: the waits pending
        self._due: list = []  # a heap of (target time, order, peer, id, session, version)
        self._wait_order = itertools.count()
        self._ended: list = []  # (peer, id, version) of waits whose session ended
        self._load(scenes.load(scene))
        self.now = now

    # -- scene ---------------------------------------------------------------------
    def _load(self, scene: scenes.Scene):
        """Start a new session with ``scene``: its engine is built (and its tick loop loaded)
        before anything of the old one is replaced, so a scene that fails leaves all as it was."""
        engine = scene.engine()
        engine.hold()
        engine.warm_up()
        self.scene = scene
        self.engine = engine
        self.rate = self.engine.sample_rate
        self.block_samples = max(1, int(round(self.block_seconds * self.rate)))
        self.session = secrets.token_hex(8)  # a new scene or a reset is a new session: seq restarts
        self._ended += [(peer, rid, v) for peer, mine in self._waits.items() for rid, v in mine.items()]
        self._waits, self._due = {}, []
        self.seq = 0
        self.ring: deque = deque(maxlen=RING_BLOCKS)
        self._ring_bytes = 0
        self.fault = ""
        names = ("normal_force", "lateral_force", "depth", "piezo_extension", "stage_position")
        self._last = {name: 0.0 for name in names}
        self._free: deque = deque(maxlen=TARE_BLOCKS)  # mean forces of the last blocks, the tip free

    def scene_by_name(self, name: str) -> scenes.Scene:
        """A scene the server offers: built-in, or ``NAME.toml`` in one of its scene folders."""
        if not SCENE_NAME.fullmatch(name):
            raise LFAError(
                "RangeError", f"scene {name!r}: a name of letters, digits, '_', '-' or '.'", "scene"
            )
        if name in scenes.BUILTIN:
            return scenes.load(name)
        for folder in self.scene_dirs:
            path = os.path.join(folder, name + ".toml")
            if not os.path.isfile(path):
                continue
            if os.path.islink(path) or os.path.dirname(os.path.realpath(path)) != os.path.realpath(folder):
                raise LFAError(
                    "RangeError", f"scene {name!r}: a link, not a scene file of the folder", "scene"
                )
            if os.path.getsize(path) > SCENE_BYTES:
                raise LFAError("RangeError", f"scene {name!r}: over {SCENE_BYTES >> 10} KiB", "scene")
            try:
                return scenes.load(path)
            except LfaSimError:
                raise LFAError(
                    "RangeError", f"scene {name!r} in the server's scene folder is not a valid scene "
                    "(the server's operator can check it with `lfa-sim run FILE`)", "scene",
                ) from None  # fmt: skip
        offered = list(scenes.BUILTIN) + sorted(
            f[:-5] for d in self.scene_dirs if os.path.isdir(d) for f in os.listdir(d) if f.endswith(".toml")
        )
        raise LFAError("RangeError", f"no scene {name!r}: one of {', '.join(offered)}", "scene")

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
            "versions": list(VERSIONS),
            "instrument": "lateral force apparatus",
            "simulated": True,
            "software": f"lfa-sim {__version__}",
            "scene": self.scene.name,
            "session": self.session,
            "sample_rate": self.rate,
            "channels": {name: CHANNEL_UNITS[name] for name in CHANNELS if not name.startswith("true_")},
        }

    def describe(self, v: str = VERSION) -> dict:
        """Every parameter (units, limits, dtype, shape, precision, description, readonly, the
        choices of an enum), the channels of a block, the meaning of each flag bit, and each
        command: in 1.0 the states it is allowed in; in 1.1 those, its help and its arguments."""
        out = {}
        for name, par in PARAMETERS.items():
            out[name] = {**par.quantity.metadata(), "readonly": par.readonly}
        out["channels"] = {
            c.name: {"units": c.units, "dtype": c.dtype, "shape": [self.block_samples], "description": c.help}
            for c in PUBLISHED
        }
        out["flags"] = {str(bit): text for bit, text in FLAG_NAMES.items()}
        if not speaks_1_1(v):
            out["commands"] = {c: list(cmd.states) for c, cmd in COMMANDS.items()}
        else:
            out["commands"] = {
                c: {"states": list(cmd.states), "help": cmd.help,
                    "args": {a: q.metadata() for a, q in cmd.args.items()}}
                for c, cmd in COMMANDS.items()
            }  # fmt: skip
        return out

    def snapshot(self) -> dict:
        """What 1.1 publishes as events when it changes: the state, the fault, the writable
        parameters, who controls, the recording."""
        e = self.engine
        return {
            "state": self.state,
            "fault": self.fault,
            "normal_force_setpoint": e.setpoint,
            "drive_speed": self.read("drive_speed"),
            "loop_gain": e.loop_gain,
            "loop_integral_time": e.loop_integral_time,
            "controlled": self.lease_token is not None,
            "recording": dict(self.recording) if self.recording else None,
        }

    # -- waiting for instrument time (1.1) -----------------------------------------------
    def wait_until(self, peer, rid, target, v: str = VERSION, session: str | None = None) -> dict | None:
        """The reply now if instrument time has reached ``target`` (s); else None, and the reply
        comes from :meth:`due_waits` once it has (a repeated id from a peer waits once).
        ``session``: the session the client waits in; another one is refused (the instrument
        was restarted or reset meanwhile, and its clock is another).

        Each client has at most :data:`WAITS_PER_PEER` pending, the controller's not counted
        against anyone; a client's waits go with it (:meth:`forget_waits`), so that no client's
        waits can refuse another's."""
        t = _checked("value", Quantity("s", "instrument time to wait for", 0.0, 1e9), target, "value")
        if session is not None and session != self.session:
            raise LFAError(
                "SessionChanged",
                f"the instrument began another session ({self.session}, not {session})",
                "args",
            )
        if self.engine.time >= t:
            return {"t": self.engine.time}
        mine = self._waits.get(peer, {})
        if rid in mine:
            return None
        if len(mine) >= WAITS_PER_PEER:
            raise LFAError(
                "IsBusy",
                f"this client has {len(mine)} waits pending already (at most {WAITS_PER_PEER})",
                "value",
            )
        if t > self.engine.time + MAX_WAIT:
            raise LFAError(
                "RangeError", f"value = {t!r}: at most {MAX_WAIT:g} s of instrument time ahead", "value"
            )
        mine[rid] = v
        self._waits[peer] = mine
        heapq.heappush(self._due, (float(t), next(self._wait_order), peer, rid, self.session, v))
        return None

    def forget_waits(self, peer) -> None:
        """A client went away: its pending waits are dropped (their replies would go nowhere);
        the heap of due times is rebuilt when most of it is such dropped waits."""
        if self._waits.pop(peer, None) is None:
            return
        live = sum(len(m) for m in self._waits.values())
        if len(self._due) > 2 * live + 1024:
            self._due = [w for w in self._due if w[3] in self._waits.get(w[2], ())]
            heapq.heapify(self._due)

    def due_waits(self):
        """``(peer, id, version, value, error)`` of the waits over: their time reached, or their
        session ended (an error then)."""
        out = [(peer, rid, v, None, LFAError("SessionChanged", "the session changed while waiting", "value"))
               for peer, rid, v in self._ended]  # fmt: skip
        self._ended = []
        while self._due and self._due[0][0] <= self.engine.time:
            _, _, peer, rid, _session, v = heapq.heappop(self._due)
            mine = self._waits.get(peer)
            if mine is None or mine.pop(rid, None) is None:
                continue  # its client went away
            if not mine:
                del self._waits[peer]
            out.append((peer, rid, v, {"t": self.engine.time}, None))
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
        out = {
            "state": self.state,
            "fault": self.fault,
            "time": self.engine.time,
            "seq": self.seq,
            "controlled": self._lease_token is not None and self.now <= self._lease_until,
        }
        if self.recording is not None:
            out["recording"] = dict(self.recording)
        return out

    @property
    def pace(self) -> float:
        """The time scale in force.  At ``max`` the instrument runs as fast as it can while a client
        holds the control lease, and at real time while nobody does: an idle instrument neither
        races ahead of its users (its heads drifting for simulated hours) nor burns a core."""
        if self.time_scale == float("inf") and self.lease_token is None:
            return 1.0
        return self.time_scale

    @property
    def lease_token(self) -> str | None:
        """The token of the current control lease (None if nobody controls)."""
        if self._lease_token is not None and self.now <= self._lease_until:
            return self._lease_token
        return None

    # -- requests ------------------------------------------------------------------
    def handle(self, req: Request, now: float, peer: bytes | str = b"", digest: bytes = b"") -> object:
        """Answer ``req``; raises :class:`LFAError` for an error reply.

        A write or lease request repeated with the same id by the same peer (a retry) gets the
        first answer and is not run again; ``digest`` identifies the request's body, and an id
        reused with another body is refused.  The memory is per peer (each keeps its last
        :data:`RETRY_MEMORY` answers), so no client can evict another's.
        """
        self.now = now
        self.check_lease(now)
        remembered = req.op in ("change", "do", "lease")
        if remembered:
            mine = self._replies.get(peer)
            if mine is not None and req.id in mine:
                self._replies.move_to_end(peer)
                seen, ok, value = mine[req.id]
                if seen != digest:
                    raise LFAError(
                        "ProtocolError", f"request id {req.id!r} was used for another request", "id"
                    )
                if ok:
                    return value
                raise value
        try:
            value = self._dispatch(req, now)
        except LFAError as exc:
            if remembered:
                self._remember(peer, req.id, (digest, False, exc))
            raise
        if remembered:
            self._remember(peer, req.id, (digest, True, value))
        return value

    def _remember(self, peer, rid, outcome):
        mine = self._replies.setdefault(peer, OrderedDict())
        self._replies.move_to_end(peer)
        mine[rid] = outcome
        while len(mine) > RETRY_MEMORY:
            mine.popitem(last=False)
        while len(self._replies) > RETRY_PEERS:
            self._replies.popitem(last=False)

    def _dispatch(self, req: Request, now: float):
        op = req.op
        if op == "identify":
            return self.identify()
        if op == "describe":
            return self.describe(req.v)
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
            if token is None or token != self._lease_token or now > self._lease_until:
                raise LFAError("NotControlling", "no current control lease for this token", "client")
            self._lease_token = None
            self._lease_until = -math.inf
            if self.state == "sliding":
                self.engine.stop()  # nobody controls it any more: the stage stops, the loop holds F_n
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
                self.trip("the control lease lapsed: the stage was stopped and the tip retracted")

    # -- writes --------------------------------------------------------------------
    def change(self, name, value):
        if name not in PARAMETERS:
            raise LFAError("NoSuchParameter", f"no parameter {name!r}", "name")
        par = PARAMETERS[name]
        if par.readonly:
            raise LFAError("ReadOnly", f"{name} is read-only", "name")
        value = _checked(name, par.quantity, value, "value")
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
        if self.state not in COMMANDS[command].states:
            raise LFAError(
                "IsBusy",
                f"{command} is not allowed while {self.state}{_next_step(command, self.state)}",
                "name",
            )
        extra = getattr(self, "_do_" + command.replace(".", "_"))(args)
        return {**(extra or {}), "state": self.state}

    def _arg(self, command: str, args: dict, name: str, default=None):
        """An argument of a command, checked against its quantity (WrongType or RangeError)."""
        value = args.get(name, default)
        if value is None:
            raise LFAError("WrongType", f"{command} needs args.{name}", name)
        return _checked(name, COMMANDS[command].args[name], value, name)

    def _do_approach(self, args):
        self.engine.approach(float(self._arg("approach", args, "normal_force", self.engine.setpoint)))

    def _do_start(self, args):
        self.engine.start()

    def _do_stop(self, args):
        self.engine.stop()

    def _do_retract(self, args):
        self.engine.retract()

    def _do_move_piezo(self, args):
        x = self._arg("move_piezo", args, "extension")
        rng = self.engine.piezo_range
        if x > rng:
            raise LFAError("RangeError", f"extension = {x!r}: expected 0 to {rng:g} m", "extension")
        self.engine.set_piezo(float(x))  # the loop is off; the stage runs at drive_speed
        self.engine.drive_stage()

    def _do_load_calibration(self, args):
        names = ("lateral_sensitivity", "normal_sensitivity", "cross_nl")
        values = [float(self._arg("load_calibration", args, n)) for n in names]
        self.engine.apply_calibration(*values)

    def _do_home_stage(self, args):
        self.engine.home_stage()

    def _do_tare(self, args):
        if len(self._free) < TARE_BLOCKS:
            # a whole second with the tip free: just after a retract the springs and the heads'
            # filters still settle, and a shorter mean would take that in as the zero
            wait = (TARE_BLOCKS - len(self._free)) * self.block_seconds
            raise LFAError(
                "IsBusy", f"tare needs {TARE_BLOCKS * self.block_seconds:g} s with the tip out of contact: "
                f"wait {wait:.3g} s", "name",
            )  # fmt: skip
        lateral, normal = np.mean(np.array(self._free), axis=0)
        try:
            self.engine.tare(float(lateral), float(normal))
        except LfaSimError as exc:
            raise LFAError("HardwareError", str(exc), "name") from None
        self._free.clear()  # the blocks to come show the new zero

    def _do_record(self, args):
        name = self._arg("record", args, "name")
        if not RECORD_NAME.fullmatch(name):
            raise LFAError("WrongType", f"name {name[:64]!r}: letters, digits, '_' or '-', no path", "name")
        return self._recorder("start", name)

    def _do_stop_recording(self, args):
        return self._recorder("stop", None)

    def _recorder(self, action, name):
        if self.recorder_control is None:
            raise LFAError("HardwareError", "this instrument has no data folder to record into", "name")
        return self.recorder_control(action, name)

    def _do_sim_reference_sample(self, args):
        self.engine.use_reference_sample(self._arg("sim.reference_sample", args, "on", True))

    def _do_clear_fault(self, args):
        if not self.engine.retracted:
            raise LFAError("IsBusy", "the tip is still retracting", "name")
        self.fault = ""

    def _do_sim_load_scene(self, args):
        if ("scene" in args) == ("toml" in args):
            raise LFAError(
                "WrongType", "sim.load_scene needs args.scene (a name) or args.toml (text)", "args"
            )
        try:
            if "toml" in args:
                text = self._arg("sim.load_scene", args, "toml")
                scene = scenes.from_text(text, "from-client")
            else:
                scene = self.scene_by_name(self._arg("sim.load_scene", args, "scene"))
            self._load(scene)
        except LfaSimError as exc:
            raise LFAError("RangeError", str(exc), "scene") from None

    def _do_sim_reset(self, args):
        self._load(self.scene)

    def _do_sim_inject_fault(self, args):
        self.trip(self._arg("sim.inject_fault", args, "text", "injected fault"))

    def _do_sim_time_scale(self, args):
        f = args.get("factor")
        self.time_scale = float("inf") if f == "max" else float(self._arg("sim.time_scale", args, "factor"))

    def trip(self, text: str):
        """Latch a fault (an interlock tripped): the tip retracts, the stage stops.  The text is
        kept printable (no control characters) and at most 300 characters."""
        self.fault = "".join(ch if ch.isprintable() else " " for ch in str(text))[:300]
        self.engine.retract()

    # -- data ----------------------------------------------------------------------
    def advance(self) -> dict:
        """The next data block (a dict ready for the codec), after the interlocks."""
        before = self.state
        block = self._step()
        d = block.data
        channels = {k: v for k, v in d.items() if k != "flags" and not k.startswith("true_")}
        flags = d["flags"].astype(np.uint16)
        channels["flags"] = flags
        for name in self._last:
            self._last[name] = float(d[name][-1])
        # what a tare zeroes: the block's mean forces, if the tip was out of contact throughout
        if np.all(flags & FLAG_NO_CONTACT):
            self._free.append((float(np.mean(d["lateral_force"])), float(np.mean(d["normal_force"]))))
        else:
            self._free.clear()
        # interlocks
        if not self.fault:
            if float(np.max(d["normal_force"])) > F_N_LIMIT:
                self.trip(f"normal force above {F_N_LIMIT:g} N")
            elif before in ("approaching", "in_contact", "sliding") and np.any(flags & FLAG_PIEZO_STOP):
                self.trip("piezo at its range limit")
            elif before in ("in_contact", "sliding") and np.any(flags & FLAG_NO_CONTACT):
                self.trip("contact lost")
            elif before == "sliding" and np.any(flags & FLAG_STAGE_LIMIT):
                self.trip("stage at its travel limit (home_stage sends it back)")
        out = {"seq": self.seq, "t0": block.t0, "rate": self.rate, "channels": channels, "state": self.state}
        self._keep(self.seq, self.encode(out) if self.encode else out)
        self.seq += 1
        return out

    def _keep(self, seq: int, entry):
        """A block into the ring, which holds at most :data:`RING_BLOCKS` blocks and
        :data:`RING_BYTES` bytes (the oldest go first)."""
        if len(self.ring) == self.ring.maxlen:
            self._ring_bytes -= _size(self.ring[0][1])
        self.ring.append((seq, entry))
        self._ring_bytes += _size(entry)
        while self._ring_bytes > RING_BYTES and len(self.ring) > 1:
            self._ring_bytes -= _size(self.ring.popleft()[1])

    def _step(self):
        """The engine's next block.  Whatever fails inside it (the contact integration, a state
        gone non-finite, a bug) is a hardware error of the instrument, never of the device: the
        fault latches with its reason, and a fresh engine of the same scene takes over, retracted,
        on the same clock and in the same session (the blocks keep their order and times)."""
        e = self.engine
        try:
            block = e.advance(self.block_samples)
            d = block.data
            total = np.sum(d["normal_force"]) + np.sum(d["lateral_force"]) + np.sum(d["depth"])
            if not math.isfinite(float(total)):
                raise FloatingPointError("the instrument's state became non-finite (NaN or infinite samples)")
            return block
        except Exception as exc:  # noqa: BLE001 - the device's failure boundary: every failure is a fault
            known = isinstance(exc, (LfaSimError, FloatingPointError))
            text = f"hardware error: {exc if known else f'{type(exc).__name__}: {exc}'}"[:300]
        engine = self.scene.engine()
        engine.hold()
        engine.continue_clock(e.time)
        self.engine = engine
        self.fault = text
        self._free.clear()
        return engine.advance(self.block_samples)

    def fetch(self, args: dict):
        """Blocks ``from_seq`` .. ``to_seq`` (inclusive, at most 100) still in the ring, as kept."""
        a, b = args.get("from_seq"), args.get("to_seq")
        for key, v in (("from_seq", a), ("to_seq", b)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise LFAError("WrongType", f"{key} must be a whole number >= 0", key)
        if b < a or b - a >= FETCH_BLOCKS:
            raise LFAError(
                "RangeError", f"to_seq must be from from_seq to from_seq + {FETCH_BLOCKS - 1}", "to_seq"
            )
        if not self.ring or a < self.ring[0][0] or b > self.ring[-1][0]:
            kept = f"{self.ring[0][0]}..{self.ring[-1][0]}" if self.ring else "none"
            raise LFAError("RangeError", f"blocks {a}..{b} are not kept (kept: {kept})", "from_seq")
        first = self.ring[0][0]
        kept = [self.ring[s - first][1] for s in range(a, b + 1)]
        size = sum(_size(k) for k in kept)
        if size > FETCH_BYTES:
            each = max(1, FETCH_BYTES * len(kept) // size)
            raise LFAError(
                "RangeError", f"blocks {a}..{b} are {size / 2**20:.0f} MiB: a fetch carries at most "
                f"{FETCH_BYTES >> 20} MiB ({each} blocks at this rate)", "to_seq",
            )  # fmt: skip
        return kept


def _size(entry) -> int:
    """The bytes a ring entry holds: an encoded frame's length, or a block's arrays."""
    if isinstance(entry, (bytes, bytearray, memoryview)):
        return len(entry)
    return sum(v.nbytes for v in entry["channels"].values()) + 64


def _next_step(command: str, state: str) -> str:
    """What to do first, for a command the state does not allow (the text of its IsBusy)."""
    allowed = COMMANDS[command].states
    if state == "fault":
        return ": clear the fault first, once the tip is retracted (`lfa-sim ctl clear-fault`)"
    if state in ("approaching", "retracting"):
        return f": wait until the instrument has finished {state}"
    if "idle" in allowed and state in ("in_contact", "sliding", "manual"):
        return ": retract first (`lfa-sim ctl retract`)"
    if "in_contact" in allowed and state == "idle":
        return ": approach first (the tip must be in contact)"
    if state == "sliding" and "in_contact" in allowed:
        return ": stop the stage first (`lfa-sim ctl stop`)"
    return ""


def _checked(name: str, q: Quantity, value, field: str):
    """``value`` as the quantity takes it, or an error reply: WrongType (not of its kind) or
    RangeError (of its kind, outside its limits)."""
    try:
        return q.check(value)
    except OutOfSchema as exc:
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if q.kind in ("float", "int"):
            of_kind = number and (q.kind == "float" or isinstance(value, int))
            of_kind = of_kind and (not isinstance(value, float) or math.isfinite(value))
        else:
            of_kind = isinstance(value, str) and q.kind in ("str", "enum")
        cls = "RangeError" if of_kind else "WrongType"
        raise LFAError(cls, f"{name} = {short(value)}: expected {exc.expected}", field) from None


__all__ = ["Device", "STATES", "COMMANDS", "PARAMETERS", "SLIDING"]
