"""lfa_driver: the client an acquisition script uses to drive a lateral force apparatus.

It speaks lfa-zmq (``lfa_protocol``) and depends on pyzmq, msgpack and numpy
only; it cannot tell a simulated instrument from a real one except by asking
(``identify()["simulated"]``)::

    from lfa_driver import LFA
    with LFA("tcp://127.0.0.1:5555") as lfa:
        with lfa.control():                    # the control lease, renewed in the background
            lfa.approach(normal_force=7.2e-3)
            lfa.set_drive_speed(28e-6)
            lfa.start()
            data = lfa.acquire(seconds=2.0)    # channel name -> numpy array, with "time"
            lfa.stop()
            lfa.retract()

Commands go over a DEALER socket.  Every call has a deadline, ``timeout``
seconds, within which the request is sent again (with the same id, so the
instrument never runs a command twice) if no answer comes; after it, the call
raises.  It never hangs and never hides: an error reply is raised as
:class:`LFAError` with the protocol's error class, and the driver's own
findings as its subclasses: :class:`NoServer` (nothing answers at the
endpoint), :class:`LeaseLost` (the control lease lapsed or was taken),
:class:`SessionChanged` (the instrument began a new session: a new scene, a
reset, a restart), :class:`InstrumentFault` (an interlock tripped) and
:class:`StateChanged` (the instrument left the state an acquisition needs).
"""

from __future__ import annotations

import itertools
import math
import os
import re
import threading
import time
from contextlib import AbstractContextManager, contextmanager, nullcontext

import lfa_protocol as P
import numpy as np
import zmq
from lfa_protocol import LFAError

__all__ = [
    "LFA", "LFAError", "NoServer", "LeaseLost", "SessionChanged", "InstrumentFault", "StateChanged",
    "curve_keys", "secure",
]  # fmt: skip

MAX_AHEAD = 3600.0  # s of instrument time an acquisition's start may lie ahead
WAIT_CHECK = 5.0  # s of a wait_until between two checks that the instrument is there and the same
ENDPOINT = re.compile(r"(tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}|ipc://.+|inproc://.+)")


class NoServer(LFAError):
    """No instrument answers at the endpoint within the deadline."""

    def __init__(self, text: str):
        super().__init__("Timeout", text)


class LeaseLost(LFAError):
    """This client held the control lease and no longer does."""

    def __init__(self, text: str):
        super().__init__("NotControlling", text)


class SessionChanged(LFAError):
    """The instrument began a new session (a new scene, a reset, a restart): data of the old
    one cannot continue into it."""

    def __init__(self, text: str):
        super().__init__("SessionChanged", text)


class InstrumentFault(LFAError):
    """An interlock tripped: the fault is latched until a controller clears it."""

    def __init__(self, text: str):
        super().__init__("Fault", text)


class StateChanged(LFAError):
    """The instrument left the state an acquisition began in."""

    def __init__(self, text: str):
        super().__init__("IsBusy", text)


def curve_keys(server_public_key: str | None, client_key: str | None) -> tuple | None:
    """CurveZMQ's keys from the server's public ``NAME.key`` file and this client's
    ``NAME.key_secret``: ``(server public, public, secret)``, or None without either."""
    if not (server_public_key or client_key):
        return None
    from zmq.auth import load_certificate

    if not (server_public_key and client_key):
        raise LFAError("WrongType", "CurveZMQ needs both server_public_key and client_key", "client_key")
    try:
        server_public, _ = load_certificate(server_public_key)
        public, secret = load_certificate(client_key)
    except (OSError, ValueError) as exc:
        raise LFAError("WrongType", f"a CurveZMQ key file cannot be read: {exc}", "client_key") from None
    if not secret:
        raise LFAError("WrongType", f"{client_key}: not a secret key file (NAME.key_secret)", "client_key")
    return server_public, public, secret


def secure(sock, curve: tuple | None):
    """``sock`` with CurveZMQ's client keys set (``curve`` from :func:`curve_keys`), if any."""
    if curve:
        sock.curve_serverkey, sock.curve_publickey, sock.curve_secretkey = curve
    return sock


class LFA:
    """A connection to one instrument at ``endpoint`` (its command socket)."""

    def __init__(
        self,
        endpoint: str = "tcp://127.0.0.1:5555",
        timeout: float = 2.0,
        retries: int = 3,
        server_public_key: str | None = None,
        client_key: str | None = None,
        protocol: str = P.VERSION,
    ):
        """``timeout``: the deadline of every call (s); ``retries``: how often a request is sent
        again within it.  ``server_public_key`` (the server's public ``NAME.key`` file) and
        ``client_key`` (this client's ``NAME.key_secret``) switch on CurveZMQ, which a server on
        a non-loopback address requires (``lfa-sim keys`` makes the files).  ``protocol``: the
        version spoken, ``lfa-zmq/1.2`` (default), ``lfa-zmq/1.1`` (no faults on demand) or
        ``lfa-zmq/1.0`` (an older instrument; then no time stamps, events or wait_until)."""
        if protocol not in P.VERSIONS:
            raise LFAError("WrongType", f"protocol {protocol!r}: one of {', '.join(P.VERSIONS)}", "protocol")
        self.protocol = protocol
        self.stamps: tuple = (None, None)  # (instrument time, wall time) of the last 1.1 reply
        if not isinstance(endpoint, str) or not ENDPOINT.fullmatch(endpoint):
            raise LFAError(
                "WrongType",
                f"endpoint {endpoint!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:5555",
                "endpoint",
            )
        if not (isinstance(timeout, (int, float)) and 0 < timeout < 1e6):
            raise LFAError("RangeError", f"timeout {timeout!r}: expected a number of seconds > 0", "timeout")
        self.endpoint = endpoint
        self.timeout = float(timeout)
        self.retries = max(0, int(retries))
        self._curve = curve_keys(server_public_key, client_key)
        self._ctx: zmq.Context = zmq.Context.instance()
        self._closed = False
        self._sock = self._connect()
        self._ids = itertools.count(int.from_bytes(os.urandom(4), "little"))
        self._token: str | None = None
        self._lock = threading.RLock()  # one request at a time on the command socket
        self._lease_lock = threading.RLock()  # control() across threads and nested calls
        self._lease_depth = 0
        self._lease_lost: str | None = None  # why the heartbeat lost the lease, raised on the next call
        self._heartbeat: threading.Thread | None = None
        self._stop_heartbeat = threading.Event()

    def _secure(self, s):
        return secure(s, self._curve)

    def _connect(self):
        s = self._secure(self._ctx.socket(zmq.DEALER))
        s.setsockopt(zmq.LINGER, 100)
        s.setsockopt(zmq.MAXMSGSIZE, P.MAX_BLOCK + 4096)
        s.setsockopt(zmq.IMMEDIATE, 1)  # queue only to a connection that completed its handshake
        if self.endpoint.startswith("tcp://["):
            s.setsockopt(zmq.IPV6, 1)
        s.connect(self.endpoint)
        return s

    # -- plumbing ------------------------------------------------------------------------------
    def _no_server(self, op: str, limit: float) -> NoServer:
        hint = " (or its CurveZMQ keys do not match ours)" if self._curve else ""
        return NoServer(
            f"no server answering at {self.endpoint} within {limit:g} s to {op}{hint}: is `lfa-sim serve` "
            "running there? (a server that refused the connection says why in its log)"
        )

    def request(
        self, op: str, name=None, value=None, args=None, sock=None, token=None, timeout=None, rid=None
    ):
        """One request, answered or raised within ``timeout`` (default the driver's) from when it
        can be sent (another thread's request on this connection goes first); resent with the
        same id meanwhile.  A socket that cannot connect (a refused handshake is not retried by
        ZeroMQ) is made anew within the deadline."""
        if self._closed:
            raise LFAError("ProtocolError", f"this connection to {self.endpoint} is closed", "endpoint")
        if self._lease_lost and sock is None and self._token is not None:
            why, self._lease_lost = self._lease_lost, None
            self._token = None
            raise LeaseLost(why)
        rid = next(self._ids) if rid is None else rid
        client = token if token is not None else self._token
        frame = P.encode_request(
            P.Request(id=rid, op=op, name=name, value=value, args=args or {}, client=client, v=self.protocol)
        )
        own = sock is None
        limit = self.timeout if timeout is None else float(timeout)
        interval = limit / (self.retries + 1)
        held: AbstractContextManager = nullcontext()
        if own:
            held = self._lock
        with held:
            deadline = time.monotonic() + limit  # from now: the connection is ours
            unsent = time.monotonic()  # since when it could not be sent
            while True:
                s = self._sock if own else sock
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if not s.poll(int(min(left, interval) * 1000) + 1, zmq.POLLOUT):
                    if own and time.monotonic() - unsent >= interval:
                        self._renew_socket()  # not connected: refused, or the server went
                        unsent = time.monotonic()
                    continue
                try:
                    s.send(frame, zmq.NOBLOCK)
                except zmq.Again:
                    continue
                unsent = time.monotonic()
                msg = self._reply_to(
                    s, rid, min(deadline, time.monotonic() + interval), own, client, deadline
                )
                if msg is not None:
                    if own and "t" in msg:
                        self.stamps = (msg["t"], msg.get("wall"))
                    return msg.get("value")
        raise self._no_server(op, limit)

    def _reply_to(self, s, rid, until: float, own: bool, client, deadline: float):
        """The reply to request ``rid`` on socket ``s`` if it comes before ``until`` (monotonic s),
        else None (to send it again); an error reply raised, unless it says to ask again."""
        while True:
            left = until - time.monotonic()
            if left <= 0 or not s.poll(int(left * 1000) + 1):
                return None
            msg = P.decode_reply(s.recv())
            if msg["id"] != rid:
                continue  # a late answer to an earlier request
            if not msg["ok"] and self._retry_or_raise(P.error_from_reply(msg), own, client, deadline):
                return None
            return msg

    def _renew_socket(self):
        self._sock.close(linger=0)
        self._sock = self._connect()

    def _retry_or_raise(self, err: LFAError, own: bool, client, deadline: float) -> bool:
        """An error reply: True to ask again (over its share of the server: shortly, within the
        deadline); otherwise raised, our own refused token as :class:`LeaseLost`."""
        if err.error_class == "IsBusy" and err.field == "rate":
            time.sleep(min(0.02, max(0.0, deadline - time.monotonic())))
            return True
        inside = self._lease_depth > 0  # in a control() block: the caller believes it controls
        if (
            err.error_class == "NotControlling"
            and own
            and (inside or (client is not None and client == self._token))
        ):
            # our own token refused (the lease lapsed before the heartbeat said so), or a write
            # after the loss was raised once, still inside control(): the lease is lost
            self._token = None
            self._lease_lost = None
            raise LeaseLost(f"the control lease was lost: {err.text}")
        raise err

    def close(self):
        if self._closed:
            return
        self._stop_heartbeat.set()
        if self._heartbeat:
            self._heartbeat.join(timeout=self.timeout + 1.0)
        if self._token:
            try:
                self.request("lease", value="release")
            except LFAError:
                pass
            self._token = None
        self._closed = True
        self._sock.close(linger=100)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the instrument ------------------------------------------------------------------------
    def identify(self) -> dict:
        return self.request("identify")

    def describe(self) -> dict:
        return self.request("describe")

    def status(self) -> dict:
        return self.request("status")

    def read(self, name: str):
        return self.request("read", name=name)

    def change(self, name: str, value):
        return self.request("change", name=name, value=value)

    def do(self, command: str, **args):
        return self.request("do", name=command, args=args)

    @property
    def controlling(self) -> bool:
        """This client holds the control lease (as far as it knows: a lapse shows on the next call)."""
        return self._token is not None and self._lease_lost is None

    @contextmanager
    def control(self):
        """Hold the control lease for the block, renewed by heartbeats in the background.

        Re-entrant and thread-safe: nested or concurrent ``control()`` blocks of this client
        share one lease, released when the last of them ends.
        """
        with self._lease_lock:
            if self._lease_depth == 0:
                self._lease_lost = None
                lease = self.request("lease", value="acquire")
                self._token = lease["token"]
                self._start_heartbeat(float(lease["lease_time"]) / 4.0)
            self._lease_depth += 1
        try:
            yield self
        finally:
            with self._lease_lock:
                self._lease_depth -= 1
                if self._lease_depth == 0:
                    self._stop_heartbeat.set()
                    if self._heartbeat:
                        self._heartbeat.join(timeout=self.timeout + 1.0)
                    self._heartbeat = None
                    lost = self._lease_lost
                    self._lease_lost = None
                    try:
                        if not lost:
                            self.request("lease", value="release")
                    except LFAError:
                        pass
                    finally:
                        self._token = None

    def _start_heartbeat(self, period: float):
        self._stop_heartbeat.clear()
        token = self._token

        def renew(sock, timeout):
            self.request("lease", value="renew", sock=sock, token=token, timeout=timeout)

        def lost(why):
            self._lease_lost = why

        self._heartbeat = heartbeat(self._connect, renew, period, self._stop_heartbeat, lost)

    def wait_for(self, state: str, timeout: float = 60.0, poll: float = 0.02):
        """Block until the instrument reports ``state``; raise on a fault, a lost lease or a timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.status()
            if st["state"] == state:
                return st
            if st["state"] == "fault" and state != "fault":
                raise InstrumentFault(st["fault"])
            time.sleep(poll)
        raise LFAError("Timeout", f"the instrument did not reach {state!r} within {timeout:g} s")

    def approach(self, normal_force: float, timeout: float = 120.0):
        self.do("approach", normal_force=normal_force)
        return self.wait_for("in_contact", timeout)

    def set_drive_speed(self, speed: float):
        return self.change("drive_speed", speed)

    def start(self):
        return self.do("start")

    def stop(self):
        return self.do("stop")

    def retract(self, timeout: float = 120.0):
        self.do("retract")
        return self.wait_for("idle", timeout)

    def inject(self, kind: str, size: float | None = None, duration: float | None = None, **params) -> dict:
        """A fault on demand (a simulated instrument, lfa-zmq/1.2): ``kind`` one of ``describe()
        ["faults"]``, ``size`` in its unit (default the kind's), for ``duration`` s (default: until
        :meth:`clear_injected`); ``params`` the kind's others (``head="normal"``,
        ``at_position=``, ...). Returns the fault as the instrument took it."""
        args = {k: v for k, v in (("size", size), ("duration", duration)) if v is not None}
        return self.do("inject", kind=kind, **args, **params)["injected"]

    def clear_injected(self) -> int:
        """End every injected fault (lfa-zmq/1.2); returns how many there were."""
        return self.do("clear_injected")["cleared"]

    def read_timed(self, name: str) -> tuple:
        """``(value, instrument time, wall time)`` of a parameter (1.1: every reply carries both)."""
        self._need_1_1("read_timed")
        value = self.read(name)
        return (value, *self.stamps)

    def wait_until(self, t: float, timeout: float | None = None) -> float:
        """Block until instrument time reaches ``t`` (s); returns the instrument time then.

        It follows the instrument's clock, whatever its pace: the wait is asked for on a socket
        of its own (other threads' requests go on meanwhile), and every :data:`WAIT_CHECK` s
        without an answer the instrument is asked whether it is still there and in the same
        session.  ``timeout``: a limit in wall seconds (default none).  Raises
        :class:`NoServer` if the instrument stops answering, :class:`SessionChanged` if it began
        a new session (a restart, a reset), and ``Timeout`` past ``timeout``."""
        self._need_1_1("wait_until")
        t = float(t)
        session = self.identify()["session"]
        rid = next(self._ids)
        wall_end = None if timeout is None else time.monotonic() + float(timeout)
        s = self._connect()
        try:
            while True:
                chunk = (
                    WAIT_CHECK
                    if wall_end is None
                    else min(WAIT_CHECK, max(0.05, wall_end - time.monotonic()))
                )
                try:
                    args = {"session": session}
                    return float(
                        self.request("wait_until", value=t, args=args, sock=s, timeout=chunk, rid=rid)["t"]
                    )
                except NoServer:
                    pass  # no answer yet: is it there, and the same?
                except LFAError as exc:
                    if exc.error_class == "SessionChanged":
                        raise SessionChanged(exc.text) from None
                    raise
                if self.identify()["session"] != session:  # NoServer if it has gone
                    raise SessionChanged(f"the instrument began a new session while waiting for t = {t:g} s")
                if wall_end is not None and time.monotonic() >= wall_end:
                    now = float(self.status()["time"])
                    raise LFAError(
                        "Timeout", f"instrument time reached {now:g} s, not {t:g} s, within {timeout:g} s"
                    )
        finally:
            s.close(linger=0)

    def record(self, name: str) -> dict:
        """Record every block into the server's data folder as ``NAME.h5``: ``{"file", "entry"}``."""
        return self.do("record", name=name)

    def stop_recording(self) -> dict:
        return self.do("stop_recording")

    def events(self, timeout: float | None = None):
        """1.1 events as they are published: ``{"name", "value", "t", "wall", "session"}`` for
        every change of the state, the fault, a writable parameter, control or recording.  Each
        must come within ``timeout`` (s; default: none), or :class:`LFAError` ``Timeout`` is raised."""
        self._need_1_1("events")
        info = self.identify()
        sub = self._secure(self._ctx.socket(zmq.SUB))
        sub.setsockopt(zmq.LINGER, 0)
        if info["data_endpoint"].startswith("tcp://["):
            sub.setsockopt(zmq.IPV6, 1)
        sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_EVENT)
        sub.connect(info["data_endpoint"])
        try:
            while True:
                if not sub.poll(None if timeout is None else int(timeout * 1000)):
                    raise LFAError("Timeout", f"no event within {timeout:g} s")
                _topic, frame = sub.recv_multipart()
                yield P.decode_event(frame)
        finally:
            sub.close(linger=0)

    def _need_1_1(self, what: str):
        if not P.speaks_1_1(self.protocol):
            raise LFAError(
                "NoSuchCommand", f"{what} is new in lfa-zmq/1.1; this driver speaks 1.0", "protocol"
            )

    def tare(self, timeout: float = 5.0):
        """Zero the force channels with the tip out of contact (state ``idle``): the heads' drift
        since the last tare is taken out, as before any measurement on a real instrument.  Waits
        for a block with the tip free if the instrument has just retracted."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.do("tare")
            except LFAError as exc:
                waiting = exc.error_class == "IsBusy" and "out of contact" in exc.text
                if not waiting or time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def safe_stop(self):
        """Stop sliding and retract, as a script does when it is interrupted: every step tried,
        none raising (returns what failed, empty if nothing did)."""
        failed = []
        for step in (self.stop, self.retract):
            try:
                if step is self.stop and self.read("state") != "sliding":
                    continue
                step()
            except Exception as exc:  # noqa: BLE001 - tidying up on the way out: report, do not raise
                failed.append(f"{step.__name__}: {exc}")
        return failed

    # -- data ----------------------------------------------------------------------------------
    def stream(self, timeout: float | None = None, session: str | None = None):
        """Blocks as they are published: ``(block, gap)`` with ``gap`` the number of blocks missed.

        Each block must come within ``timeout`` (s; default the driver's), or :class:`LFAError`
        ``Timeout`` is raised; a block of another session than ``session`` (default: the one
        current when the stream starts) raises :class:`SessionChanged`.
        """
        info = self.identify()
        session = session or info["session"]
        sub = self._secure(self._ctx.socket(zmq.SUB))
        sub.setsockopt(zmq.LINGER, 0)
        if info["data_endpoint"].startswith("tcp://["):
            sub.setsockopt(zmq.IPV6, 1)
        sub.setsockopt(zmq.RCVHWM, 100_000)
        sub.setsockopt(zmq.MAXMSGSIZE, P.MAX_BLOCK + 4096)
        sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
        sub.connect(info["data_endpoint"])
        last = None
        t_out = self.timeout if timeout is None else timeout
        try:
            while True:
                if not sub.poll(int(t_out * 1000)):
                    raise LFAError(
                        "Timeout", f"no data block from {info['data_endpoint']} within {t_out:g} s"
                    )
                _topic, frame = sub.recv_multipart()
                blk = P.decode_block(frame)
                if blk["session"] != session:
                    raise SessionChanged(
                        f"the instrument began a new session ({blk['session']}, was {session}): "
                        "a new scene, a reset or a restart"
                    )
                gap = 0 if last is None else blk["seq"] - last - 1
                last = blk["seq"]
                yield blk, gap
        finally:
            sub.close(linger=0)

    def acquire(
        self, seconds: float, allow_state_change: bool = False, start: float | None = None, on_block=None
    ) -> dict:
        """Exactly ``round(seconds * rate)`` consecutive samples, every channel plus "time";
        ``start``: from the first sample at or after that instrument time (s), which may lie in
        the past (fetched from the ring, which holds the last 60 s) or ahead (waited for).
        ``on_block(part)``: called with each part of the result (the same dict of channels and
        "time") as it arrives, in order, so that a caller can write it away before the
        acquisition ends (the parts together are the result).

        Blocks the live stream dropped are fetched from the instrument's ring; if they are gone,
        :class:`LFAError` is raised: never partial data.  The acquisition raises
        :class:`InstrumentFault` if a fault latches, :class:`StateChanged` if the instrument
        leaves the state it began in (unless ``allow_state_change``), :class:`LeaseLost` if this
        client controlled it and lost the lease, and :class:`SessionChanged` for a new session.
        """
        info = self.identify()
        rate = float(info["sample_rate"])
        need = int(round(seconds * rate)) if isinstance(seconds, (int, float)) else 0
        if need < 1:
            raise LFAError("RangeError", f"seconds = {seconds!r}: at least one sample", "seconds")
        if start is not None:
            if isinstance(start, bool) or not (isinstance(start, (int, float)) and math.isfinite(start)):
                raise LFAError("WrongType", f"start = {start!r}: an instrument time in s", "start")
            now = float(self.status()["time"])
            if not (0.0 <= start <= now + MAX_AHEAD):
                raise LFAError(
                    "RangeError", f"start = {start!r}: an instrument time from 0 to {MAX_AHEAD:g} s ahead of "
                    f"now ({now:.6g} s)", "start",
                )  # fmt: skip
        controlling = self._token is not None
        parts: list = []
        state0 = [None]
        offset = 0
        given = 0  # samples handed to on_block
        for blk, _gap in self.stream(session=info["session"]):
            if controlling and (self._lease_lost or self._token is None):
                raise LeaseLost(self._lease_lost or "the control lease was released during the acquisition")
            got = self._next_blocks(parts, blk, start, rate)
            if got is None:
                continue  # before the start, or already had
            self._check_states(got, state0, allow_state_change)
            parts.extend(got)
            if start is not None:
                offset = max(0, int(math.ceil((start - parts[0]["t0"]) * rate - 1e-6)))
            have = sum(b["channels"]["normal_force"].size for b in parts) - offset
            if on_block is not None:
                given = self._hand_on(on_block, parts, offset, given, min(have, need), rate)
            if have >= need:
                break
        seqs = [b["seq"] for b in parts]
        if seqs != list(range(seqs[0], seqs[0] + len(seqs))):
            raise LFAError("HardwareError", "data blocks are not contiguous")
        out = {
            k: np.concatenate([b["channels"][k] for b in parts])[offset : offset + need]
            for k in parts[0]["channels"]
        }
        out["time"] = parts[0]["t0"] + (offset + np.arange(need)) / rate
        out["_seq"] = np.array(seqs)
        return out

    @staticmethod
    def _hand_on(on_block, parts: list, offset: int, given: int, upto: int, rate: float) -> int:
        """Samples ``given`` .. ``upto`` of the result (counted from ``offset`` into ``parts``) to
        ``on_block``; returns ``upto``."""
        if upto <= given:
            return given
        lo, hi = offset + given, offset + upto
        out: dict[str, list] = {}
        n0 = 0
        for b in parts:
            n = b["channels"]["normal_force"].size
            a, z = max(lo, n0), min(hi, n0 + n)
            if a < z:
                for k, v in b["channels"].items():
                    out.setdefault(k, []).append(v[a - n0 : z - n0])
            n0 += n
        part = {k: np.concatenate(v) for k, v in out.items()}
        part["time"] = parts[0]["t0"] + np.arange(lo, hi) / rate
        on_block(part)
        return upto

    def _next_blocks(self, parts: list, blk: dict, start, rate: float):
        """The blocks to add for a block just received: those the live stream dropped before it
        (or, for the first, those back to ``start``), fetched, and it; None to skip it."""
        if not parts:
            first = blk["seq"]
            if start is not None:
                n = blk["channels"]["normal_force"].size
                ahead = int(math.floor((start - blk["t0"]) * rate / n + 1e-9))
                if ahead > 0:
                    return None  # the start is still to come
                first = max(0, blk["seq"] + ahead)
            return self._fetch(first, blk["seq"] - 1, blk) + [blk]
        expected = parts[-1]["seq"] + 1
        if blk["seq"] < expected:
            return None
        return self._fetch(expected, blk["seq"] - 1, blk) + [blk]

    def _fetch(self, a: int, b: int, like: dict | None = None) -> list:
        """Blocks ``a`` .. ``b`` from the instrument's ring, in fetches of at most 100 blocks and
        ``MAX_FETCH`` bytes (``like``: a block of the same size, to count them by)."""
        size = sum(v.nbytes for v in like["channels"].values()) if like else 0
        per = max(1, min(100, P.MAX_FETCH // max(size, 1) - 1)) if size else 100
        out = []
        for lo in range(a, b + 1, per):
            out += self.request("fetch", args={"from_seq": lo, "to_seq": min(lo + per - 1, b)})
        return out

    def _check_states(self, blocks: list, state0: list, allow_state_change: bool):
        for b in blocks:
            state = b.get("state")
            state0[0] = state if state0[0] is None else state0[0]
            if state == "fault":
                raise InstrumentFault(f"a fault latched during the acquisition: {self.read('fault')}")
            if state is not None and state != state0[0] and not allow_state_change:
                raise StateChanged(f"the instrument went from {state0[0]} to {state} during the acquisition")


def heartbeat(connect, renew, period: float, stop: threading.Event, lost) -> threading.Thread:
    """Renew a control lease every ``period`` s (a quarter of the lease time) from a thread of its
    own, over a socket of its own (``connect()``), until ``stop`` is set; ``lost(why)`` once if a
    renewal is refused or none got through for the lease time.  ``renew(sock, timeout)``.

    A thread, not a task of an event loop: nothing the caller's loop does (a document callback
    that blocks it for seconds, a slow writer) can delay a renewal past the lease time.  A renewal
    that gets no answer is sent again on a new socket (a refused handshake is not retried by
    ZeroMQ), as often as the lease time allows.
    """

    def beat():
        s = connect()
        renewed = time.monotonic()
        try:
            while not stop.wait(period):
                while True:
                    try:
                        renew(s, period)
                        renewed = time.monotonic()
                        break
                    except NoServer as exc:
                        if time.monotonic() - renewed > 4 * period or stop.is_set():
                            lost(f"the control lease was lost: {exc}")
                            return
                        s.close(linger=0)
                        s = connect()
                    except LFAError as exc:
                        lost(f"the control lease was lost: {exc}")
                        return
        finally:
            s.close(linger=0)

    t = threading.Thread(target=beat, name="lfa-heartbeat", daemon=True)
    t.start()
    return t
