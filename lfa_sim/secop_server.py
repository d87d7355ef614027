"""The SECoP node's TCP shell: a listening socket and its connections, polled by the server's
loop beside the ZeroMQ sockets (one thread: the node and the device are never entered twice).

Lines are split as they arrive; a line over ``lfa_secop.MAX_LINE`` is answered with a
``ProtocolError`` and closes its connection, and so does a client that lets more than
``MAX_PENDING`` bytes of replies and updates pile up unread.
"""

from __future__ import annotations

import errno
import socket

import lfa_secop as S

from .errors import ParameterError
from .secop import Node

MAX_PENDING = 4 << 20  # bytes of output waiting for one client before it is dropped
MAX_CLIENTS = 64


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6), loopback only: SECoP has no authentication."""
    import ipaddress

    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    try:
        number = int(port)
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        raise ParameterError("--secop", text, "HOST:PORT, e.g. 127.0.0.1:10767") from None
    if not sep or not (0 < number < 65536):
        raise ParameterError("--secop", text, "HOST:PORT with a port from 1 to 65535")
    if not loopback:
        raise ParameterError("--secop", text, "a loopback address (SECoP has no authentication)")
    return host, number


class SecopShell:
    def __init__(self, device, address: str, log=print):
        host, port = parse_address(address)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            self.listener = socket.create_server((host, port), family=family, backlog=16)
        except OSError as exc:
            raise ParameterError(
                "--secop", address, f"an address this machine can listen on ({exc})"
            ) from None
        self.listener.setblocking(False)
        self.address = f"{host}:{self.listener.getsockname()[1]}"
        self.node = Node(device)
        self.log = log
        self.inbox: dict = {}  # socket -> bytes received, not yet a whole line
        self.outbox: dict = {}  # socket -> bytes to send

    def sockets(self) -> list:
        return [self.listener, *self.inbox]

    def serve(self, ready: dict, now: float, wall: float) -> None:
        """Accept, read and answer what ``ready`` (the poller's answer: file descriptors for plain
        sockets) says is readable."""
        if self.listener.fileno() in ready:
            self._accept(now)
        for sock in [s for s in list(self.inbox) if s.fileno() in ready]:
            self._read(sock, now, wall)
        self.flush()

    def _accept(self, now):
        while True:
            try:
                sock, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            if len(self.inbox) >= MAX_CLIENTS:
                sock.close()
                continue
            sock.setblocking(False)
            self.inbox[sock] = b""
            self.outbox[sock] = bytearray()
            self.node.connect(sock)

    def _read(self, sock, now, wall):
        try:
            data = sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._close(sock, now)
            return
        buf = self.inbox[sock] + data
        *lines, rest = buf.split(b"\n")
        self.inbox[sock] = rest
        for raw in lines:
            if len(raw) > S.MAX_LINE:
                self._refuse_long(sock, raw, now, wall)
                return
            if raw.strip():
                for target, out in self.node.handle(sock, raw, now, wall):
                    self._send(target, out)
        if len(rest) > S.MAX_LINE:
            self._refuse_long(sock, rest, now, wall)

    def _refuse_long(self, sock, raw: bytes, now, wall):
        """A line over ``MAX_LINE``: the error reply, then the connection is closed."""
        try:
            S.parse(raw)
        except S.SecopError as exc:
            self._send(sock, S.error(exc.action, exc.specifier, exc, wall))
        self.flush()
        self._close(sock, now)

    def _send(self, sock, data: bytes):
        box = self.outbox.get(sock)
        if box is not None:
            box += data

    def flush(self, now: float = 0.0) -> None:
        for sock, box in list(self.outbox.items()):
            if not box:
                continue
            try:
                sent = sock.send(box)
                del box[:sent]
            except (BlockingIOError, InterruptedError):
                pass
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                    self._close(sock, now)
                    continue
            if len(box) > MAX_PENDING:
                self.log(f"lfa-sim: a SECoP client reads too slowly ({len(box) >> 20} MiB waiting): dropped")
                self._close(sock, now)

    def after_block(self, block: dict, wall: float) -> None:
        for sock, out in self.node.after_block(block, wall):
            self._send(sock, out)
        self.flush()

    def tick(self, now: float) -> None:
        self.node.tick(now)

    def _close(self, sock, now):
        self.inbox.pop(sock, None)
        self.outbox.pop(sock, None)
        self.node.disconnect(sock, now)
        try:
            sock.close()
        except OSError:
            pass

    def close(self, now: float = 0.0):
        for sock in list(self.inbox):
            self._close(sock, now)
        self.listener.close()


__all__ = ["SecopShell", "parse_address"]
