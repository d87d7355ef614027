"""ophyd-async devices for a lateral force apparatus over lfa-zmq/1.1, for Bluesky plans.

* :class:`LFASignalBackend`: an instrument parameter as a signal, source
  ``lfa-zmq://HOST:PORT/NAME``; units, limits, precision from ``describe``;
  subscriptions from the 1.1 events.
* :class:`LFADevice`: ``normal_force`` and ``drive_speed`` (movable: set means
  approach or move the setpoint, and start sliding, and is done once settled
  by instrument time), the state and the fault, and block statistics
  (``lateral_force_mean``, ``..._std``, and so for the normal force, depth and
  piezo extension, over ``window`` s of instrument time) taken at ``trigger``;
  ``stage``/``unstage`` take and give back the control lease.
* :class:`LFATrace` (``LFADevice.trace``): a flyable detector.  ``kickoff``
  has the server record into its data folder, ``complete`` waits for
  ``duration`` s of instrument time, and ``collect_asset_docs`` points the
  run at the file (StreamResource/StreamDatum), so that 10 kHz data never pass
  through the RunEngine as events.

The devices are made without I/O and connect in ``connect()`` (``mock=True``
runs plans with no instrument).  They use only ``lfa_driver`` and ophyd-async.
"""

from __future__ import annotations

import asyncio
import math
import time
import uuid

import numpy as np
from bluesky.protocols import Flyable, Movable, Stageable, StreamAsset, Triggerable, WritesStreamAssets
from event_model import DataKey, compose_stream_resource
from lfa_driver.aio import AsyncLFA
from lfa_protocol import LFAError
from ophyd_async.core import (
    AsyncStatus,
    SignalBackend,
    SignalR,
    SignalRW,
    StandardReadable,
    StandardReadableFormat,
    soft_signal_r_and_setter,
    soft_signal_rw,
)
from ophyd_async.core._signal_backend import make_datakey

#: the channels a trace records, with their units
TRACE_CHANNELS = {
    "lateral_force": "N",
    "normal_force": "N",
    "depth": "m",
    "piezo_extension": "m",
    "stage_position": "m",
}
SETTLED = 0.02  # of the target, or 20 uN: the normal force has settled


class _Link:
    """One instrument connection shared by a device's signals: the driver, its description, and
    one task that hands 1.1 events to the signals subscribed to them."""

    def __init__(self, address: str):
        self.address = address
        self.endpoint = address if address.startswith("tcp://") else f"tcp://{address}"
        self.lfa: AsyncLFA | None = None
        self.description: dict = {}
        self.info: dict = {}
        self.callbacks: dict = {}
        self._events: asyncio.Task | None = None
        self._lock: asyncio.Lock | None = None

    def source(self, name: str) -> str:
        return "lfa-zmq://" + self.endpoint.removeprefix("tcp://") + "/" + name

    async def connect(self, timeout: float):
        if self._lock is None:
            self._lock = asyncio.Lock()
        async with self._lock:
            if self.lfa is None:
                lfa = AsyncLFA(self.endpoint, timeout=max(2.0, float(timeout)))
                await lfa.connect()
                self.info = await lfa.identify()
                self.description = await lfa.describe()
                self.lfa = lfa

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
            await self.lfa.close()
            self.lfa = None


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
        await self.link.lfa.change(self.name, value)

    async def get_datakey(self, source: str) -> DataKey:
        d = self.link.description[self.name]
        metadata = {}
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
        return self._setpoint if self._setpoint is not None else await self.get_value()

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


class NormalForce(StandardReadable, Movable):
    """The normal force: ``set`` approaches (retracted) or moves the setpoint (in contact), and
    is done once the measured F_n has settled within 2% (or 20 uN) of it over 0.1 s."""

    def __init__(self, link: _Link, name: str = ""):
        self._link = link
        with self.add_children_as_readables():
            self.setpoint = _param(float, link, "normal_force_setpoint", True)
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def set(self, value: float):
        lfa = self._link.lfa
        if lfa is None:  # mock mode
            await self.setpoint.set(value)
            return
        if (await lfa.read("state")) == "idle":
            await lfa.approach(normal_force=float(value))
        else:
            await self.setpoint.set(float(value))
        for _ in range(600):
            d = await lfa.acquire(0.1, allow_state_change=True)
            if abs(float(np.mean(d["normal_force"])) - value) <= max(SETTLED * abs(value), 20e-6):
                return
        raise LFAError(
            "Timeout", f"the normal force did not settle at {value:g} N in 60 s of instrument time"
        )


class DriveSpeed(StandardReadable, Movable):
    """The drive speed: ``set`` changes it and starts sliding if the tip is in contact, then
    waits ``settle`` s of instrument time (``settle_travel`` of stage travel at least), so that a
    reading after it sees steady sliding or a developed stick-slip."""

    def __init__(self, link: _Link, name: str = ""):
        self._link = link
        with self.add_children_as_readables():
            self.setpoint = _param(float, link, "drive_speed", True)
        with self.add_children_as_readables(StandardReadableFormat.CONFIG_SIGNAL):
            self.settle = soft_signal_rw(float, 5.0, units="s")
            self.settle_travel = soft_signal_rw(float, 60e-6, units="m")
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def set(self, value: float):
        await self.setpoint.set(float(value))
        lfa = self._link.lfa
        if lfa is None:
            return
        if (await lfa.read("state")) == "in_contact":
            await lfa.start()
        wait = max(await self.settle.get_value(), await self.settle_travel.get_value() / float(value))
        now = float((await lfa.status())["time"])
        await lfa.wait_until(now + wait)


class LFATrace(StandardReadable, Flyable, WritesStreamAssets):
    """``duration`` s of every channel at the full rate, recorded by the server into its data
    folder; the run's documents reference the file."""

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
        lfa = self._link.lfa
        self._done, self._emitted, self._resources = None, 0, {}
        self._file = f"{self.name or 'trace'}_{uuid.uuid4().hex[:12]}"
        await lfa.do("record", name=self._file)
        self._t0 = float((await lfa.status())["time"])

    @AsyncStatus.wrap
    async def complete(self):
        lfa = self._link.lfa
        await lfa.wait_until(self._t0 + await self.duration.get_value())
        self._done = await lfa.do("stop_recording")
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
    """A lateral force apparatus at ``address`` (``HOST:PORT`` or ``tcp://HOST:PORT``)."""

    def __init__(self, address: str = "127.0.0.1:5555", name: str = ""):
        self._link = _Link(address)
        self.trace = LFATrace(self._link)
        with self.add_children_as_readables():
            # read with the device: a scan over them reads the device (Bluesky drops a child
            # read beside its parent)
            self.normal_force = NormalForce(self._link)
            self.drive_speed = DriveSpeed(self._link)
            self.state = _param(str, self._link, "state", False)
            self.fault = _param(str, self._link, "fault", False)
        self._stats = {}
        with self.add_children_as_readables():
            for channel, units in (("lateral_force", "N"), ("normal_force", "N"), ("depth", "m"),
                                   ("piezo_extension", "m")):  # fmt: skip
                for stat in ("mean", "std"):
                    sig, setter = soft_signal_r_and_setter(float, math.nan, units=units)
                    setattr(self, f"{channel}_{stat}", sig)
                    self._stats[channel, stat] = setter
        with self.add_children_as_readables(StandardReadableFormat.CONFIG_SIGNAL):
            self.window = soft_signal_rw(float, 1.0, units="s")
        self._control = None
        super().__init__(name=name)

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
        if self._link.lfa is not None and self._control is None:
            self._control = self._link.lfa.control()
            await self._control.__aenter__()
            if (await self._link.lfa.read("state")) == "idle":
                await self._link.lfa.tare()

    @AsyncStatus.wrap
    async def unstage(self):
        if self._control is not None:
            ctl, self._control = self._control, None
            await ctl.__aexit__(None, None, None)

    async def disconnect(self):
        await self._link.close()


__all__ = ["LFADevice", "LFASignalBackend", "LFATrace", "NormalForce", "DriveSpeed", "TRACE_CHANNELS"]
