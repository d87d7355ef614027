"""The device's tables, each declared once: its states, its parameters (with how each is
read and changed) and its commands (with the states each is allowed in and its arguments), and
the bounds it keeps (retries, waits, scenes)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from lfa_protocol import LFAError

from ..config import schema
from ..engine import CHANNEL_SPECS, CHANNELS, faults
from ..errors import short
from ..quantity import OutOfSchema, Quantity

F_N_LIMIT = schema.VALUES["operating.normal_force"].quantity.high  # N, the proven range
STATES = ("idle", "approaching", "in_contact", "sliding", "manual", "retracting", "fault")


@dataclass(frozen=True)
class Parameter:
    """A parameter of the device, declared once: its metadata (from the schema where it is a
    scene value, whose limits a change is checked against: the engine's setters check with the
    same quantities), how the device reads it and, if it is writable, how it changes it. ``read``,
    ``change``, ``describe``, the SECoP node's accessibles and (through ``describe``) the
    ophyd-async signals all come from this table."""

    quantity: Quantity
    get: Callable[[Any], object]  # the device -> the value, in the quantity's unit
    set: Callable[[Any, float], None] | None = None  # None: read-only
    source: str = ""  # the scene value or channel it is

    @property
    def readonly(self) -> bool:
        return self.set is None


def _scene(path: str, get, set=None, help: str | None = None) -> Parameter:
    q = schema.VALUES[path].quantity
    return Parameter(replace(q, help=help or q.help), get, set, path)


def _measured(channel: str) -> Parameter:
    spec = CHANNEL_SPECS[CHANNELS.index(channel)]
    q = Quantity(spec.units, f"{spec.help}; the last sample")
    return Parameter(q, lambda d: d.last_sample(channel), None, f"channel {channel}")


PARAMETERS = {
    "normal_force_setpoint": _scene(
        "operating.normal_force", lambda d: d.engine.setpoint, lambda d, v: d.engine.set_setpoint(v),
        help="normal force the feedback loop holds",
    ),
    "drive_speed": _scene(
        "operating.drive_speed", lambda d: d.engine.drive_speed, lambda d, v: d.engine.set_drive_speed(v)
    ),
    "loop_gain": _scene(
        "loop.gain", lambda d: d.engine.loop_gain,
        lambda d, v: d.engine.set_gains(v, d.engine.loop_integral_time),
        help="P-gain of the normal-force loop: piezo extension per N of error",
    ),
    "loop_integral_time": _scene(
        "loop.integral_time", lambda d: d.engine.loop_integral_time,
        lambda d, v: d.engine.set_gains(d.engine.loop_gain, v),
        help="integral time T_i of the normal-force loop",
    ),
    "sample_rate": _scene("daq.sample_rate", lambda d: d.rate),
    "block_samples": Parameter(
        Quantity("1", "samples per published data block", kind="int"), lambda d: d.block_samples
    ),
    "state": Parameter(
        Quantity("", "instrument state", kind="enum", choices=STATES), lambda d: d.state
    ),
    "fault": Parameter(Quantity("", "the latched fault, empty if none", kind="str"), lambda d: d.fault),
    "time": Parameter(Quantity("s", "instrument time of the last sample"), lambda d: d.engine.time),
    "normal_force": _measured("normal_force"),
    "lateral_force": _measured("lateral_force"),
    "depth": _measured("depth"),
    "piezo_extension": _measured("piezo_extension"),
    "stage_position": _measured("stage_position"),
    "piezo_range": _scene("piezo.range", lambda d: d.engine.piezo_range),
}  # fmt: skip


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
    "inject": Command(
        STATES, "a fault on demand (1.2): of the heads, the actuators, the contact or the computer; "
        "describe's faults lists the kinds, each size's unit and limits",
        {
            "kind": Quantity("", "the fault's kind", kind="enum", choices=tuple(faults.KINDS)),
            "size": Quantity("", "its size, in its kind's unit (default: the kind's)"),
            "duration": Quantity("s", "how long it lasts (default: until clear_injected)", 1e-3, 1e6),
            "at_position": Quantity("m", "begin when the stage gets there (default: at once)", 0.0, 1.0),
            **{name: q for name, q in faults.PARAMS.items() if name not in ("size",)},
        },
    ),
    "clear_injected": Command(STATES, "end every injected fault (1.2): the instrument as it was"),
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


def next_step(command: str, state: str) -> str:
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


def checked(name: str, q: Quantity, value, field: str):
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


__all__ = ["STATES", "PARAMETERS", "Parameter", "COMMANDS", "Command", "PUBLISHED", "checked", "next_step"]
