"""``AsyncLFA``: the driver's methods as coroutines, over the same codec, for asyncio programs
(a Bluesky RunEngine's loop, a GUI): nothing blocks the event loop.

One DEALER socket; a reader task hands each reply to the coroutine that waits for its id, so
any number of coroutines may ask at once.  ``control()`` is an async context manager, shared by
concurrent and nested users (one lease, released by the last); ``acquire_control()`` and
``release_control()`` are its two halves, counted.  The lease's heartbeat is a thread with a
socket of its own, as the threaded driver's: a callback that blocks the event loop for seconds
cannot let the lease lapse.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import os
import threading

import lfa_protocol as P
import numpy as np
import zmq
import zmq.asyncio
from lfa_protocol import LFAError

from . import (
    ENDPOINT,
    WAIT_CHECK,
    InstrumentFault,
    LeaseLost,
    NoServer,
    SessionChanged,
    StateChanged,
    curve_keys,
    secure,
)


class AsyncLFA:
    """An instrument at ``endpoint``; the arguments are those of :class:`lfa_driver.LFA`."""

    def __init__(self, endpoint: str = "tcp://127.0.0.1:5555", timeout: float = 2.0, retries: int = 3,
                 protocol: str = P.VERSION, server_public_key: str | None = None,
                 client_key: str | None = None):  # fmt: skip
        if not isinstance(endpoint, str) or not ENDPOINT.fullmatch(endpoint):
            raise LFAError("WrongType", f"endpoint {endpoint!r}: expected tcp://HOST:PORT", "endpoint")
        if protocol not in P.VERSIONS:
            raise LFAError("WrongType", f"protocol {protocol!r}: one of {', '.join(P.VERSIONS)}", "protocol")
        self.endpoint, self.timeout, self.retries, self.protocol = (
            endpoint,
            float(timeout),
            int(retries),
            protocol,
        )
        self._curve = curve_keys(server_public_key, client_key)
        self._ctx = zmq.asyncio.Context.instance()
        self._sock: zmq.asyncio.Socket | None = None
        self._reader: asyncio.Task | None = None
        self._pending: dict = {}
        self._ids = itertools.count(int.from_bytes(os.urandom(4), "little"))
        self._token: str | None = None
        self._lease_lock = asyncio.Lock()  # made again by each connect, in its event loop
        self._lease_depth = 0
        self._lease_lost: str | None = None
        self._heartbeat: tuple | None = None  # (thread, stop event, its driver)
        self.stamps: tuple = (None, None)

    # -- connection ----------------------------------------------------------------------
    async def connect(self):
        if self._sock is not None:
            return self
        s = secure(self._ctx.socket(zmq.DEALER), self._curve)
        s.setsockopt(zmq.LINGER, 100)
        s.setsockopt(zmq.IMMEDIATE, 1)
        s.setsockopt(zmq.MAXMSGSIZE, P.MAX_BLOCK + 4096)
        if self.endpoint.startswith("tcp://["):
            s.setsockopt(zmq.IPV6, 1)
        s.connect(self.endpoint)
        self._sock = s
        self._lease_lock = asyncio.Lock()
        self._reader = asyncio.get_running_loop().create_task(self._read_replies())
        return self

    async def close(self):
        await self._stop_heartbeat()
        if self._token:
            with contextlib.suppress(LFAError):
                await self.request("lease", value="release")
            self._token = None
        if self._reader:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
        if self._sock is not None:
            self._sock.close(linger=100)
            self._sock = None

    async def __aenter__(self):
        return await self.connect()

    async def __aexit__(self, *exc):
        await self.close()
        return False

    async def _read_replies(self):
        sock = self._sock
        assert sock is not None  # started by connect, cancelled by close before the socket goes
        while True:
            frame = await sock.recv()
            try:
                msg = P.decode_reply(frame)
            except LFAError:
                continue
            fut = self._pending.get(msg["id"])
            if fut is not None and not fut.done():
                fut.set_result(msg)

    # -- requests ------------------------------------------------------------------------
    async def request(self, op: str, name=None, value=None, args=None, token=None, timeout=None, rid=None):
        """One request, answered or raised within ``timeout`` (default the driver's), resent
        with the same id meanwhile; concurrent requests are matched to their replies by id."""
        await self.connect()
        if self._lease_lost and token is None and self._token is not None:
            why, self._lease_lost, self._token = self._lease_lost, None, None
            raise LeaseLost(why)
        rid = next(self._ids) if rid is None else rid
        client = token if token is not None else self._token
        frame = P.encode_request(
            P.Request(id=rid, op=op, name=name, value=value, args=args or {}, client=client, v=self.protocol)
        )
        limit = self.timeout if timeout is None else float(timeout)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + limit
        interval = limit / (self.retries + 1)
        while loop.time() < deadline:
            fut = loop.create_future()
            self._pending[rid] = fut
            sock = self._sock
            if sock is None:
                raise LFAError("HardwareError", "the driver was closed while the request waited", "op")
            try:
                try:
                    # not sent while no connection is up (ZeroMQ's IMMEDIATE): within the deadline
                    await asyncio.wait_for(sock.send(frame), max(1e-3, deadline - loop.time()))
                except TimeoutError:
                    break
                msg = await asyncio.wait_for(fut, min(interval, max(0.0, deadline - loop.time())))
            except TimeoutError:
                continue
            finally:
                self._pending.pop(rid, None)
            if not msg["ok"]:
                err = P.error_from_reply(msg)
                if err.error_class == "IsBusy" and err.field == "rate":
                    await asyncio.sleep(0.02)
                    continue
                ours = self._lease_depth > 0 or (client and client == self._token)
                if err.error_class == "NotControlling" and token is None and ours:
                    self._token = None
                    raise LeaseLost(f"the control lease was lost: {err.text}")
                raise err
            if "t" in msg:
                self.stamps = (msg["t"], msg.get("wall"))
            return msg.get("value")
        hint = " (or its CurveZMQ keys do not match ours)" if self._curve else ""
        raise NoServer(
            f"no server answering at {self.endpoint} within {limit:g} s to {op}{hint}: is `lfa-sim serve` "
            "running there? (a server that refused the connection says why in its log)"
        )

    async def identify(self):
        return await self.request("identify")

    async def describe(self):
        return await self.request("describe")

    async def status(self):
        return await self.request("status")

    async def read(self, name: str):
        return await self.request("read", name=name)

    async def change(self, name: str, value):
        return await self.request("change", name=name, value=value)

    async def do(self, command: str, **args):
        return await self.request("do", name=command, args=args)

    # -- control -------------------------------------------------------------------------
    @property
    def controlling(self) -> bool:
        """This client holds the control lease (as far as it knows: a lapse shows on the next call)."""
        return self._token is not None and self._lease_lost is None

    async def acquire_control(self) -> None:
        """Take the control lease (counted: every call needs its :meth:`release_control`); the
        first call takes it and starts its heartbeat, a thread of its own (so that nothing that
        blocks this event loop can let the lease lapse)."""
        await self.connect()
        async with self._lease_lock:
            if self._lease_depth == 0 or self._token is None:
                if self._heartbeat is not None:
                    await self._stop_heartbeat()
                self._lease_lost = None
                lease = await self.request("lease", value="acquire")
                token = str(lease["token"])
                self._token = token
                self._start_heartbeat(token, float(lease["lease_time"]) / 4.0)
            self._lease_depth += 1

    async def release_control(self) -> None:
        """Give back one hold of the lease; the last gives the lease back to the instrument."""
        async with self._lease_lock:
            self._lease_depth = max(0, self._lease_depth - 1)
            if self._lease_depth == 0:
                await self._stop_heartbeat()
                if not self._lease_lost and self._token:
                    with contextlib.suppress(LFAError):
                        await self.request("lease", value="release")
                self._token, self._lease_lost = None, None

    @contextlib.asynccontextmanager
    async def control(self):
        """The control lease for the block, shared by concurrent and nested users."""
        await self.acquire_control()
        try:
            yield self
        finally:
            await self.release_control()

    def _start_heartbeat(self, token: str, period: float) -> None:
        from . import LFA, heartbeat

        beats = LFA(self.endpoint, timeout=self.timeout, retries=self.retries, protocol=self.protocol)
        stop = threading.Event()

        def renew(sock, timeout):
            beats.request("lease", value="renew", sock=sock, token=token, timeout=timeout)

        def lost(why):
            self._lease_lost = why

        self._heartbeat = (heartbeat(beats._connect, renew, period, stop, lost), stop, beats)

    async def _stop_heartbeat(self) -> None:
        if self._heartbeat is None:
            return
        thread, stop, beats = self._heartbeat
        self._heartbeat = None
        stop.set()
        await asyncio.to_thread(thread.join, self.timeout + 1.0)  # a renewal in flight ends first
        beats.close()

    # -- the instrument ------------------------------------------------------------------
    async def wait_for(self, state: str, timeout: float = 60.0, poll: float = 0.02):
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while loop.time() < deadline:
            st = await self.status()
            if st["state"] == state:
                return st
            if st["state"] == "fault" and state != "fault":
                raise InstrumentFault(st["fault"])
            await asyncio.sleep(poll)
        raise LFAError("Timeout", f"the instrument did not reach {state!r} within {timeout:g} s")

    async def approach(self, normal_force: float, timeout: float = 120.0):
        await self.do("approach", normal_force=normal_force)
        return await self.wait_for("in_contact", timeout)

    async def set_drive_speed(self, speed: float):
        return await self.change("drive_speed", speed)

    async def start(self):
        return await self.do("start")

    async def stop(self):
        return await self.do("stop")

    async def retract(self, timeout: float = 120.0):
        await self.do("retract")
        return await self.wait_for("idle", timeout)

    async def inject(
        self, kind: str, size: float | None = None, duration: float | None = None, **params
    ) -> dict:
        """As :meth:`lfa_driver.LFA.inject`."""
        args = {k: v for k, v in (("size", size), ("duration", duration)) if v is not None}
        return (await self.do("inject", kind=kind, **args, **params))["injected"]

    async def clear_injected(self) -> int:
        """As :meth:`lfa_driver.LFA.clear_injected`."""
        return (await self.do("clear_injected"))["cleared"]

    async def tare(self, timeout: float = 5.0):
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            try:
                return await self.do("tare")
            except LFAError as exc:
                if exc.error_class != "IsBusy" or "out of contact" not in exc.text or loop.time() > deadline:
                    raise
                await asyncio.sleep(0.05)

    async def wait_until(self, t: float, timeout: float | None = None) -> float:
        """Until instrument time reaches ``t`` (s) (1.1), following the instrument's clock as
        :meth:`lfa_driver.LFA.wait_until` does: asked again every ``WAIT_CHECK`` s, with a check
        that the instrument is there and in the same session; ``timeout`` in wall s (default none)."""
        t = float(t)
        session = (await self.identify())["session"]
        rid = next(self._ids)
        loop = asyncio.get_running_loop()
        wall_end = None if timeout is None else loop.time() + float(timeout)
        while True:
            chunk = WAIT_CHECK if wall_end is None else min(WAIT_CHECK, max(0.05, wall_end - loop.time()))
            try:
                reply = await self.request(
                    "wait_until", value=t, args={"session": session}, timeout=chunk, rid=rid
                )
                return float(reply["t"])
            except NoServer:
                pass
            except LFAError as exc:
                if exc.error_class == "SessionChanged":
                    raise SessionChanged(exc.text) from None
                raise
            if (await self.identify())["session"] != session:
                raise SessionChanged(f"the instrument began a new session while waiting for t = {t:g} s")
            if wall_end is not None and loop.time() >= wall_end:
                now = float((await self.status())["time"])
                raise LFAError(
                    "Timeout", f"instrument time reached {now:g} s, not {t:g} s, within {timeout:g} s"
                )

    async def acquire(
        self, seconds: float, start: float | None = None, allow_state_change: bool = False
    ) -> dict:
        """As :meth:`lfa_driver.LFA.acquire`, without blocking the event loop."""
        info = await self.identify()
        rate = float(info["sample_rate"])
        need = int(round(seconds * rate))
        if need < 1:
            raise LFAError("RangeError", f"seconds = {seconds!r}: at least one sample", "seconds")
        sub = secure(self._ctx.socket(zmq.SUB), self._curve)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.RCVHWM, 100_000)
        sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
        sub.connect(info["data_endpoint"])
        parts: list = []
        state0 = None
        offset = 0
        try:
            while True:
                try:
                    _topic, frame = await asyncio.wait_for(sub.recv_multipart(), self.timeout)
                except TimeoutError:
                    raise LFAError("Timeout", f"no data block within {self.timeout:g} s") from None
                blk = P.decode_block(frame)
                if blk["session"] != info["session"]:
                    raise SessionChanged("the instrument began a new session")
                got = await self._next_blocks(parts, blk, start, rate)
                if got is None:
                    continue
                for b in got:
                    state = b.get("state")
                    state0 = state if state0 is None else state0
                    if state == "fault":
                        raise InstrumentFault("a fault latched during the acquisition")
                    if state is not None and state != state0 and not allow_state_change:
                        raise StateChanged(
                            f"the instrument went from {state0} to {state} during the acquisition"
                        )
                parts.extend(got)
                if start is not None:
                    offset = max(0, int(math.ceil((start - parts[0]["t0"]) * rate - 1e-6)))
                if sum(b["channels"]["normal_force"].size for b in parts) - offset >= need:
                    break
        finally:
            sub.close(linger=0)
        out = {
            k: np.concatenate([b["channels"][k] for b in parts])[offset : offset + need]
            for k in parts[0]["channels"]
        }
        out["time"] = parts[0]["t0"] + (offset + np.arange(need)) / rate
        return out

    async def _next_blocks(self, parts, blk, start, rate):
        if not parts:
            first = blk["seq"]
            if start is not None:
                n = blk["channels"]["normal_force"].size
                ahead = int(math.floor((start - blk["t0"]) * rate / n + 1e-9))
                if ahead > 0:
                    return None
                first = max(0, blk["seq"] + ahead)
            return await self._fetch(first, blk["seq"] - 1, blk) + [blk]
        expected = parts[-1]["seq"] + 1
        if blk["seq"] < expected:
            return None
        return await self._fetch(expected, blk["seq"] - 1, blk) + [blk]

    async def _fetch(self, a, b, like=None):
        size = sum(v.nbytes for v in like["channels"].values()) if like else 0
        per = max(1, min(100, P.MAX_FETCH // max(size, 1) - 1)) if size else 100
        out = []
        for lo in range(a, b + 1, per):
            out += await self.request("fetch", args={"from_seq": lo, "to_seq": min(lo + per - 1, b)})
        return out


__all__ = ["AsyncLFA"]
