"""The SECoP node's TCP shell: a listening socket and its connections, polled by the server's
loop beside the ZeroMQ sockets (one thread: the node and the device are never entered twice).

The clock comes first, as on the lfa-zmq face: each turn handles SECoP lines for at most
:data:`SECOP_TURN`, every connection within its own budget of handling time
(:class:`lfa_sim.device.budgets.Budget`, the lfa-zmq peers' rate); the lines a connection sent beyond it
wait in its inbox (at most :data:`INBOX` bytes; until they are handled the shell reads no more
from it, and its sender's TCP buffers hold the rest).  Output is checked against
:data:`MAX_PENDING` before each line is handled, so that no batch of requests can build more.

Resources are refused per connection and never end the server: at most :data:`MAX_CLIENTS`
connections, :data:`PER_ADDRESS` from one address; out of file descriptors, a connection is
accepted on a descriptor held in reserve and closed with an ``error_closed`` line saying why;
a refused client is told why the same way.  A connection that has sent nothing for
:data:`IDLE` s and either activated no updates or read none of them is closed.

A line over ``lfa_secop.MAX_LINE`` is answered with a ``ProtocolError`` and closes its
connection, and so does a client that lets more than ``MAX_PENDING`` bytes of replies and
updates pile up unread.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import struct
import termios
import time

import lfa_secop as S

from ...errors import ParameterError
from ..budgets import Budget
from .node import Node

MAX_PENDING = 4 << 20  # bytes of output waiting for one client before it is dropped
MAX_CLIENTS = 64
PER_ADDRESS = 32  # connections from one address: none can take every place
SECOP_TURN = 0.005  # s of SECoP handling per turn of the server's loop
INBOX = 1 << 17  # bytes of a connection's unhandled lines before the shell stops reading it
IDLE = 60.0  # s without a request, and without updates read, before a connection is closed (--secop-idle)
#: what the loop takes from a connection per read (64 KiB: a line at most)
READ = 1 << 16
#: errors of accept() that say this process or the system is out of a resource
EXHAUSTED = (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM)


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
    def __init__(self, device, address: str, log=print, idle: float = IDLE):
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
        self.idle = idle
        self.inbox: dict = {}  # socket -> bytes received and not yet handled
        self.outbox: dict = {}  # socket -> bytes to send
        self.budgets: dict = {}  # socket -> Budget
        self.peers: dict = {}  # socket -> its address
        self._reserve = _reserve()  # a descriptor to accept (and refuse) with when out of them
        self._logged: dict = {}  # what was logged when (monotonic s), for notes at most every 10 s

    def sockets(self) -> list:
        """What the server's poller watches: the listener and the connections whose inbox has room
        (the others wait until their lines are handled; their senders' buffers hold the rest)."""
        return [self.listener, *(s for s, box in self.inbox.items() if len(box) < INBOX)]

    def pending(self) -> bool:
        """Whether lines wait to be handled (the server turns again for them)."""
        return any(b"\n" in box for box in self.inbox.values())

    def serve(self, ready: dict, now: float, wall: float) -> None:
        """Accept and read what ``ready`` (the poller's answer: file descriptors) says is
        readable, then handle waiting lines within the budgets; send what can be sent."""
        if self.listener.fileno() in ready:
            self._accept(now)
        for sock in [s for s in list(self.inbox) if s.fileno() in ready]:
            self._read(sock, now)
        self._handle_lines(now, wall)
        self.flush(now)

    # -- connections -----------------------------------------------------------------------
    def _accept(self, now):
        for _ in range(MAX_CLIENTS):  # a turn accepts at most this many
            try:
                sock, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in EXHAUSTED:
                    self._shed(exc, now)
                else:
                    self._note("accept", f"lfa-sim: a SECoP connection could not be accepted ({exc})", now)
                return
            host = addr[0]
            why = ""
            if len(self.inbox) >= MAX_CLIENTS:
                why = f"the node serves at most {MAX_CLIENTS} connections"
            elif sum(1 for a in self.peers.values() if a == host) >= PER_ADDRESS:
                why = f"at most {PER_ADDRESS} connections from one address ({host})"
            if why:
                _refuse(sock, why)
                self._note("full", f"lfa-sim: a SECoP connection refused: {why}", now)
                continue
            sock.setblocking(False)
            self.inbox[sock] = b""
            self.outbox[sock] = bytearray()
            self.budgets[sock] = Budget(stamp=now)
            self.peers[sock] = host
            self.node.connect(sock, now)

    def _shed(self, exc: OSError, now: float):
        """Out of file descriptors: the reserve one freed to accept the waiting connection, which
        is told why and closed, and taken again; the server goes on."""
        if self._reserve is not None:
            os.close(self._reserve)
            self._reserve = None
        try:
            sock, _ = self.listener.accept()
            _refuse(sock, f"the server is out of file descriptors ({exc.strerror}): try again later")
        except OSError:
            pass
        self._reserve = _reserve()
        self._note(
            "fds", f"lfa-sim: out of file descriptors ({exc.strerror}): a SECoP connection refused", now
        )

    def _read(self, sock, now):
        try:
            data = sock.recv(READ)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._close(sock, now)
            return
        self.inbox[sock] += data

    def _handle_lines(self, now: float, wall: float):
        """The waiting lines, connection by connection in turn, each within its budget, all within
        :data:`SECOP_TURN`."""
        turn_end = time.perf_counter() + SECOP_TURN
        for sock in list(self.inbox):
            if time.perf_counter() >= turn_end:
                return
            budget = self.budgets.get(sock)
            if budget is None or budget.refill(now) <= 0.0:
                continue
            while sock in self.inbox and time.perf_counter() < turn_end and budget.tokens > 0.0:
                buf = self.inbox[sock]
                line, nl, rest = buf.partition(b"\n")
                if not nl:
                    if len(buf) > S.MAX_LINE:
                        self._refuse_long(sock, buf, now, wall)
                    break
                self.inbox[sock] = rest
                if len(line) > S.MAX_LINE:
                    self._refuse_long(sock, line, now, wall)
                    break
                if len(self.outbox[sock]) > MAX_PENDING:
                    self._drop_slow(sock, now)
                    break
                tick = time.perf_counter()
                if line.strip():
                    for target, out in self.node.handle(sock, line, now, wall):
                        self._send(target, out)
                budget.spend(time.perf_counter() - tick)

    def _refuse_long(self, sock, raw: bytes, now, wall):
        """A line over ``MAX_LINE``: the error reply, then the connection is closed."""
        try:
            S.parse(raw)
        except S.SecopError as exc:
            self._send(sock, S.error(exc.action, exc.specifier, exc, wall))
        self.flush(now)
        self._close(sock, now)

    def _send(self, sock, data: bytes):
        box = self.outbox.get(sock)
        if box is not None:
            box += data

    def flush(self, now: float = 0.0) -> None:
        for sock, box in list(self.outbox.items()):
            if box:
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
                self._drop_slow(sock, now)
            elif not box and _unsent(sock) == 0:
                self.node.drained(sock, now)  # it reads what it is sent

    def _drop_slow(self, sock, now):
        self._note("slow", f"lfa-sim: a SECoP client reads too slowly ({len(self.outbox[sock]) >> 20} MiB "
                   "waiting): dropped", now)  # fmt: skip
        self._close(sock, now)

    def after_block(self, block: dict, wall: float, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        for sock, out in self.node.after_block(block, wall):
            self._send(sock, out)
        self.flush(now)

    def tick(self, now: float) -> None:
        """Renew the node's lease while a writer is live; close the idle connections."""
        self.node.tick(now)
        for sock in self.node.idle(now, self.idle):
            _refuse(sock, f"no request and no updates read for {self.idle:g} s", close=False)
            self._close(sock, now)

    def _close(self, sock, now):
        self.inbox.pop(sock, None)
        self.outbox.pop(sock, None)
        self.budgets.pop(sock, None)
        self.peers.pop(sock, None)
        self.node.disconnect(sock, now)
        try:
            sock.close()
        except OSError:
            pass

    def _note(self, key: str, text: str, now: float):
        """A line in the server's log, at most every 10 s for each kind."""
        if now - self._logged.get(key, -1e9) >= 10.0:
            self._logged[key] = now
            self.log(text)

    def close(self, now: float = 0.0):
        for sock in list(self.inbox):
            self._close(sock, now)
        self.listener.close()
        if self._reserve is not None:
            os.close(self._reserve)
            self._reserve = None


def _reserve() -> int | None:
    try:
        return os.open(os.devnull, os.O_RDONLY)
    except OSError:
        return None


def _refuse(sock, why: str, close: bool = True):
    """Tell a connection why it is refused or closed (one line, SECoP's error form)."""
    try:
        sock.setblocking(False)
        sock.send(S.line("error_closed", "", ["Impossible", why, {}]))
    except OSError:
        pass
    if close:
        try:
            sock.close()
        except OSError:
            pass


def _unsent(sock) -> int:
    """Bytes in the socket's kernel send queue not yet taken by the peer (SIOCOUTQ); 0 where it
    cannot be asked."""
    try:
        return struct.unpack("@i", fcntl.ioctl(sock.fileno(), termios.TIOCOUTQ, b"\0\0\0\0"))[0]
    except (OSError, ValueError, AttributeError):
        return 0


__all__ = ["SecopShell", "parse_address"]
