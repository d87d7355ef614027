"""lfa_driver: the client an acquisition script uses to drive a lateral force apparatus.

It speaks lfa-zmq/1.0 (``lfa_protocol``) and depends on pyzmq, msgpack and
numpy only; it cannot tell a simulated instrument from a real one except by
asking (``identify()["simulated"]``)::

    from lfa_driver import LFA
    with LFA("tcp://127.0.0.1:5555") as lfa:
        with lfa.control():                    # the control lease, renewed in the background
            lfa.approach(normal_force=7.2e-3)
            lfa.set_drive_speed(28e-6)
            lfa.start()
            data = lfa.acquire(seconds=2.0)    # channel name -> numpy array, with "time"
            lfa.stop()
            lfa.retract()

Commands go over a DEALER socket with a timeout and retries; a retry carries
the same request id, so the instrument never runs a command twice.  Error
replies are raised as :class:`LFAError` with the protocol's error class.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from contextlib import contextmanager

import lfa_protocol as P
import numpy as np
import zmq
from lfa_protocol import LFAError

__all__ = ["LFA", "LFAError"]


class LFA:
    """A connection to one instrument at ``endpoint`` (its command socket)."""

    def __init__(
        self,
        endpoint: str = "tcp://127.0.0.1:5555",
        timeout: float = 2.0,
        retries: int = 3,
        server_public_key: str | None = None,
        client_key: str | None = None,
    ):
        """``server_public_key`` (the server's public ``NAME.key`` file) and ``client_key``
        (this client's ``NAME.key_secret``) switch on CurveZMQ, which a server on a
        non-loopback address requires (``lfa-sim keys`` makes the files)."""
        self.endpoint = endpoint
        self.timeout = float(timeout)
        self.retries = int(retries)
        self._curve = None
        if server_public_key or client_key:
            from zmq.auth import load_certificate

            if not (server_public_key and client_key):
                raise LFAError(
                    "WrongType", "CurveZMQ needs both server_public_key and client_key", "client_key"
                )
            server_public, _ = load_certificate(server_public_key)
            public, secret = load_certificate(client_key)
            self._curve = (server_public, public, secret)
        self._ctx = zmq.Context.instance()
        self._sock = self._connect()
        self._ids = itertools.count(int.from_bytes(os.urandom(4), "little"))
        self._token: str | None = None
        self._lock = threading.Lock()
        self._heartbeat: threading.Thread | None = None
        self._stop_heartbeat = threading.Event()

    def _secure(self, s):
        if self._curve:
            s.curve_serverkey, s.curve_publickey, s.curve_secretkey = self._curve
        return s

    def _connect(self):
        s = self._secure(self._ctx.socket(zmq.DEALER))
        s.setsockopt(zmq.LINGER, 100)
        s.setsockopt(zmq.MAXMSGSIZE, P.MAX_BLOCK + 4096)
        s.connect(self.endpoint)
        return s

    # -- plumbing ------------------------------------------------------------------
    def request(self, op: str, name=None, value=None, args=None, sock=None, token=None):
        """One request, answered or raised; retried with the same id on timeout."""
        rid = next(self._ids)
        client = token if token is not None else self._token
        frame = P.encode_request(
            P.Request(id=rid, op=op, name=name, value=value, args=args or {}, client=client)
        )
        own = sock is None
        sock = sock or self._sock
        with self._lock if own else _nolock():
            for _ in range(self.retries + 1):
                sock.send(frame)
                deadline = time.monotonic() + self.timeout
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0 or not sock.poll(int(left * 1000) + 1):
                        break
                    msg = P.decode_reply(sock.recv())
                    if msg["id"] != rid:
                        continue  # a late answer to an earlier, retried request
                    if not msg["ok"]:
                        raise P.error_from_reply(msg)
                    return msg.get("value")
        raise LFAError("Timeout", f"no reply to {op} from {self.endpoint} within {self.timeout:g} s")

    def close(self):
        self._stop_heartbeat.set()
        if self._heartbeat:
            self._heartbeat.join(timeout=2.0)
        if self._token:
            try:
                self.request("lease", value="release")
            except LFAError:
                pass
            self._token = None
        self._sock.close(linger=100)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the instrument ------------------------------------------------------------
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

    @contextmanager
    def control(self):
        """Hold the control lease for the block, renewed by heartbeats in the background."""
        lease = self.request("lease", value="acquire")
        self._token = lease["token"]
        period = float(lease["lease_time"]) / 4.0
        self._stop_heartbeat.clear()

        def beat():
            s = self._connect()
            try:
                while not self._stop_heartbeat.wait(period):
                    try:
                        self.request("lease", value="renew", sock=s, token=self._token)
                    except LFAError:
                        pass
            finally:
                s.close(linger=0)

        self._heartbeat = threading.Thread(target=beat, name="lfa-heartbeat", daemon=True)
        self._heartbeat.start()
        try:
            yield self
        finally:
            self._stop_heartbeat.set()
            self._heartbeat.join(timeout=2.0)
            self._heartbeat = None
            try:
                self.request("lease", value="release")
            finally:
                self._token = None

    def wait_for(self, state: str, timeout: float = 60.0, poll: float = 0.02):
        """Block until the instrument reports ``state`` (or raise on a fault or timeout)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.status()
            if st["state"] == state:
                return st
            if st["state"] == "fault" and state != "fault":
                raise LFAError("Fault", st["fault"])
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

    # -- data ----------------------------------------------------------------------
    def stream(self, timeout: float | None = None):
        """Blocks as they are published: ``(block, gap)`` with ``gap`` the number of blocks missed."""
        info = self.identify()  # the current session: a new scene restarts the sequence
        sub = self._secure(self._ctx.socket(zmq.SUB))
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.RCVHWM, 100_000)
        sub.setsockopt(zmq.MAXMSGSIZE, P.MAX_BLOCK + 4096)
        sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
        sub.connect(info["data_endpoint"])
        last = None
        t_out = self.timeout if timeout is None else timeout
        try:
            while True:
                if not sub.poll(int(t_out * 1000)):
                    raise LFAError("Timeout", f"no data block within {t_out:g} s")
                topic, frame = sub.recv_multipart()
                blk = P.decode_block(frame)
                if blk["session"] != info["session"]:
                    continue
                gap = 0 if last is None else blk["seq"] - last - 1
                last = blk["seq"]
                yield blk, gap
        finally:
            sub.close(linger=0)

    def acquire(self, seconds: float) -> dict:
        """Exactly ``round(seconds * rate)`` consecutive samples, every channel plus "time".

        Blocks the live stream dropped are fetched from the instrument's ring;
        if they are gone, :class:`LFAError` is raised: never partial data.
        """
        info = self.identify()
        rate = float(info["sample_rate"])
        need = int(round(seconds * rate))
        if need < 1:
            raise LFAError("RangeError", f"seconds = {seconds!r}: at least one sample", "seconds")
        parts = []
        have = 0
        first_seq = None
        next_seq = None
        for blk, _gap in self.stream():
            if first_seq is None:
                first_seq = next_seq = blk["seq"]
            if blk["seq"] < next_seq:
                continue
            if blk["seq"] > next_seq:  # fetch what the live stream dropped
                missed = self.request("fetch", args={"from_seq": next_seq, "to_seq": blk["seq"] - 1})
                parts.extend(missed)
                have += sum(m["channels"]["normal_force"].size for m in missed)
            parts.append(blk)
            have += blk["channels"]["normal_force"].size
            next_seq = blk["seq"] + 1
            if have >= need:
                break
        seqs = [b["seq"] for b in parts]
        if seqs != list(range(seqs[0], seqs[0] + len(seqs))):
            raise LFAError("HardwareError", "data blocks are not contiguous")
        out = {k: np.concatenate([b["channels"][k] for b in parts])[:need] for k in parts[0]["channels"]}
        t0 = parts[0]["t0"]
        out["time"] = t0 + np.arange(need) / rate
        out["_seq"] = np.array(seqs)
        return out


class _nolock:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
