"""``lfa-sim serve``: the thin ZeroMQ shell around :class:`~lfa_sim.device.Device`.

Commands arrive on a ROUTER socket (clients use DEALER), data blocks leave on
a PUB socket, paced to the wall clock (``--speed realtime``), N times faster,
or as fast as the simulation runs (``max``).  Everything the instrument does
is in the device object; here are only sockets, the clock and shutdown.

Security: loopback binds need nothing.  Any other address needs CurveZMQ:
the server's key pair and a folder of the public keys of the clients it
admits (``lfa-sim keys`` makes them); an unlisted client cannot connect.
"""

from __future__ import annotations

import ipaddress
import os
import signal
import time
from dataclasses import dataclass
from urllib.parse import urlparse

import lfa_protocol as P
import zmq
from lfa_protocol import LFAError

from .device import Device
from .errors import ParameterError
from .schema import units_of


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


def data_endpoint_for(bind: str) -> str:
    u = urlparse(bind)
    if u.scheme != "tcp" or u.port is None:
        raise ParameterError("--bind", bind, "tcp://HOST:PORT")
    return f"tcp://{u.hostname}:{u.port + 1}"


def make_keys(folder: str, name: str) -> tuple[str, str]:
    """A CurveZMQ key pair in ``folder``: ``NAME.key`` (public) and ``NAME.key_secret``."""
    from zmq.auth import create_certificates

    os.makedirs(folder, exist_ok=True)
    return create_certificates(folder, name)


@dataclass(frozen=True)
class ServeOptions:
    """How ``lfa-sim serve`` serves: endpoints, pacing, the lease, keys, recording."""

    scene: str = "table1"
    bind: str = "tcp://127.0.0.1:5555"
    data_bind: str | None = None  # default: the command port + 1
    speed: float = 1.0  # instrument seconds per wall second; inf: as fast as it runs
    lease_time: float = 2.0  # s
    block_seconds: float = 0.1  # s of instrument time per published block
    server_key: str | None = None  # CurveZMQ: the server's NAME.key_secret
    client_keys: str | None = None  # CurveZMQ: the folder of admitted public keys
    record: str | None = None  # an HDF5 file to record every block into


class Server:
    def __init__(self, options: ServeOptions | None = None, **kw):
        o = options if options is not None else ServeOptions(**kw)
        scene, bind, data_bind, speed = o.scene, o.bind, o.data_bind, o.speed
        lease_time, block_seconds, record = o.lease_time, o.block_seconds, o.record
        server_key, client_keys = o.server_key, o.client_keys
        if not (speed == float("inf") or speed > 0):
            raise ParameterError("--speed", speed, "realtime, a factor > 0, or max")
        self.speed = speed
        self.bind = bind
        self.data_bind = data_bind or data_endpoint_for(bind)
        self.ctx = zmq.Context()
        self.auth = None
        secure = not (is_loopback(bind) and is_loopback(self.data_bind))
        if secure and not (server_key and client_keys):
            raise ParameterError(
                "--bind",
                bind,
                "a loopback address, or --server-key and --client-keys (CurveZMQ) for any other",
            )
        self.router = self.ctx.socket(zmq.ROUTER)
        self.pub = self.ctx.socket(zmq.PUB)
        for s in (self.router, self.pub):
            s.setsockopt(zmq.LINGER, 100)
        self.router.setsockopt(zmq.MAXMSGSIZE, P.MAX_MESSAGE + 4096)
        self.router.setsockopt(zmq.ROUTER_MANDATORY, 0)
        # at most 100 blocks queued per subscriber, and a kernel buffer of a few blocks: a slow
        # subscriber then loses blocks (visibly, and fetchable from the ring) instead of
        # piling up tens of MB in socket buffers
        self.pub.setsockopt(zmq.SNDHWM, 100)
        self.pub.setsockopt(zmq.SNDBUF, 1 << 16)
        if secure:
            from zmq.auth import load_certificate
            from zmq.auth.thread import ThreadAuthenticator

            self.auth = ThreadAuthenticator(self.ctx)
            self.auth.start()
            self.auth.configure_curve(domain="*", location=client_keys)
            public, secret = load_certificate(server_key)
            for s in (self.router, self.pub):
                s.curve_secretkey = secret
                s.curve_publickey = public
                s.curve_server = True
        self.router.bind(bind)
        self.pub.bind(self.data_bind)
        self.device = Device(scene, lease_time=lease_time, block_seconds=block_seconds, now=time.monotonic())
        self.device.time_scale = speed
        self.recorder = None
        if record:
            from . import __version__
            from .recording import Recorder

            info = self.device.identify()
            self.recorder = Recorder(
                record, info["sample_rate"], info["channels"], self.device.scene.as_dict(),
                f"lfa-sim {__version__}", P.VERSION, title=f"lfa-sim serve {self.device.scene.name}",
                parameter_units=units_of,
            )  # fmt: skip
        self.running = True

    def _reply(self, ident, frame):
        try:
            self.router.send_multipart([ident, frame], zmq.NOBLOCK)
        except zmq.ZMQError:
            pass  # the client went away

    def _handle(self, frames, now):
        ident = frames[0]
        if len(frames) != 2:
            self._reply(ident, P.encode_reply(None, error=P.ProtocolError("a request is one frame")))
            return
        frame = frames[1]
        try:
            req = P.decode_request(frame)
        except LFAError as exc:
            self._reply(ident, P.encode_reply(P.request_id_of(frame), error=exc))
            return
        try:
            value = self.device.handle(req, now, peer=ident)
            if req.op == "identify":
                value = dict(value, data_endpoint=self.data_bind)
            out = P.encode_reply(req.id, value)
        except LFAError as exc:
            out = P.encode_reply(req.id, error=exc)
        except Exception as exc:  # the server never dies of a request
            out = P.encode_reply(req.id, error=LFAError("HardwareError", f"{type(exc).__name__}: {exc}"))
        self._reply(ident, out)

    def run(self):
        dev = self.device
        next_due = time.monotonic()
        poller = zmq.Poller()
        poller.register(self.router, zmq.POLLIN)
        while self.running:
            scale = dev.time_scale  # sim.time_scale may change it
            block_wall = dev.block_seconds / scale if scale != float("inf") else 0.0
            now = time.monotonic()
            wait = max(0.0, next_due - now)
            events = dict(poller.poll(int(wait * 1000) if block_wall else 0))
            if self.router in events:
                for _ in range(1000):  # everything waiting, then back to the clock
                    try:
                        frames = self.router.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._handle(frames, time.monotonic())
            now = time.monotonic()
            dev.check_lease(now)
            if now >= next_due:
                blk = dev.advance()
                if self.recorder:
                    self.recorder.add(blk["t0"], blk["channels"])
                frame = P.encode_block(dev.session, blk["seq"], blk["t0"], blk["rate"], blk["channels"])
                try:
                    self.pub.send_multipart([P.TOPIC_DATA, frame], zmq.NOBLOCK)
                except zmq.Again:
                    pass  # a slow subscriber loses it live; it can fetch it from the ring
                next_due = max(next_due + block_wall, now - 5 * block_wall)
        self.close()

    def close(self):
        if self.recorder:
            self.recorder.close()
        for s in (self.router, self.pub):
            s.close(linger=100)
        if self.auth:
            self.auth.stop()
        self.ctx.term()


def serve(**kw):
    srv = Server(**kw)

    def stop(*_):
        srv.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    srv.run()
