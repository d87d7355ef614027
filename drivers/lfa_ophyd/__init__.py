"""ophyd-async devices for a lateral force apparatus over lfa-zmq/1.1 and later, for Bluesky plans.

* :class:`LFASignalBackend`: an instrument parameter as a signal, source
  ``lfa-zmq://HOST:PORT/NAME``; units, limits, precision from ``describe``;
  subscriptions from the 1.1 events.
* :class:`LFADevice`: ``normal_force`` and ``drive_speed`` (movable: set means
  approach or move the setpoint, and start sliding, and is done once settled
  by instrument time), the state and the fault, and block statistics
  (``lateral_force_mean``, ``..._std``, and so for the normal force, depth and
  piezo extension, over ``window`` s of instrument time) taken at ``trigger``,
  the means of the lateral and normal force and of the depth hinted (a
  BestEffortCallback tables and plots them); the commands ``retract``,
  ``stop_stage``, ``home_stage``, ``clear_fault`` and ``tare`` as triggerable children
  (``bps.trigger(lfa.retract, wait=True)``, or the stubs of
  :mod:`lfa_ophyd.plan_stubs`).
* :class:`LFATrace` (``LFADevice.trace``): a flyable detector.  ``kickoff``
  has the server record into its data folder, ``complete`` waits for
  ``duration`` s of instrument time, and ``collect_asset_docs`` points the
  run at the file (StreamResource/StreamDatum), so that 10 kHz data never pass
  through the RunEngine as events.

The control lease: a write (a move, a command, a recording) takes it when the device does
not hold it, in a staged plan or outside one (``RE(bps.mv(lfa.normal_force, 7.2e-3))``
works as it is), and the device keeps it while it is connected and the instrument is in its
hands: it gives it back once nothing holds it (``stage`` and ``unstage`` are counted, so a
standard plan inside a staged session leaves the session's control) and the tip is retracted
(state ``idle``), and at ``disconnect()``.  Its heartbeat is a thread (``lfa_driver.aio``): a
document callback that blocks the RunEngine's loop for seconds cannot let it lapse.

``stop()`` (which the RunEngine calls on every movable at the end of a plan and on a pause)
halts a move in progress, whose status then fails: an approach is retracted, a new drive speed
stops the stage; with no move in progress it does nothing, so that the instrument keeps the
state the plan left it in.

The devices are made without I/O and connect in ``connect()`` (``mock=True`` runs every plan,
the fly scan included, with no instrument).  They use only ``lfa_driver`` and ophyd-async's
public API (0.21 and 0.22).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
import uuid

import numpy as np
from bluesky.protocols import (
    Flyable,
    Location,
    Movable,
    Stageable,
    Stoppable,
    StreamAsset,
    Triggerable,
    WritesStreamAssets,
)
from event_model import DataKey, compose_stream_resource
from lfa_driver.aio import AsyncLFA
from lfa_protocol import LFAError, settled
from ophyd_async.core import (
    AsyncStatus,
    Device,
    SignalBackend,
    SignalMetadata,
    SignalR,
    SignalRW,
    StandardReadable,
    StandardReadableFormat,
    make_datakey,
    soft_signal_r_and_setter,
    soft_signal_rw,
)

#: the channels a trace records, with their units
TRACE_CHANNELS = {
    "lateral_force": "N",
    "normal_force": "N",
    "depth": "m",
    "piezo_extension": "m",
    "stage_position": "m",
}
#: the block statistics read at trigger, and those hinted (what a BestEffortCallback shows)
STATISTICS = (("lateral_force", "N"), ("normal_force", "N"), ("depth", "m"), ("piezo_extension", "m"))
HINTED = ("lateral_force_mean", "normal_force_mean", "depth_mean")


class _Link:
    """One instrument connection shared by a device's signals: the driver, its description, one
    task that hands 1.1 events to the signals subscribed to them, and the control lease."""

    def __init__(self, address: str, server_public_key: str | None = None, client_key: str | None = None):
        self.address = address
        self.endpoint = address if address.startswith("tcp://") else f"tcp://{address}"
        self.keys = (server_public_key, client_key)  # CurveZMQ's files, if any
        self.lfa: AsyncLFA | None = None
        self.description: dict = {}
        self.info: dict = {}
        self.callbacks: dict = {}
        self.holds = 0  # stage() calls not yet unstaged
        self._leased = False  # this link holds one acquire_control() of the driver
        self._events: asyncio.Task | None = None
        self._lock: asyncio.Lock | None = None
        self._control_lock: asyncio.Lock | None = None

    def source(self, name: str) -> str:
        return "lfa-zmq://" + self.endpoint.removeprefix("tcp://") + "/" + name

    async def connect(self, timeout: float):
        if self._lock is None:
            self._lock = asyncio.Lock()
            self._control_lock = asyncio.Lock()
        async with self._lock:
            if self.lfa is None:
                server_public_key, client_key = self.keys
                lfa = AsyncLFA(
                    self.endpoint, timeout=max(2.0, float(timeout)),
                    server_public_key=server_public_key, client_key=client_key,
                )  # fmt: skip
                await lfa.connect()
                self.info = await lfa.identify()
                self.description = await lfa.describe()
                self.lfa = lfa

    # -- the control lease ---------------------------------------------------------------
    async def need_control(self):
        """Before a write: take the lease if this device does not hold it (any more)."""
        if self.lfa is None:
            return
        async with self._control_lock:
            if self._leased and self.lfa.controlling:
                return
            if self._leased:  # it lapsed or was taken: give back our count, then take it anew
                self._leased = False
                await self.lfa.release_control()
            await self.lfa.acquire_control()
            self._leased = True

    async def let_go(self):
        """After a move or a command, and at unstage: give the lease back if nothing holds it
        and the instrument is out of this device's hands (the tip retracted, state idle)."""
        if self.lfa is None or self._control_lock is None:
            return
        async with self._control_lock:
            if not self._leased or self.holds > 0:
                return
            try:
                state = await self.lfa.read("state")
            except LFAError:
                return
            if state == "idle" or not self.lfa.controlling:
                self._leased = False
                await self.lfa.release_control()

    async def hold(self):
        self.holds += 1
        await self.need_control()

    async def unhold(self):
        self.holds = max(0, self.holds - 1)
        await self.let_go()

    # -- events ---------------------------------------------------------------------------
    def subscribe(self, name: str, callback):
        if callback is None:
            self.callbacks.pop(name, None)
            return
        self.callbacks[name] = callback
        if self._events is None:
            self._events = asyncio.get_running_loop().create_task(self._listen())

    async def _listen(self):
        import lfa_protocol as P
        import zmq
        import zmq.asyncio

        sub = zmq.asyncio.Context.instance().socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_EVENT)
        sub.connect(self.info["data_endpoint"])
        try:
            while True:
                _topic, frame = await sub.recv_multipart()
                ev = P.decode_event(frame)
                cb = self.callbacks.get(ev["name"])
                if cb is not None:
                    cb({"value": ev["value"], "timestamp": ev["wall"], "alarm_severity": 0})
        finally:
            sub.close(linger=0)

    async def close(self):
        if self._events:
            self._events.cancel()
            self._events = None
        if self.lfa is not None:
            lfa, self.lfa = self.lfa, None
            self._leased, self.holds = False, 0
            await lfa.close()  # gives the lease back, if held


class LFASignalBackend(SignalBackend):
    """A parameter of the instrument (``describe`` names them) as an ophyd-async signal."""

    def __init__(self, datatype, link: _Link, name: str):
        self.link = link
        self.name = name
        self._setpoint = None
        super().__init__(datatype)

    def source(self, name: str, read: bool) -> str:
        return self.link.source(self.name)

    async def connect(self, timeout: float):
        await self.link.connect(timeout)
        if self.name not in self.link.description:
            raise LFAError("NoSuchParameter", f"the instrument has no parameter {self.name!r}", "name")

    async def put(self, value):
        self._setpoint = value
        await self.link.need_control()
        await self.link.lfa.change(self.name, value)

    async def get_datakey(self, source: str) -> DataKey:
        d = self.link.description[self.name]
        metadata: SignalMetadata = {}
        if d.get("units") not in (None, ""):
            metadata["units"] = d["units"]
        if "precision" in d:
            metadata["precision"] = d["precision"]
        low, high = (d.get("limits") or [None, None])[:2]
        if low is not None or high is not None:
            metadata["limits"] = {"control": {"low": low, "high": high}}
        if d.get("choices"):
            metadata["choices"] = list(d["choices"])
        return make_datakey(self.datatype or float, await self.get_value(), source, metadata)

    async def get_reading(self):
        value = await self.link.lfa.read(self.name)
        _t, wall = self.link.lfa.stamps
        return {"value": self._convert(value), "timestamp": wall or time.time(), "alarm_severity": 0}

    def _convert(self, value):
        return (self.datatype or float)(value) if self.datatype in (None, float, int, str, bool) else value

    async def get_value(self):
        return self._convert(await self.link.lfa.read(self.name))

    async def get_setpoint(self):
        """The last value put (ophyd-async 0.21 asks for it; 0.22 for :meth:`get_location`)."""
        return self._setpoint if self._setpoint is not None else await self.get_value()

    async def get_location(self) -> Location:
        """The setpoint and the readback in one (ophyd-async 0.22)."""
        readback = await self.get_value()
        return Location(
            setpoint=self._setpoint if self._setpoint is not None else readback, readback=readback
        )

    def set_callback(self, callback) -> None:
        if callback is None:
            self.link.subscribe(self.name, None)
            return

        def on_event(reading):
            callback(dict(reading, value=self._convert(reading["value"])))

        self.link.subscribe(self.name, on_event)
        # the present value first, as ophyd-async expects of a subscription
        asyncio.get_running_loop().create_task(self._first(callback))

    async def _first(self, callback):
        callback(await self.get_reading())


def _param(datatype, link: _Link, name: str, writable: bool):
    backend = LFASignalBackend(datatype, link, name)
    return SignalRW(backend) if writable else SignalR(backend)


class _Movable(StandardReadable, Movable, Stoppable):
    """A movable whose ``set`` runs as a task that ``stop()`` can halt: :meth:`_move` does the
    move, :meth:`_halt` what stopping it in the middle means."""

    def __init__(self, link: _Link, parameter: str, name: str = ""):
        self._link = link
        self._status: AsyncStatus | None = None
        with self.add_children_as_readables(StandardReadableFormat.HINTED_SIGNAL):
            self.setpoint = _param(float, link, parameter, True)
        super().__init__(name=name)

    def set(self, value: float, timeout: float | None = None) -> AsyncStatus:
        self._status = AsyncStatus(self._guarded(float(value)))
        return self._status

    async def _guarded(self, value: float):
        try:
            await self._move(value)
        finally:
            await self._link.let_go()

    async def stop(self, success: bool = True) -> None:
        """Halt a move in progress (its status fails); nothing if none is."""
        status = self._status
        if status is None or status.done:
            return
        status.task.cancel()
        if self._link.lfa is not None:
            with contextlib.suppress(LFAError):
                await self._halt()

    async def _move(self, value: float):
        raise NotImplementedError

    async def _halt(self):
        raise NotImplementedError


class NormalForce(_Movable):
    """The normal force: ``set`` approaches (retracted) or moves the setpoint (in contact), and
    is done once the measured F_n has settled within 2% (or 20 uN) of it over 0.1 s; ``stop``
    during an approach retracts the tip."""

    def __init__(self, link: _Link, name: str = ""):
        super().__init__(link, "normal_force_setpoint", name=name)

    async def _move(self, value: float):
        lfa = self._link.lfa
        if lfa is None:  # mock mode
            await self.setpoint.set(value)
            return
        await self._link.need_control()
        state = await lfa.read("state")
        if state == "idle":
            await lfa.approach(normal_force=value)
        elif state in ("in_contact", "sliding", "manual"):
            await self.setpoint.set(value)
        else:
            fault = await lfa.read("fault")
            raise LFAError("IsBusy", f"the normal force cannot be set while {state}" + (
                f" ({fault}; clear_fault once retracted)" if fault else ""), "state")  # fmt: skip
        for _ in range(600):
            d = await lfa.acquire(0.1, allow_state_change=True)
            if settled(float(np.mean(d["normal_force"])), value):
                return
        raise LFAError(
            "Timeout", f"the normal force did not settle at {value:g} N in 60 s of instrument time"
        )

    async def _halt(self):
        if (await self._link.lfa.read("state")) == "approaching":
            await self._link.lfa.do("retract")


class DriveSpeed(_Movable):
    """The drive speed: ``set`` changes it and starts sliding if the tip is in contact, then
    waits ``settle`` s of instrument time (``settle_travel`` of stage travel at least), so that a
    reading after it sees steady sliding or a developed stick-slip; ``stop`` during that wait
    stops the stage."""

    def __init__(self, link: _Link, name: str = ""):
        with self.add_children_as_readables(StandardReadableFormat.CONFIG_SIGNAL):
            self.settle = soft_signal_rw(float, 5.0, units="s")
            self.settle_travel = soft_signal_rw(float, 60e-6, units="m")
        super().__init__(link, "drive_speed", name=name)

    async def _move(self, value: float):
        await self.setpoint.set(value)
        lfa = self._link.lfa
        if lfa is None:
            return
        if (await lfa.read("state")) == "in_contact":
            await lfa.start()
        wait = max(await self.settle.get_value(), await self.settle_travel.get_value() / value)
        now = float((await lfa.status())["time"])
        await lfa.wait_until(now + wait)

    async def _halt(self):
        if (await self._link.lfa.read("state")) == "sliding":
            await self._link.lfa.do("stop")


class Command(Device, Triggerable):
    """An instrument command as a triggerable: ``bps.trigger(lfa.retract, wait=True)`` in a plan,
    ``await lfa.retract.trigger()`` outside one.  It takes the control lease if the device does
    not hold it, and is done when the instrument has done it."""

    def __init__(self, link: _Link, command: str, name: str = ""):
        self._link = link
        self._command = command
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def trigger(self):
        lfa = self._link.lfa
        if lfa is None:  # mock mode
            return
        await self._link.need_control()
        try:
            if self._command == "stop" and (await lfa.read("state")) != "sliding":
                return  # stopped already
            if self._command == "retract":
                await lfa.retract()
            elif self._command == "tare":
                await lfa.tare()
            else:
                await lfa.do(self._command)
        finally:
            await self._link.let_go()


class LFATrace(StandardReadable, Flyable, WritesStreamAssets):
    """``duration`` s of every channel at the full rate, recorded by the server into its data
    folder; the run's documents reference the file.  In mock mode it records nothing and the
    run has no stream resources."""

    def __init__(self, link: _Link, name: str = ""):
        self._link = link
        with self.add_children_as_readables(StandardReadableFormat.CONFIG_SIGNAL):
            self.duration = soft_signal_rw(float, 1.0, units="s")
        self._t0 = 0.0
        self._done: dict | None = None
        self._emitted = 0
        self._resources: dict = {}
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def kickoff(self):
        self._done, self._emitted, self._resources = None, 0, {}
        lfa = self._link.lfa
        if lfa is None:
            return
        await self._link.need_control()
        self._file = f"{self.name or 'trace'}_{uuid.uuid4().hex[:12]}"
        await lfa.do("record", name=self._file)
        self._t0 = float((await lfa.status())["time"])

    @AsyncStatus.wrap
    async def complete(self):
        lfa = self._link.lfa
        if lfa is None:
            return
        try:
            await lfa.wait_until(self._t0 + await self.duration.get_value())
        finally:
            self._done = await lfa.do("stop_recording")
            await self._link.let_go()
        if self._done.get("error"):
            raise LFAError("HardwareError", f"the recording failed: {self._done['error']}", "name")

    async def describe_collect(self) -> dict[str, DataKey]:
        units = self._link.info.get("channels", TRACE_CHANNELS)
        return {
            f"{self.name}-{ch}": DataKey(
                source=self._link.source(ch), dtype="number", dtype_numpy="<f8", shape=[],
                units=units.get(ch, u), external="STREAM:",
            )
            for ch, u in TRACE_CHANNELS.items()
        }  # fmt: skip

    async def get_index(self) -> int:
        return int(self._done["samples"]) if self._done else 0

    async def collect_asset_docs(self, index: int | None = None):
        if not self._done:
            return
        stop = int(self._done["samples"]) if index is None else min(int(index), int(self._done["samples"]))
        if stop <= self._emitted:
            return
        uri = "file://localhost" + self._done["path"]
        for ch in TRACE_CHANNELS:
            key = f"{self.name}-{ch}"
            if key not in self._resources:
                bundle = compose_stream_resource(
                    mimetype="application/x-hdf5", uri=uri, data_key=key,
                    parameters={"dataset": f"/entry/instrument/{ch}/value", "chunk_shape": [10_000],
                                "t_start": self._done["t_start"]},
                )  # fmt: skip
                self._resources[key] = bundle
                doc: StreamAsset = ("stream_resource", bundle.stream_resource_doc)
                yield doc
            datum = self._resources[key].compose_stream_datum(indices={"start": self._emitted, "stop": stop})
            yield ("stream_datum", datum)
        self._emitted = stop


class LFADevice(StandardReadable, Triggerable, Stageable):
    """A lateral force apparatus at ``address`` (``HOST:PORT`` or ``tcp://HOST:PORT``);
    ``server_public_key`` and ``client_key`` (CurveZMQ's files, as for :class:`lfa_driver.LFA`)
    for an instrument on a non-loopback address."""

    def __init__(
        self, address: str = "127.0.0.1:5555", name: str = "", *,
        server_public_key: str | None = None, client_key: str | None = None,
    ):  # fmt: skip
        self._link = _Link(address, server_public_key, client_key)
        self.trace = LFATrace(self._link)
        self.retract = Command(self._link, "retract")
        self.stop_stage = Command(self._link, "stop")
        self.home_stage = Command(self._link, "home_stage")
        self.clear_fault = Command(self._link, "clear_fault")
        self.tare = Command(self._link, "tare")
        with self.add_children_as_readables():
            # read with the device: a scan over them reads the device (Bluesky drops a child
            # read beside its parent)
            self.normal_force = NormalForce(self._link)
            self.drive_speed = DriveSpeed(self._link)
            self.state = _param(str, self._link, "state", False)
            self.fault = _param(str, self._link, "fault", False)
        self._stats = {}
        with self.add_children_as_readables():
            for channel, units in STATISTICS:
                for stat in ("mean", "std"):
                    sig, setter = soft_signal_r_and_setter(float, math.nan, units=units)
                    setattr(self, f"{channel}_{stat}", sig)
                    self._stats[channel, stat] = setter
        with self.add_children_as_readables(StandardReadableFormat.CONFIG_SIGNAL):
            self.window = soft_signal_rw(float, 1.0, units="s")
        super().__init__(name=name)

    @property
    def hints(self):
        """The block means of the lateral and normal force and of the depth (the movables'
        setpoints are their own hints, as a scan's dimensions)."""
        return {"fields": [getattr(self, name).name for name in HINTED]}

    @AsyncStatus.wrap
    async def trigger(self):
        """Block statistics over ``window`` s of instrument time from now."""
        lfa = self._link.lfa
        if lfa is None:
            return
        d = await lfa.acquire(await self.window.get_value(), allow_state_change=True)
        for (channel, stat), setter in self._stats.items():
            x = np.asarray(d[channel], dtype=float)
            setter(float(np.mean(x) if stat == "mean" else np.std(x)))

    @AsyncStatus.wrap
    async def stage(self):
        """Hold the control lease (counted: a plan staged inside a staged plan shares it); the
        forces tared if the tip is out of contact."""
        lfa = self._link.lfa
        if lfa is None:
            return
        first = self._link.holds == 0
        await self._link.hold()
        if first and (await lfa.read("state")) == "idle":
            await lfa.tare()

    @AsyncStatus.wrap
    async def unstage(self):
        """One hold given back; the lease goes back once none is left and the tip is retracted."""
        await self._link.unhold()

    async def disconnect(self):
        """Give the lease back (a sliding stage stops) and close the connection."""
        await self._link.close()


__all__ = [
    "LFADevice", "LFASignalBackend", "LFATrace", "NormalForce", "DriveSpeed", "Command", "TRACE_CHANNELS",
]  # fmt: skip
