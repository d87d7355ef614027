"""Who is admitted to the lfa-zmq server, and how a bad connection is put out.

Loopback binds need nothing; any other address needs CurveZMQ (the server's key pair and a
folder of the public keys of the clients it admits, read again when it changes). Without
CurveZMQ the server answers the command socket's handshakes itself (ZAP, RFC 27): it admits
every connection but from an address in its refusal period, which a flood of messages of many
frames starts (:data:`FLOOD_MESSAGES` within a second: :data:`REFUSE_AFTER_MANY_FRAMES`).
"""

from __future__ import annotations

import hashlib
import ipaddress
import os
import re
import socket
import time
from dataclasses import dataclass, field
from urllib.parse import urlparse

import lfa_protocol as P
import zmq

from ...errors import ParameterError
from ..budgets import PEER_BURST

PEERS = 4096  # peers (and addresses) whose budgets and counts are kept
KEY_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: s during which new connections from an address are refused after one of its connections sent
#: a message of many frames (its handshake fails, so nothing it queued is sent); without it a
#: flood of such messages reconnecting every 100 ms pushed 540 MB/s through the server's core
REFUSE_AFTER_MANY_FRAMES = 2.0
FLOOD_MESSAGES = 5  # messages of many frames from one address within a second: a flood
ZAP_ENDPOINT = "inproc://zeromq.zap.01"  # where libzmq asks whether to admit a connection (RFC 27)


def is_loopback(endpoint: str) -> bool:
    u = urlparse(endpoint)
    if u.scheme in ("ipc", "inproc"):
        return True
    host = (u.hostname or "").strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def tcp_host_port(endpoint: str, flag: str) -> tuple[str, int]:
    u = urlparse(endpoint)
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme != "tcp" or not u.hostname or port is None:
        raise ParameterError(flag, endpoint, "tcp://HOST:PORT, e.g. tcp://127.0.0.1:5555 or tcp://[::1]:5555")
    return u.hostname, port


def data_endpoint_for(bind: str) -> str:
    """The data endpoint next to a command endpoint: the port + 1 (IPv6 hosts keep their brackets)."""
    host, port = tcp_host_port(bind, "--bind")
    host = f"[{host}]" if ":" in host else host
    return f"tcp://{host}:{port + 1}"


def make_keys(folder: str, name: str, force: bool = False) -> tuple[str, str]:
    """A CurveZMQ key pair in ``folder`` (made 0700): ``NAME.key`` (public) and ``NAME.key_secret``
    (0600).  An existing pair is kept unless ``force``; ``name`` is letters, digits, ``_``, ``-``."""
    from zmq.auth import create_certificates

    if not KEY_NAME.fullmatch(name):
        raise ParameterError("--name", name, "1-64 letters, digits, '_' or '-' (a file name stem, no path)")
    public = os.path.join(folder, f"{name}.key")
    secret = os.path.join(folder, f"{name}.key_secret")
    if not force and (os.path.exists(public) or os.path.exists(secret)):
        raise ParameterError("--name", name, f"a name not yet used in {folder} (or --force to replace it)")
    os.makedirs(folder, mode=0o700, exist_ok=True)
    os.chmod(folder, 0o700)
    old = os.umask(0o077)
    try:
        public, secret = create_certificates(folder, name)
    finally:
        os.umask(old)
    os.chmod(secret, 0o600)
    os.chmod(public, 0o644)
    return public, secret


def connection_of(frame):
    """``(fd, peer address)`` of the TCP connection ``frame`` came in on, or None."""
    try:
        fd = frame.get(zmq.SRCFD)
        if not isinstance(fd, int) or fd < 0:
            return None
        with socket.socket(fileno=os.dup(fd)) as s:  # a duplicate: libzmq keeps (and closes) its own
            return fd, s.getpeername()
    except (zmq.ZMQError, AttributeError, ValueError, OSError):
        return None


def drop_connection(conn) -> bool:
    """Shut down the connection ``(fd, peer address)`` (libzmq then ends the peer's session as
    for any broken connection), if that fd still carries it; False otherwise."""
    fd, peer = conn
    try:
        with socket.socket(fileno=os.dup(fd)) as s:
            if s.getpeername() != peer:
                return False  # closed meanwhile, and the fd reused by another connection
            s.shutdown(socket.SHUT_RDWR)
            return True
    except OSError:
        return False


def digest(frame: bytes) -> bytes:
    return hashlib.blake2b(frame, digest_size=16).digest()


@dataclass
class Peer:
    """What the server knows of one peer: its budget, whether it controls, its fetches in flight."""

    tokens: float = PEER_BURST
    stamp: float = 0.0
    token: str | None = None  # the lease token it used last
    fetches: list = field(default_factory=list)  # (tracker, bytes)

    def in_flight(self) -> int:
        self.fetches = [(t, n) for t, n in self.fetches if not t.done]
        return sum(n for _, n in self.fetches)


class Admission:
    """The server's admission, as a part of :class:`~.serving.Server`: its sockets' options and
    keys, the clients' key folder read again, the ZAP handler and the flood counter. Uses the
    server's ``o`` (options), ``ctx``, ``router``, ``pub``, ``data_bind``, ``zap``, ``auth``,
    ``_log``, ``_keys_stamp``, ``_bad``, ``_refused``, ``_dropped`` and ``_dropped_logged``."""

    def _configure_sockets(self, curve: bool):
        for s in (self.router, self.pub):
            s.setsockopt(zmq.LINGER, 100)
            if ":" in (urlparse(self.o.bind).hostname or "") or ":" in (
                urlparse(self.data_bind).hostname or ""
            ):
                s.setsockopt(zmq.IPV6, 1)
        r = self.router
        r.setsockopt(zmq.MAXMSGSIZE, P.MAX_MESSAGE + 1024)  # per frame: longer ones drop the peer
        r.setsockopt(zmq.RCVHWM, 4)  # messages queued per peer: a flood waits in its TCP buffers
        r.setsockopt(zmq.SNDHWM, 256)  # replies queued per peer; past it, a peer that never reads loses them
        r.setsockopt(zmq.RCVBUF, 1 << 18)
        r.setsockopt(zmq.SNDBUF, 1 << 18)
        r.setsockopt(zmq.ROUTER_MANDATORY, 0)
        # at most 100 blocks queued per subscriber, and a kernel buffer of a few blocks: a slow
        # subscriber then loses blocks (visibly, and fetchable from the ring) instead of
        # piling up tens of MB in socket buffers
        self.pub.setsockopt(zmq.SNDHWM, 100)
        self.pub.setsockopt(zmq.SNDBUF, 1 << 16)
        if not curve:
            # the server answers the command socket's handshakes itself (ZAP, in its loop): it
            # admits every connection but from an address in its refusal period
            self.zap = self.ctx.socket(zmq.REP)
            self.zap.setsockopt(zmq.LINGER, 0)
            self.zap.bind(ZAP_ENDPOINT)
            r.setsockopt(zmq.ZAP_DOMAIN, b"lfa-sim")
        if curve:
            from zmq.auth import load_certificate
            from zmq.auth.thread import ThreadAuthenticator

            try:
                public, secret = load_certificate(self.o.server_key)
            except (OSError, ValueError) as exc:
                raise ParameterError(
                    "--server-key", self.o.server_key, f"a NAME.key_secret file ({exc})"
                ) from None
            if not secret:
                raise ParameterError(
                    "--server-key", self.o.server_key, "the secret key file, NAME.key_secret"
                )
            if not os.path.isdir(self.o.client_keys):
                raise ParameterError("--client-keys", self.o.client_keys, "a folder of public NAME.key files")
            self.auth = ThreadAuthenticator(self.ctx)
            self.auth.start()
            self.auth.configure_curve(domain="*", location=self.o.client_keys)
            for s in (self.router, self.pub):
                s.curve_secretkey = secret
                s.curve_publickey = public
                s.curve_server = True

    @staticmethod
    def _folder_stamp(folder):
        if not folder or not os.path.isdir(folder):
            return None
        names = sorted(os.listdir(folder))
        return (os.stat(folder).st_mtime_ns, tuple(names))

    def _reload_keys(self):
        """The admitted clients' folder changed: read it again (a removed key is no longer admitted)."""
        if not self.auth:
            return
        stamp = self._folder_stamp(self.o.client_keys)
        if stamp != self._keys_stamp:
            self._keys_stamp = stamp
            self.auth.configure_curve(domain="*", location=self.o.client_keys)
            self._log(f"lfa-sim: client keys read again from {self.o.client_keys}")

    def _drop_many_frames(self, frames, now):
        """Close the connection a message of many frames came in on; without CurveZMQ, an
        address that sends :data:`FLOOD_MESSAGES` such messages within a second has its new
        connections refused for :data:`REFUSE_AFTER_MANY_FRAMES` (one bad message costs its own
        connection only, never its neighbours' on the same host); the log says so."""
        conn = connection_of(frames[-1])
        if conn is None or not drop_connection(conn):
            return
        self._dropped += 1
        address = conn[1][0]
        refusing = ""
        if self.zap is not None:
            start, count = self._bad.get(address, (now, 0))
            start, count = (start, count + 1) if now - start < 1.0 else (now, 1)
            if len(self._bad) >= PEERS:  # addresses rotated: forget the old counts
                self._bad = {a: c for a, c in self._bad.items() if now - c[0] < 1.0}
            self._bad[address] = (start, count)
            if count >= FLOOD_MESSAGES:
                if len(self._refused) >= PEERS:  # forget the expired refusals first
                    self._refused = {a: u for a, u in self._refused.items() if u > now}
                self._refused[address] = now + REFUSE_AFTER_MANY_FRAMES
                refusing = (f"; {count} such from {address} within a second: its new connections refused for "
                            f"{REFUSE_AFTER_MANY_FRAMES:g} s")  # fmt: skip
        if refusing or now - self._dropped_logged > 10.0:
            self._log(
                f"lfa-sim: closed a connection from {address}: a message of {len(frames) - 1} "
                f"frames (a request is one frame; {self._dropped} such since the last note){refusing}"
            )
            self._dropped, self._dropped_logged = 0, now

    def _serve_zap(self):
        """Answer the handshakes waiting (ZAP 1.0, RFC 27): 200 but for an address whose
        refusal period runs (a connection of it sent a message of many frames), 400 then."""
        now = time.monotonic()
        while True:
            try:
                req = self.zap.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            if len(req) < 6:
                # not a ZAP request libzmq would send: answer with what can be answered
                rid = req[1] if len(req) > 1 else b""
                self.zap.send_multipart([b"1.0", rid, b"400", b"bad request", b"", b""])
                continue
            address = req[3].decode("utf-8", "replace")
            until = self._refused.get(address)
            if until is not None and now >= until:
                del self._refused[address]
                until = None
            if until is None:
                reply = [b"200", b"OK", b"anonymous"]
            else:
                reply = [
                    b"400",
                    b"refused for 2 s: a flood of messages of many frames came from this address",
                    b"",
                ]
            self.zap.send_multipart([b"1.0", req[1], *reply, b""])
