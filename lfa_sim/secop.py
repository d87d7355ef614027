"""The instrument as a SECoP node, sans-I/O: lines and blocks in, lines out.

Modules (``protocols/SECOP.md`` has the table):

* ``normal_force`` (Drivable): ``value`` the measured F_n (the mean of the last
  block), ``target`` the setpoint; changing the target while retracted
  approaches, in contact it moves the setpoint; BUSY until F_n has settled
  within 2% (or 20 uN) of the target in contact;
* ``drive_speed`` (Drivable): ``value`` the stage's speed over the last block,
  ``target`` the drive speed; BUSY while the sliding stage gets there;
* ``lateral_force``, ``depth``, ``piezo_extension`` (Readable): the mean of the
  last block, its standard deviation as ``spread``;
* ``instrument`` (Readable): the state, and the commands approach, start,
  stop, retract, clear_fault, home_stage, tare.

The control lease: SECoP has no access control, so the node holds one
lfa-zmq lease on behalf of its clients.  The first SECoP client that changes
something or runs a command takes it (if no lfa-zmq client holds it: then
SECoP writes are refused with ``Impossible``), the node renews it while that
client stays connected, and gives it back when it disconnects; other SECoP
clients may then write too (the lease is the node's).  Reads, ``activate``
and updates are open to every client.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import lfa_secop as S
import numpy as np
from lfa_protocol import LFAError, Request

from . import __version__
from .device import COMMANDS, PARAMETERS, STATES
from .engine import CHANNEL_SPECS, CHANNELS

SETTLED = 0.02  # of the target: the normal force has settled
SETTLED_ABS = 20e-6  # N, for small targets
AT_SPEED = 0.02  # of the target: the stage is at speed
INSTRUMENT_COMMANDS = ("approach", "start", "stop", "retract", "clear_fault", "home_stage", "tare")
READABLES = ("lateral_force", "depth", "piezo_extension")


def _units(channel: str) -> str:
    return CHANNEL_SPECS[CHANNELS.index(channel)].units


@dataclass
class Connection:
    active: bool = False  # updates wanted (``activate``)
    wrote: bool = False  # took the lease for the node


@dataclass
class Readings:
    """The last block, as the modules show it."""

    t: float = 0.0  # wall time of the block (s since the epoch)
    means: dict = field(default_factory=dict)
    spreads: dict = field(default_factory=dict)
    speed: float = 0.0


class Node:
    def __init__(self, device, equipment_id: str = "lfa-sim"):
        self.device = device
        self.equipment_id = equipment_id
        self.conns: dict = {}
        self.readings = Readings()
        self._ids = itertools.count(1)
        self._token: str | None = None
        self._renewed = -math.inf
        self._force_busy = False  # a change of normal_force:target not yet settled
        self._force_blocks = 0
        self._speed_busy = False
        self._description = self.describe()

    # -- connections -----------------------------------------------------------------
    def connect(self, conn) -> None:
        self.conns[conn] = Connection()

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
            raise S.SecopError(exc.error_class, exc.text) from None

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
        """Renew the node's lease (call every turn of the server's loop)."""
        if self._token is None:
            return
        if self.device.lease_token != self._token:
            self._token = None  # lapsed or taken over: the next write takes it again
            return
        if now - self._renewed > self.device.lease_time / 4:
            self._ask("lease", now, value="renew", token=self._token)
            self._renewed = now

    # -- what the modules show ---------------------------------------------------------
    def _status(self, module: str):
        dev = self.device
        if dev.fault:
            return [S.ERROR, dev.fault]
        if module == "normal_force" and (dev.state == "approaching" or self._force_busy):
            return [S.BUSY, "approaching" if dev.state == "approaching" else "settling"]
        if module == "drive_speed" and self._speed_busy:
            return [S.BUSY, "accelerating"]
        if module == "instrument" and dev.state in ("approaching", "retracting"):
            return [S.BUSY, dev.state]
        return [S.IDLE, dev.state]

    def _get(self, module: str, param: str):
        if param == "status":
            return self._status(module)
        r, dev = self.readings, self.device
        getters = {
            ("normal_force", "value"): lambda: r.means.get("normal_force", 0.0),
            ("normal_force", "target"): lambda: dev.read("normal_force_setpoint"),
            ("normal_force", "spread"): lambda: r.spreads.get("normal_force", 0.0),
            ("drive_speed", "value"): lambda: r.speed,
            ("drive_speed", "target"): lambda: dev.read("drive_speed"),
            ("instrument", "value"): lambda: STATES.index(dev.state),
        }
        for name in READABLES:
            getters[name, "value"] = lambda n=name: r.means.get(n, 0.0)
            getters[name, "spread"] = lambda n=name: r.spreads.get(n, 0.0)
        if (module, param) not in getters:
            raise S.SecopError("NoSuchParameter", f"{module} has no parameter {param!r}")
        return getters[module, param]()

    def _parameters(self, module: str) -> tuple:
        acc = self._description["modules"][module]["accessibles"]
        return tuple(k for k, v in acc.items() if v["datainfo"]["type"] != "command")

    # -- describe ----------------------------------------------------------------------
    def describe(self) -> dict:
        sp, ds = PARAMETERS["normal_force_setpoint"].quantity, PARAMETERS["drive_speed"].quantity
        status = {"description": "the module's state", "datainfo": S.STATUS_DATAINFO, "readonly": True}

        def acc(description, datainfo, readonly=True):
            return {"description": description, "datainfo": datainfo, "readonly": readonly}

        def module(description, classes, accessibles):
            return {"description": description, "interface_classes": classes, "features": [],
                    "implementation": "lfa_sim.secop", "accessibles": accessibles}  # fmt: skip

        stop = acc("stop: the approach (retract) or the stage", S.command())
        modules = {
            "normal_force": module(
                "the normal force the feedback loop holds; a new target approaches (retracted) or moves "
                "the setpoint (in contact)", ["Drivable"],
                {"value": acc("measured normal force, the mean of the last block", S.double("N")),
                 "status": status,
                 "target": acc(sp.help, S.double("N", sp.low, sp.high), readonly=False),
                 "spread": acc("standard deviation of the measured normal force over the last block",
                               S.double("N")),
                 "stop": stop},
            ),
            "drive_speed": module(
                "the stage's drive speed", ["Drivable"],
                {"value": acc("the stage's speed over the last block", S.double("m/s")),
                 "status": status,
                 "target": acc(ds.help, S.double("m/s", ds.low, ds.high), readonly=False),
                 "stop": stop},
            ),
        }  # fmt: skip
        for name in READABLES:
            u = _units(name)
            modules[name] = module(
                f"measured {name.replace('_', ' ')}, block statistics", ["Readable"],
                {"value": acc(f"the mean of the last block ({u})", S.double(u)), "status": status,
                 "spread": acc(f"standard deviation over the last block ({u})", S.double(u))},
            )  # fmt: skip
        cmds = {c: acc(COMMANDS[c].help, S.command()) for c in INSTRUMENT_COMMANDS}
        modules["instrument"] = module(
            "the lateral force apparatus: its state and its commands",
            ["Readable"],
            {"value": acc("the instrument's state", S.enum(STATES)), "status": status, **cmds},
        )
        return {
            "equipment_id": self.equipment_id,
            "description": "lfa-sim: a virtual lateral force apparatus (simulated)",
            "firmware": f"lfa-sim {__version__}",
            "modules": modules,
        }

    # -- requests ----------------------------------------------------------------------
    def handle(self, conn, raw: bytes, now: float, wall: float) -> list:
        """The lines to send (``(connection, bytes)``) in answer to one line from ``conn``."""
        try:
            msg = S.parse(raw)
        except S.SecopError as exc:
            return [(conn, S.error(exc.action, exc.specifier, exc, wall))]
        if msg.action == "*IDN?":
            return [(conn, (S.IDN + "\n").encode())]
        try:
            return self._handle(conn, msg, now, wall)
        except S.SecopError as exc:
            return [(conn, S.error(msg.action, msg.specifier, exc, wall))]
        except Exception as exc:  # noqa: BLE001 - the node never dies of a line, as lfa-zmq's server
            err = S.SecopError("InternalError", f"{type(exc).__name__}: {exc}")
            return [(conn, S.error(msg.action, msg.specifier, err, wall))]

    def _split(self, spec):
        if not spec:
            raise S.SecopError("ProtocolError", "a module:accessible is needed")
        module, _, name = spec.partition(":")
        desc = self._description["modules"]
        if module not in desc:
            raise S.SecopError("NoSuchModule", f"no module {module!r}: one of {', '.join(desc)}")
        return module, name or "value", desc[module]["accessibles"]

    def _handle(self, conn, msg, now, wall) -> list:
        a = msg.action
        if a == "describe":
            return [(conn, S.line("describing", ".", self._description))]
        if a == "ping":
            return [(conn, S.line("pong", msg.specifier or ".", S.value(None, wall)))]
        if a == "help":
            return [(conn, S.line("helping", ".", "read, change, do, activate, describe, ping, *IDN?"))]
        if a == "activate":
            self.conns[conn].active = True
            out = [(conn, S.line("update", f"{m}:{p}", S.value(self._get(m, p), wall)))
                   for m in self._modules(msg.specifier) for p in self._parameters(m)]  # fmt: skip
            return out + [(conn, S.line("active", msg.specifier))]
        if a == "deactivate":
            self.conns[conn].active = False
            return [(conn, S.line("inactive", msg.specifier))]
        return self._accessible(conn, msg, now, wall)

    def _accessible(self, conn, msg, now, wall) -> list:
        """read, change or do of one module's accessible."""
        a = msg.action
        module, name, accessibles = self._split(msg.specifier)
        if name not in accessibles:
            cls = "NoSuchCommand" if a == "do" else "NoSuchParameter"
            raise S.SecopError(cls, f"{module} has no {name!r}: one of {', '.join(accessibles)}")
        kind = accessibles[name]["datainfo"]["type"]
        spec = f"{module}:{name}"
        if a == "read":
            if kind == "command":
                raise S.SecopError("NoSuchParameter", f"{spec} is a command")
            return [(conn, S.line("reply", spec, S.value(self._get(module, name), wall)))]
        if a == "change":
            if kind == "command" or accessibles[name]["readonly"]:
                raise S.SecopError("ReadOnly", f"{spec} cannot be changed")
            return self._change(conn, module, msg.data, now, wall)
        if kind != "command":
            raise S.SecopError("NoSuchCommand", f"{spec} is a parameter")
        if msg.data is not None:
            raise S.SecopError("WrongType", f"{spec} takes no argument")
        self._do(conn, module, name, now)
        out = [(conn, S.line("done", spec, S.value(None, wall)))]
        return self._status_updates(wall) + out

    def _modules(self, spec):
        names = list(self._description["modules"])
        if spec:
            if spec not in names:
                raise S.SecopError("NoSuchModule", f"no module {spec!r}")
            return [spec]
        return names

    def _change(self, conn, module, value, now, wall) -> list:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise S.SecopError("WrongType", f"{module}:target takes a number, not {str(value)[:40]}")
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
            self._speed_busy = dev.state == "sliding"
        # BUSY goes out before the changed reply: a client that waits for IDLE sees the move begin
        first = [(c, S.line("update", f"{module}:status", S.value(self._status(module), wall)))
                 for c, s in self.conns.items() if s.active]  # fmt: skip
        spec = f"{module}:target"
        return first + [(conn, S.line("changed", spec, S.value(self._get(module, "target"), wall)))]

    def _do(self, conn, module, name, now):
        token = self._lease(conn, now)
        if module == "instrument":
            args = {"normal_force": self.device.read("normal_force_setpoint")} if name == "approach" else {}
            self._ask("do", now, name=name, args=args, token=token)
            if name == "approach":
                self._force_busy, self._force_blocks = True, 0
            if name == "start":
                self._speed_busy = True  # until the stage is at the drive speed
            return
        # stop of a Drivable
        state = self.device.state
        if module == "normal_force" and state == "approaching":
            self._ask("do", now, name="retract", token=token)
        elif module == "drive_speed" and state == "sliding":
            self._ask("do", now, name="stop", token=token)
        self._force_busy = self._force_busy and module != "normal_force"
        self._speed_busy = self._speed_busy and module != "drive_speed"

    def _status_updates(self, wall) -> list:
        drivables = ("normal_force", "drive_speed", "instrument")
        active = [c for c, s in self.conns.items() if s.active]
        return [
            (c, S.line("update", f"{m}:status", S.value(self._status(m), wall)))
            for c in active
            for m in drivables
        ]

    # -- blocks ------------------------------------------------------------------------
    def after_block(self, block: dict, wall: float) -> list:
        """Take in a published block; the updates for the active connections."""
        ch = block["channels"]
        r = self.readings
        r.t = wall
        for name in ("normal_force", *READABLES):
            x = np.asarray(ch[name], dtype=float)
            r.means[name], r.spreads[name] = float(np.mean(x)), float(np.std(x))
        pos = np.asarray(ch["stage_position"], dtype=float)
        r.speed = float((pos[-1] - pos[0]) / max(pos.size - 1, 1) * block["rate"]) if pos.size > 1 else 0.0
        self._settle()
        out = []
        active = [c for c, s in self.conns.items() if s.active]
        if not active:
            return out
        for m in self._description["modules"]:
            for p in self._parameters(m):
                text = S.line("update", f"{m}:{p}", S.value(self._get(m, p), wall))
                out += [(c, text) for c in active]
        return out

    def _settle(self):
        dev, r = self.device, self.readings
        if self._force_busy:
            self._force_blocks += 1
            target = dev.read("normal_force_setpoint")
            near = abs(r.means["normal_force"] - target) <= max(SETTLED * abs(target), SETTLED_ABS)
            in_contact = dev.state in ("in_contact", "sliding")
            if (
                dev.fault
                or (in_contact and near and self._force_blocks >= 2)
                or dev.state in ("idle", "retracting")
            ):
                self._force_busy = False
        if self._speed_busy:
            target = dev.read("drive_speed")
            if dev.state != "sliding" or abs(r.speed - target) <= AT_SPEED * abs(target) or dev.fault:
                self._speed_busy = False


__all__ = ["Node", "INSTRUMENT_COMMANDS", "READABLES"]
