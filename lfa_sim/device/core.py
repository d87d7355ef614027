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
import os
import secrets
from collections import OrderedDict, deque

import numpy as np
from lfa_protocol import VERSION, VERSIONS, LFAError, Request, speaks_1_1, speaks_1_2

from .. import __version__
from ..config import scenes
from ..engine import (
    CHANNEL_UNITS,
    CHANNELS,
    FLAG_LOW_LIGHT_NORMAL,
    FLAG_NAMES,
    FLAG_NO_CONTACT,
    FLAG_PIEZO_STOP,
    FLAG_STAGE_LIMIT,
    SLIDING,
    faults,
)
from ..errors import LfaSimError, ParameterError
from ..quantity import Quantity
from .ring import Ring
from .tables import (
    COMMANDS,
    F_N_LIMIT,
    PARAMETERS,
    PUBLISHED,
    RECORD_NAME,
    RETRY_MEMORY,
    RETRY_PEERS,
    SCENE_BYTES,
    SCENE_NAME,
    STATES,
    TARE_BLOCKS,
    checked,
    next_step,
)
from .waits import Waits

#: the commands lfa-zmq/1.2 added: a request of an older version does not see them
COMMANDS_1_2 = ("inject", "clear_injected")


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
        self.waits = Waits()  # the wait_until pending
        self.computer: list = []  # the computer's faults injected, for the server's next turn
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
        self.waits.end_session()
        self.seq = 0
        self.ring = Ring()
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
        commands = {c: cmd for c, cmd in COMMANDS.items() if speaks_1_2(v) or c not in COMMANDS_1_2}
        if not speaks_1_1(v):
            out["commands"] = {c: list(cmd.states) for c, cmd in commands.items()}
        else:
            out["commands"] = {
                c: {"states": list(cmd.states), "help": cmd.help,
                    "args": {a: q.metadata() for a, q in cmd.args.items()}}
                for c, cmd in commands.items()
            }  # fmt: skip
        if speaks_1_2(v):
            out["faults"] = faults.describe()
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
            "injected": [f["kind"] for f in self.injected],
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
        t = checked("value", Quantity("s", "instrument time to wait for", 0.0, 1e9), target, "value")
        if session is not None and session != self.session:
            raise LFAError(
                "SessionChanged",
                f"the instrument began another session ({self.session}, not {session})",
                "args",
            )
        if self.engine.time >= t:
            return {"t": self.engine.time}
        self.waits.add(peer, rid, t, self.engine.time, v)
        return None

    def forget_waits(self, peer) -> None:
        """A client went away: its pending waits are dropped."""
        self.waits.forget(peer)

    def due_waits(self):
        """``(peer, id, version, value, error)`` of the waits over: their time reached, or their
        session ended (an error then)."""
        return self.waits.due(self.engine.time)

    def read(self, name: str):
        par = PARAMETERS.get(name)
        if par is None:
            names = ", ".join(PARAMETERS)
            raise LFAError("NoSuchParameter", f"no parameter {name!r}: one of {names}", "name")
        return par.get(self)

    def last_sample(self, channel: str) -> float:
        """The last sample of a published channel (its unit's SI value)."""
        return self._last[channel]

    def status(self) -> dict:
        out = {
            "state": self.state,
            "fault": self.fault,
            "time": self.engine.time,
            "seq": self.seq,
            "controlled": self._lease_token is not None and self.now <= self._lease_until,
        }
        if self.injected:
            out["injected"] = self.injected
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
        # writes; a fault is injected by the world, not by a controller: any client may (1.2), so
        # that a script under test keeps its lease while a test injects into its instrument
        if op == "do" and req.name in COMMANDS_1_2:
            return self.do(req.name, req.args, req.v)
        self._require_lease(req.client, now)
        if op == "change":
            return self.change(req.name, req.value)
        if op == "do":
            return self.do(req.name, req.args, req.v)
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
        value = checked(name, par.quantity, value, "value")
        if self.fault:
            raise LFAError("Fault", f"latched fault: {self.fault}; clear it first", "name")
        par.set(self, float(value))
        return self.read(name)

    def do(self, command, args, v: str = VERSION):
        if command in COMMANDS_1_2 and not speaks_1_2(v):
            raise LFAError("NoSuchCommand", f"{command} is new in lfa-zmq/1.2 (the request: {v})", "name")
        if command not in COMMANDS:
            raise LFAError("NoSuchCommand", f"no command {command!r}: one of {', '.join(COMMANDS)}", "name")
        if self.state not in COMMANDS[command].states:
            raise LFAError(
                "IsBusy",
                f"{command} is not allowed while {self.state}{next_step(command, self.state)}",
                "name",
            )
        extra = getattr(self, "_do_" + command.replace(".", "_"))(args)
        return {**(extra or {}), "state": self.state}

    def _arg(self, command: str, args: dict, name: str, default=None):
        """An argument of a command, checked against its quantity (WrongType or RangeError)."""
        value = args.get(name, default)
        if value is None:
            raise LFAError("WrongType", f"{command} needs args.{name}", name)
        return checked(name, COMMANDS[command].args[name], value, name)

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

    # -- faults on demand (1.2) -----------------------------------------------------
    def _do_inject(self, args):
        """A fault of the instrument (the engine's, lfa_sim.engine.faults) or of the computer (the
        server's: ``computer`` holds what it is to do at its next turn)."""
        kind = self._arg("inject", args, "kind")
        params = {k: v for k, v in args.items() if k not in ("kind", "size", "duration", "at_position")}
        try:
            fault = faults.make(kind, args.get("size"), duration=args.get("duration"),
                                at_position=args.get("at_position"), **params)  # fmt: skip
        except ParameterError as exc:
            field = exc.name.split(".", 1)[-1]
            raise LFAError("RangeError", str(exc).removeprefix("parameter "), field) from None
        if faults.KINDS[kind].device:
            self.computer.append(fault.as_dict())
            return {"injected": fault.as_dict()}
        return {"injected": self.engine.inject(kind, fault.size, duration=args.get("duration"),
                                               at_position=fault.at_position, **fault.params)}  # fmt: skip

    def _do_clear_injected(self, args):
        n = self.engine.clear_injected() + len(self.computer)
        self.computer.clear()
        return {"cleared": n}

    @property
    def injected(self) -> list:
        """The faults injected and not yet over: the instrument's, then the computer's pending."""
        return [*self.engine.faults.listing(), *({**f, "on": False} for f in self.computer)]

    def restart(self):
        """What a restarted server is: a new session of the scene, nobody in control, idle."""
        self._load(self.scene)
        self._lease_token = None
        self._lease_until = -math.inf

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
            elif before in ("approaching", "in_contact", "sliding") and np.any(flags & FLAG_LOW_LIGHT_NORMAL):
                self.trip("normal head's light low (sum signal): the loop cannot read the normal force")
            elif before in ("in_contact", "sliding") and np.any(flags & FLAG_NO_CONTACT):
                self.trip("contact lost")
            elif before == "sliding" and np.any(flags & FLAG_STAGE_LIMIT):
                self.trip("stage at its travel limit (home_stage sends it back)")
        out = {"seq": self.seq, "t0": block.t0, "rate": self.rate, "channels": channels, "state": self.state}
        self.ring.keep(self.seq, self.encode(out) if self.encode else out)
        self.seq += 1
        return out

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
        return self.ring.fetch(args)


__all__ = ["Device", "STATES", "COMMANDS", "PARAMETERS", "SLIDING"]
