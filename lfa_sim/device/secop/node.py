"""The instrument as a SECoP node, sans-I/O: lines and blocks in, lines out.

Modules (``protocols/SECOP.md`` has the table), each declared once in :meth:`Node._declare`
(its accessibles with their datainfo and how each is read), from which ``describe``,
``read``, ``activate`` and the updates all come:

* ``normal_force`` (Drivable): ``value`` the measured F_n (the mean of the last
  block), ``target`` the setpoint; changing the target while retracted
  approaches, in contact it moves the setpoint; BUSY until F_n has settled
  within 2% (or 20 uN) of the target in contact;
* ``drive_speed`` (Drivable): ``value`` the stage's speed over the last block,
  ``target`` the drive speed; a new target with the tip in contact drives the
  stage at it (BUSY until it is there); ``stop`` while BUSY stops the stage,
  at the target it changes nothing;
* ``lateral_force``, ``depth``, ``piezo_extension`` (Readable): the mean of the
  last block, its standard deviation as ``_spread``;
* ``instrument`` (Readable): the state, and the commands ``_approach``, ``_start``,
  ``_stop``, ``_retract``, ``_clear_fault``, ``_home_stage``, ``_tare``.

Every module has SECoP's ``pollinterval`` (s): an activated client is sent a parameter's
update at most once per poll interval and only when it changed by more than its datainfo's
resolution; a status change goes out at once.  Each client's updates are also capped at
:data:`UPDATE_RATE` lines a second, so that at ``--speed max`` no client is flooded.

The control lease: SECoP has no access control, so the node holds one lfa-zmq lease on behalf
of its clients.  The first SECoP client that changes something or runs a command takes it (if
no lfa-zmq client holds it: then SECoP writes are refused with ``Impossible``), the node renews
it while a client that wrote is live (it sent a request within :data:`LIVE` s, or it reads the
updates it activated: frappy's client pings after 5 s without a line), lets it lapse when none
is (a frozen writer: the instrument goes safe, as with a frozen lfa-zmq controller), and gives it
back when the last writer disconnects; other SECoP clients may write too (the lease is the
node's).  Reads, ``activate`` and updates are open to every
client.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import lfa_secop as S
import numpy as np
from lfa_protocol import LFAError, Request, settled

from ... import __version__
from ...engine import CHANNEL_SPECS, CHANNELS
from ..tables import COMMANDS, PARAMETERS, STATES

AT_SPEED = 0.02  # of the target: the stage is at speed
#: the instrument module's commands: the device's command of each name
INSTRUMENT_COMMANDS = {
    "_approach": "approach", "_start": "start", "_stop": "stop", "_retract": "retract",
    "_clear_fault": "clear_fault", "_home_stage": "home_stage", "_tare": "tare",
}  # fmt: skip
READABLES = ("lateral_force", "depth", "piezo_extension")
#: the changes of a measured value a client is not told of (datainfo's absolute_resolution, by
#: unit; relative_resolution is RELATIVE): below the heads' noise
RESOLUTION = {"N": 1e-7, "m": 1e-10, "m/s": 1e-10}
RELATIVE = 1e-5
POLLINTERVAL = S.double("s", 0.1, 120.0)
DEFAULT_POLL = 0.1  # s: as often as blocks come at real time
UPDATE_RATE = 200.0  # update lines per second per client, at most (with a burst of twice that)
#: s within which a client that took the lease must show it lives (a request, or updates read)
LIVE = 10.0
#: the states in which a module is busy: a command refused then is IsBusy, otherwise Impossible
BUSY_STATES = ("approaching", "retracting")


def _units(channel: str) -> str:
    return CHANNEL_SPECS[CHANNELS.index(channel)].units


@dataclass(frozen=True)
class Accessible:
    """One accessible of a module: its description and datainfo, whether it is read-only, and
    how its value is read (parameters) or what it does (commands: the node's method)."""

    description: str
    datainfo: dict
    readonly: bool = True
    get: Callable | None = None

    @property
    def command(self) -> bool:
        return self.datainfo["type"] == "command"

    def describe(self) -> dict:
        return {"description": self.description, "datainfo": self.datainfo, "readonly": self.readonly}


@dataclass(frozen=True)
class Module:
    description: str
    classes: tuple
    accessibles: dict

    @property
    def parameters(self) -> tuple:
        return tuple(k for k, a in self.accessibles.items() if not a.command)


@dataclass
class Connection:
    modules: set = field(default_factory=set)  # the modules whose updates it activated
    wrote: bool = False  # took the lease for the node
    heard: float = 0.0  # monotonic s of its last request
    drained: float = 0.0  # monotonic s when it had last read everything it was sent
    sent: dict = field(default_factory=dict)  # (module, parameter) -> the value last sent
    due: dict = field(default_factory=dict)  # module -> wall time its next updates are due
    tokens: float = 2 * UPDATE_RATE
    stamp: float = 0.0


class Node:
    def __init__(self, device, equipment_id: str = "lfa-sim"):
        self.device = device
        self.equipment_id = equipment_id
        self.conns: dict = {}
        self._ids = itertools.count(1)
        self._token: str | None = None
        self._renewed = -math.inf
        self._force_busy = False  # a change of normal_force:target not yet settled
        self._force_blocks = 0
        self._speed_busy = False
        self._block: dict | None = None  # the last block; its statistics taken when asked for
        self._stats: tuple | None = None  # (block, means, spreads, speed)
        self.modules = self._declare()
        self.pollinterval = dict.fromkeys(self.modules, DEFAULT_POLL)
        self._description = self.describe()

    # -- the modules, declared once ----------------------------------------------------------
    def _declare(self) -> dict:
        dev = self.device
        sp, ds = PARAMETERS["normal_force_setpoint"].quantity, PARAMETERS["drive_speed"].quantity
        status = Accessible("the module's state", S.STATUS_DATAINFO)

        def measured(units):
            return S.double(units, resolution=RESOLUTION.get(units), relative=RELATIVE)

        def common(module, value, **accessibles):
            """value, status, pollinterval first (as frappy orders them: secop-ophyd needs the
            status before it builds a movable), then the module's own."""
            poll = Accessible(
                "the interval of this module's updates to an activated client (s)", POLLINTERVAL,
                readonly=False, get=lambda: self.pollinterval[module],
            )  # fmt: skip
            return {"value": value, "status": status, "pollinterval": poll, **accessibles}

        stop = Accessible("stop: the approach (retract) or the stage; at the target nothing", S.command())
        modules = {
            "normal_force": Module(
                "the normal force the feedback loop holds; a new target approaches (retracted) or moves "
                "the setpoint (in contact)", ("Drivable",),
                common("normal_force",
                       value=Accessible("measured normal force, the mean of the last block", measured("N"),
                                        get=lambda: self._mean("normal_force")),
                       target=Accessible(sp.help, S.double("N", sp.low, sp.high), readonly=False,
                                         get=lambda: dev.read("normal_force_setpoint")),
                       _spread=Accessible("standard deviation of the measured normal force over the last "
                                          "block", measured("N"), get=lambda: self._spread("normal_force")),
                       stop=stop),
            ),
            "drive_speed": Module(
                "the stage's drive speed; a new target with the tip in contact drives the stage at it",
                ("Drivable",),
                common("drive_speed",
                       value=Accessible("the stage's speed over the last block", measured("m/s"),
                                        get=lambda: self._statistics()[2]),
                       target=Accessible(ds.help, S.double("m/s", ds.low, ds.high), readonly=False,
                                         get=lambda: dev.read("drive_speed")),
                       stop=stop),
            ),
        }  # fmt: skip
        for name in READABLES:
            u = _units(name)
            modules[name] = Module(
                f"measured {name.replace('_', ' ')}, block statistics", ("Readable",),
                common(name,
                       value=Accessible(f"the mean of the last block ({u})", measured(u),
                                        get=lambda n=name: self._mean(n)),
                       _spread=Accessible(f"standard deviation over the last block ({u})", measured(u),
                                          get=lambda n=name: self._spread(n))),
            )  # fmt: skip
        cmds = {c: Accessible(COMMANDS[d].help, S.command()) for c, d in INSTRUMENT_COMMANDS.items()}
        modules["instrument"] = Module(
            "the lateral force apparatus: its state and its commands", ("Readable",),
            common("instrument", value=Accessible("the instrument's state", S.enum(STATES),
                                                  get=lambda: STATES.index(dev.state)), **cmds),
        )  # fmt: skip
        return modules

    def describe(self) -> dict:
        return {
            "equipment_id": self.equipment_id,
            "description": "lfa-sim: a virtual lateral force apparatus (simulated)",
            "firmware": f"lfa-sim {__version__}",
            "modules": {
                name: {"description": m.description, "interface_classes": list(m.classes), "features": [],
                       "implementation": "lfa_sim.device.secop.node",
                       "accessibles": {k: a.describe() for k, a in m.accessibles.items()}}
                for name, m in self.modules.items()
            },
        }  # fmt: skip

    # -- connections -----------------------------------------------------------------
    def connect(self, conn, now: float = 0.0) -> None:
        self.conns[conn] = Connection(heard=now, drained=now)

    def drained(self, conn, now: float) -> None:
        """``conn`` has read everything it was sent (the shell saw its queues empty)."""
        c = self.conns.get(conn)
        if c is not None:
            c.drained = now

    def live(self, c: Connection, now: float) -> bool:
        """A client shows it lives by a request within :data:`LIVE` s, or, activated, by reading
        its updates within :data:`LIVE` s: an open socket alone is not enough."""
        return now - c.heard <= LIVE or (bool(c.modules) and now - c.drained <= LIVE)

    def idle(self, now: float, limit: float) -> list:
        """The connections that have sent nothing for ``limit`` s and read no updates as long."""
        return [
            conn for conn, c in self.conns.items()
            if now - c.heard > limit and (not c.modules or now - c.drained > limit)
        ]  # fmt: skip

    def disconnect(self, conn, now: float) -> None:
        c = self.conns.pop(conn, None)
        if c and c.wrote and not any(o.wrote for o in self.conns.values()):
            self._release(now)

    # -- the lease -------------------------------------------------------------------
    def _ask(self, op, now, name=None, value=None, args=None, token=None):
        req = Request(id=next(self._ids), op=op, name=name, value=value, args=args or {}, client=token)
        try:
            return self.device.handle(req, now, peer=b"\0secop")
        except LFAError as exc:
            raise S.SecopError(self._error_class(exc), exc.text) from None

    def _error_class(self, exc: LFAError) -> str:
        """SECoP's class for an error of the device: a command in the wrong state is IsBusy while
        the instrument moves on its own (approaching, retracting), IsError with a latched fault,
        and Impossible otherwise."""
        if exc.error_class == "IsBusy" and "not allowed while" in exc.text:
            state = self.device.state
            return "IsError" if state == "fault" else "IsBusy" if state in BUSY_STATES else "Impossible"
        return exc.error_class

    def _lease(self, conn, now) -> str:
        if self._token is None or self.device.lease_token != self._token:
            if self.device.lease_token is not None:
                raise S.SecopError("Impossible", "another client controls the instrument (over lfa-zmq)")
            self._token = self._ask("lease", now, value="acquire")["token"]
            self._renewed = now
        self.conns[conn].wrote = True
        return self._token

    def _release(self, now):
        if self._token is not None and self.device.lease_token == self._token:
            self._ask("lease", now, value="release", token=self._token)
        self._token = None

    def tick(self, now: float) -> None:
        """Renew the node's lease while a client that wrote is live (call every turn of the
        server's loop); a frozen or vanished writer lets it lapse, which makes the instrument
        safe as a lapsed lfa-zmq lease does."""
        if self._token is None:
            return
        if self.device.lease_token != self._token:
            self._token = None  # lapsed or taken over: the next write takes it again
            return
        writers = [c for c in self.conns.values() if c.wrote]
        if not any(self.live(c, now) for c in writers):
            return
        if now - self._renewed > self.device.lease_time / 4:
            self._ask("lease", now, value="renew", token=self._token)
            self._renewed = now

    # -- what the modules show ---------------------------------------------------------
    def _statistics(self) -> tuple:
        """``(means, spreads, stage speed)`` of the last block, taken once per block when first
        asked for (at ``--speed max`` most blocks are never looked at)."""
        blk = self._block
        if blk is None:
            return {}, {}, 0.0
        if self._stats is not None and self._stats[0] is blk:
            return self._stats[1:]
        ch = blk["channels"]
        means, spreads = {}, {}
        for name in ("normal_force", *READABLES):
            x = np.asarray(ch[name], dtype=float)
            means[name], spreads[name] = float(np.mean(x)), float(np.std(x))
        pos = np.asarray(ch["stage_position"], dtype=float)
        speed = float((pos[-1] - pos[0]) / max(pos.size - 1, 1) * blk["rate"]) if pos.size > 1 else 0.0
        self._stats = (blk, means, spreads, speed)
        return means, spreads, speed

    def _mean(self, name):
        return self._statistics()[0].get(name, 0.0)

    def _spread(self, name):
        return self._statistics()[1].get(name, 0.0)

    def _status(self, module: str):
        dev = self.device
        if dev.fault:
            return [S.ERROR, dev.fault]
        if module == "normal_force" and (dev.state == "approaching" or self._force_busy):
            return [S.BUSY, "approaching" if dev.state == "approaching" else "settling"]
        if module == "drive_speed" and self._speed_busy:
            return [S.BUSY, "accelerating"]
        if module == "instrument" and dev.state in BUSY_STATES:
            return [S.BUSY, dev.state]
        return [S.IDLE, dev.state]

    def _get(self, module: str, param: str):
        if param == "status":
            return self._status(module)
        acc = self.modules[module].accessibles.get(param)
        if acc is None or acc.command:
            raise S.SecopError("NoSuchParameter", f"{module} has no parameter {param!r}")
        return acc.get()

    # -- requests ----------------------------------------------------------------------
    def handle(self, conn, raw: bytes, now: float, wall: float) -> list:
        """The lines to send (``(connection, bytes)``) in answer to one line from ``conn``."""
        c = self.conns.get(conn)
        if c is not None:
            c.heard = now
        try:
            msg = S.parse(raw)
        except S.SecopError as exc:
            return [(conn, S.error(exc.action, exc.specifier, exc, wall))]
        if msg.action == "*IDN?":
            return [(conn, (S.IDN + "\n").encode())]
        spec = S.echo(msg.specifier or "", 127)
        try:
            return self._handle(conn, msg, now, wall)
        except S.SecopError as exc:
            return [(conn, S.error(msg.action, spec, exc, wall))]
        except Exception as exc:  # noqa: BLE001 - the node never dies of a line, as lfa-zmq's server
            err = S.SecopError("InternalError", f"{type(exc).__name__}: {exc}")
            return [(conn, S.error(msg.action, spec, err, wall))]

    def _split(self, spec):
        if not spec:
            raise S.SecopError("ProtocolError", "a module:accessible is needed")
        module, _, name = spec.partition(":")
        if module not in self.modules:
            raise S.SecopError(
                "NoSuchModule", f"no module {S.echo(module)!r}: one of {', '.join(self.modules)}"
            )
        return module, name or "value", self.modules[module].accessibles

    def _handle(self, conn, msg, now, wall) -> list:
        a = msg.action
        if a == "describe":
            return [(conn, S.line("describing", ".", self._description))]
        if a == "ping":
            if msg.data is not None:
                raise S.SecopError("ProtocolError", "ping takes an identifier, no data")
            return [(conn, S.line("pong", msg.specifier or "", S.value(None, wall)))]
        if a == "help":
            return [(conn, S.line("helping", ".", "read, change, do, activate, describe, ping, *IDN?"))]
        if a == "activate":
            modules = self._modules(msg.specifier)
            c = self.conns[conn]
            c.modules.update(modules)
            out = []
            for m in modules:
                c.due[m] = wall + self.pollinterval[m]
                for p in self.modules[m].parameters:
                    v = self._get(m, p)
                    c.sent[m, p] = v
                    out.append((conn, S.line("update", f"{m}:{p}", S.value(v, wall))))
            return out + [(conn, S.line("active", msg.specifier))]
        if a == "deactivate":
            modules = self._modules(msg.specifier)
            self.conns[conn].modules.difference_update(modules)
            return [(conn, S.line("inactive", msg.specifier))]
        return self._accessible(conn, msg, now, wall)

    def _accessible(self, conn, msg, now, wall) -> list:
        """read, change or do of one module's accessible."""
        a = msg.action
        module, name, accessibles = self._split(msg.specifier)
        if name not in accessibles:
            cls = "NoSuchCommand" if a == "do" else "NoSuchParameter"
            raise S.SecopError(cls, f"{module} has no {S.echo(name)!r}: one of {', '.join(accessibles)}")
        acc = accessibles[name]
        spec = f"{module}:{name}"
        if a == "read":
            if acc.command:
                raise S.SecopError("NoSuchParameter", f"{spec} is a command")
            return [(conn, S.line("reply", spec, S.value(self._get(module, name), wall)))]
        if a == "change":
            if acc.command or acc.readonly:
                raise S.SecopError("ReadOnly", f"{spec} cannot be changed")
            if name == "pollinterval":
                return self._change_poll(conn, module, msg.data, wall)
            return self._change(conn, module, msg.data, now, wall)
        if not acc.command:
            raise S.SecopError("NoSuchCommand", f"{spec} is a parameter")
        if msg.data is not None:
            raise S.SecopError("WrongType", f"{spec} takes no argument")
        self._do(conn, module, name, now)
        out = [(conn, S.line("done", spec, S.value(None, wall)))]
        return self._status_updates(wall) + out

    def _modules(self, spec) -> list:
        if spec:
            if spec not in self.modules:
                raise S.SecopError(
                    "NoSuchModule", f"no module {S.echo(spec)!r}: one of {', '.join(self.modules)}"
                )
            return [spec]
        return list(self.modules)

    def _change_poll(self, conn, module, value, wall) -> list:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise S.SecopError("WrongType", f"{module}:pollinterval takes a number of seconds")
        low, high = POLLINTERVAL["min"], POLLINTERVAL["max"]
        if not low <= value <= high:
            raise S.SecopError(
                "RangeError", f"{module}:pollinterval = {value!r}: expected {low:g} to {high:g} s"
            )
        self.pollinterval[module] = float(value)
        spec = f"{module}:pollinterval"
        text = S.line("update", spec, S.value(float(value), wall))
        others = [(c, text) for c, s in self.conns.items() if module in s.modules and c is not conn]
        return others + [(conn, S.line("changed", spec, S.value(float(value), wall)))]

    def _change(self, conn, module, value, now, wall) -> list:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise S.SecopError("WrongType", f"{module}:target takes a number, not {S.echo(str(value), 40)}")
        token = self._lease(conn, now)
        dev = self.device
        if module == "normal_force":
            if dev.state == "idle":
                self._ask("do", now, name="approach", args={"normal_force": value}, token=token)
            else:
                self._ask("change", now, name="normal_force_setpoint", value=value, token=token)
            self._force_busy, self._force_blocks = True, 0
        else:
            self._ask("change", now, name="drive_speed", value=value, token=token)
            if dev.state == "in_contact":  # a new target always moves it: the stage starts
                self._ask("do", now, name="start", token=token)
            self._speed_busy = dev.state == "sliding"
        # BUSY goes out before the changed reply: a client that waits for IDLE sees the move begin
        spec = f"{module}:target"
        return self._status_updates(wall, (module,)) + [
            (conn, S.line("changed", spec, S.value(self._get(module, "target"), wall)))
        ]

    def _do(self, conn, module, name, now):
        token = self._lease(conn, now)
        dev = self.device
        if module == "instrument":
            command = INSTRUMENT_COMMANDS[name]
            if command == "start" and dev.state == "sliding":
                return  # already driven (a new drive_speed target starts the stage too)
            args = {"normal_force": dev.read("normal_force_setpoint")} if command == "approach" else {}
            self._ask("do", now, name=command, args=args, token=token)
            if command == "approach":
                self._force_busy, self._force_blocks = True, 0
            if command == "start":
                self._speed_busy = True  # until the stage is at the drive speed
            return
        # stop of a Drivable: the move in progress ends; at the target nothing changes
        if module == "normal_force" and dev.state == "approaching":
            self._ask("do", now, name="retract", token=token)
        elif module == "drive_speed" and self._speed_busy and dev.state == "sliding":
            self._ask("do", now, name="stop", token=token)
        self._force_busy = self._force_busy and module != "normal_force"
        self._speed_busy = self._speed_busy and module != "drive_speed"

    def _status_updates(self, wall, modules=("normal_force", "drive_speed", "instrument")) -> list:
        """The status of ``modules`` to every connection that activated them (and noted as sent,
        so that the change back is sent too)."""
        out = []
        for c, s in self.conns.items():
            for m in modules:
                if m in s.modules:
                    status = self._status(m)
                    s.sent[m, "status"] = status
                    out.append((c, S.line("update", f"{m}:status", S.value(status, wall))))
        return out

    # -- blocks ------------------------------------------------------------------------
    def after_block(self, block: dict, wall: float) -> list:
        """Take in a published block; the updates due to the active connections."""
        self._block = block
        if self._force_busy or self._speed_busy:
            self._settle()
        out = []
        for conn, c in self.conns.items():
            if c.modules:
                out += self._updates(conn, c, wall)
        return out

    def _updates(self, conn, c: Connection, wall: float) -> list:
        """A connection's updates: every status that changed, and each module's parameters that
        changed by more than their resolution once its poll interval has passed; at most
        :data:`UPDATE_RATE` lines a second (the rest wait for the next turn)."""
        c.tokens = min(2 * UPDATE_RATE, c.tokens + (wall - c.stamp) * UPDATE_RATE)
        c.stamp = wall
        out = []
        for m in c.modules:
            status = self._status(m)
            if c.sent.get((m, "status")) != status:
                c.sent[m, "status"] = status
                out.append((conn, S.line("update", f"{m}:status", S.value(status, wall))))
        for m in c.modules:
            if wall < c.due.get(m, 0.0) or c.tokens < 1:
                continue
            c.due[m] = wall + self.pollinterval[m]
            for p in self.modules[m].parameters:
                if p == "status":
                    continue
                v = self._get(m, p)
                if not _changed(c.sent.get((m, p)), v, self.modules[m].accessibles[p].datainfo):
                    continue
                c.sent[m, p] = v
                out.append((conn, S.line("update", f"{m}:{p}", S.value(v, wall))))
        c.tokens -= len(out)
        return out

    def _settle(self):
        dev = self.device
        if self._force_busy:
            self._force_blocks += 1
            target = dev.read("normal_force_setpoint")
            near = settled(self._mean("normal_force"), target)
            in_contact = dev.state in ("in_contact", "sliding")
            if (
                dev.fault
                or (in_contact and near and self._force_blocks >= 2)
                or dev.state in ("idle", "retracting")
            ):
                self._force_busy = False
        if self._speed_busy:
            target = dev.read("drive_speed")
            speed = self._statistics()[2]
            if dev.state != "sliding" or abs(speed - target) <= AT_SPEED * abs(target) or dev.fault:
                self._speed_busy = False


def _changed(old, new, datainfo: dict) -> bool:
    """Whether ``new`` differs from what a client was last sent by more than the datainfo's
    resolution (a value of another kind, or the first, always)."""
    if old is None or type(old) is not type(new) or not isinstance(new, float):
        return old != new
    if not (math.isfinite(old) and math.isfinite(new)):
        return old != new
    tol = max(datainfo.get("absolute_resolution", 0.0), datainfo.get("relative_resolution", 0.0) * abs(new))
    return abs(new - old) > tol


__all__ = ["Node", "INSTRUMENT_COMMANDS", "READABLES"]
