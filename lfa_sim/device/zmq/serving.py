"""``lfa-sim serve``: the thin ZeroMQ shell around :class:`~lfa_sim.device.core.Device`.

Commands arrive on a ROUTER socket (clients use DEALER), data blocks leave on
a PUB socket, paced to the wall clock (``--speed realtime``), N times faster,
or as fast as the simulation runs (``max``).  Everything the instrument does
is in the device object; here are only sockets, the clock, budgets and shutdown.

The clock comes first.  Each turn of the loop handles requests for at most
:data:`TURN_BUDGET` (or until the next block is due), then runs the clock, so
that no traffic can stop the instrument's time or its data.  Every peer has a
budget of handling time (:data:`PEER_RATE`, with a burst of :data:`PEER_BURST`),
and all observers together one more (:data:`OBSERVERS_RATE`); the bytes a request
brings and its reply takes count as time too (:data:`BYTE_COST`); a peer over it
gets a short ``IsBusy`` reply without its request being unpacked.  The
controller (the peer that uses the lease) has no such limit.  While the observers
together are over their budget, at most :data:`THROTTLE_READS` requests are read per
:data:`THROTTLE_SLICE`.  Request frames are refused before unpacking when longer than
``MAX_MESSAGE`` (ZeroMQ drops the peer); a message of more than one frame closes its
connection, and (without CurveZMQ, whose authenticator answers the handshakes then) an address
that sends :data:`FLOOD_MESSAGES` of them within a second has its new connections refused by
the server's own ZAP handler for :data:`REFUSE_AFTER_MANY_FRAMES`; a peer's queue is bounded
(``RCVHWM``); fetched data not yet taken off the
socket by a peer is bounded per peer and in all (:data:`FETCH_PEER`, :data:`FETCH_ALL`).

Security: loopback binds need nothing.  Any other address needs CurveZMQ:
the server's key pair and a folder of the public keys of the clients it
admits (``lfa-sim keys`` makes them); an unlisted client cannot connect.  Keys
given for a loopback bind are used too.  The folder is read again when it changes.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from collections import OrderedDict

import lfa_protocol as P
import zmq
from lfa_protocol import LFAError
from zmq.utils.monitor import recv_monitor_message

from ...errors import ParameterError
from ..budgets import BYTE_COST, OBSERVERS_RATE, PEER_BURST, PEER_RATE, TURN_BUDGET
from ..core import Device
from .admission import (
    FLOOD_MESSAGES,
    KEY_NAME,
    PEERS,
    REFUSE_AFTER_MANY_FRAMES,
    ZAP_ENDPOINT,
    Admission,
    Peer,
    data_endpoint_for,
    digest,
    is_loopback,
    make_keys,
    tcp_host_port,
)
from .options import ServeOptions
from .recorder import Recording

THROTTLE_SLICE = 0.001  # s
THROTTLE_READS = 32  # requests read per slice while the observers are over their budget
FETCH_PEER = 12 << 20  # bytes of fetched data one peer may have waiting on its socket
FETCH_ALL = 32 << 20  # ... and all peers together
_WAITING = object()  # a wait_until answered later
#: the reply to a peer over its budget (the driver waits a little and asks again)
RATE_LIMITED = LFAError(
    "IsBusy", "too many requests: this client is over its share of the instrument", "rate"
)


class Server(Admission, Recording):
    def __init__(self, options: ServeOptions | None = None, **kw):
        o = options if options is not None else ServeOptions(**kw)
        self.o = o
        self._log = o.log or (lambda line: print(line, file=sys.stderr, flush=True))
        if not (o.speed == float("inf") or 0.01 <= o.speed <= 1e4):
            raise ParameterError("--speed", o.speed, "realtime, a factor from 0.01 to 10000, or max")
        self.bind = o.bind
        tcp_host_port(o.bind, "--bind")
        self.data_bind = o.data_bind or data_endpoint_for(o.bind)
        tcp_host_port(self.data_bind, "--data-bind")
        if not os.path.isdir(o.data_dir):
            raise ParameterError("--data-dir", o.data_dir, "an existing folder")
        if o.record and os.path.exists(o.record) and not o.overwrite:
            raise ParameterError("--record", o.record, "a file that does not exist yet (or --overwrite)")
        curve = bool(o.server_key or o.client_keys)
        if curve and not (o.server_key and o.client_keys):
            raise ParameterError("--client-keys", o.client_keys, "--server-key and --client-keys together")
        if not (is_loopback(o.bind) and is_loopback(self.data_bind)) and not curve:
            raise ParameterError(
                "--bind",
                o.bind,
                "a loopback address, or --server-key and --client-keys (CurveZMQ) for any other",
            )
        # the instrument first (its tick loop compiled or loaded): "serving" means answering
        self._log(_loading_notice())
        tick = time.monotonic()
        self.device = Device(
            o.scene, lease_time=o.lease_time, block_seconds=o.block_seconds, now=time.monotonic(),
            scene_dirs=o.scene_dirs, encode=self._encode_block,
        )  # fmt: skip
        self.loaded_seconds = time.monotonic() - tick
        self.device.time_scale = o.speed
        self.device.recorder_control = self._record_control
        self._snapshot = self.device.snapshot()
        self.secop = None
        if o.secop:
            from ..secop.shell import SecopShell

            self.secop = SecopShell(self.device, o.secop, self._log, idle=o.secop_idle)
        self.ctx = zmq.Context()
        self.auth = None
        self.zap = None  # the handler of new connections' handshakes (without CurveZMQ)
        self._refused: dict = {}  # address -> until (monotonic s): its new connections are refused
        self._bad: dict = {}  # address -> (since, count): its messages of many frames within a second
        self.router = self.ctx.socket(zmq.ROUTER)
        self.pub = self.ctx.socket(zmq.PUB)
        self._configure_sockets(curve)
        try:
            self.router.bind(o.bind)
        except zmq.ZMQError as exc:
            self._close_sockets()
            raise ParameterError("--bind", o.bind, f"an endpoint this machine can bind ({exc})") from None
        try:
            self.pub.bind(self.data_bind)
        except zmq.ZMQError as exc:
            self._close_sockets()
            raise ParameterError(
                "--data-bind", self.data_bind, f"an endpoint this machine can bind ({exc})"
            ) from None
        # the command socket's closed connections, so that a client's waits go with it
        self.monitor = self.router.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        self._waiting: dict = {}  # connection's fd -> the clients with waits on it
        self.recorder = None
        if o.record:
            self._start_recording(o.record)
        self._trim = _return_freed_memory()
        self.peers: OrderedDict = OrderedDict()
        self.observers = Peer(tokens=OBSERVERS_RATE)
        self._sent = 0  # bytes replied to the request being handled
        self._slice = [0.0, 0]  # the throttle's slice: its start (monotonic s), requests read in it
        self._resume = 0.0  # until then (monotonic s) the throttle reads no request
        self._dropped = 0  # connections closed for messages of many frames since the last log line
        self._dropped_logged = -1e9
        self._failed_logged = -1e9
        self._drop_blocks = 0  # blocks an injected fault drops from the live stream
        self.running = True
        self._keys_stamp = self._folder_stamp(o.client_keys)
        self._state = self.device.state

    # -- set-up ---------------------------------------------------------------------------------
    def _publish_events(self):
        """What changed since the last look, as 1.1 events on the data socket (topic ``event``)."""
        dev = self.device
        snap = dev.snapshot()
        if snap == self._snapshot:
            return
        wall = time.time()
        for name, value in snap.items():
            if value != self._snapshot.get(name):
                frame = P.encode_event(dev.session, name, value, dev.engine.time, wall)
                try:
                    self.pub.send_multipart([P.TOPIC_EVENT, frame], zmq.NOBLOCK)
                except zmq.Again:
                    pass
        self._snapshot = snap

    def _reply_due_waits(self):
        for peer, rid, v, value, error in self.device.due_waits():
            self._reply(peer, P.encode_reply(rid, value, error=error, v=v, **self._stamps(v)))

    def _stamps(self, v: str) -> dict:
        """1.1 replies carry the instrument time and the wall time."""
        if not P.speaks_1_1(v):
            return {}
        return {"t": self.device.engine.time, "wall": time.time()}

    def _encode_block(self, blk: dict) -> bytes:
        """What the device's ring keeps of a block: its frame as published."""
        return P.encode_block(
            self.device.session, blk["seq"], blk["t0"], blk["rate"], blk["channels"], blk["state"]
        )

    # -- requests -------------------------------------------------------------------------------
    def _peer(self, ident: bytes, now: float) -> Peer:
        p = self.peers.get(ident)
        if p is None:
            p = self.peers[ident] = Peer(stamp=now)
            while len(self.peers) > PEERS:
                gone, _ = self.peers.popitem(last=False)
                self.device.forget_waits(gone)  # the table stays bounded by the peers kept
        else:
            self.peers.move_to_end(ident)
            p.tokens = min(PEER_BURST, p.tokens + (now - p.stamp) * PEER_RATE)
            p.stamp = now
        return p

    def _is_controller(self, p: Peer) -> bool:
        return p.token is not None and p.token == self.device.lease_token

    def _reply(self, ident, frame, track=False):
        self._sent += len(frame)
        try:
            if track:
                return self.router.send_multipart([ident, frame], zmq.NOBLOCK, copy=False, track=True)
            self.router.send_multipart([ident, frame], zmq.NOBLOCK)
        except zmq.ZMQError:
            pass  # the client went away, or does not read its replies
        return None

    def _handle(self, frames, now):
        tick = time.perf_counter()
        ident = frames[0].bytes
        p = self._peer(ident, now)
        controller = self._is_controller(p)
        self._sent = 0
        if controller:
            self._answer(ident, frames, p, now)
            return
        self.observers.tokens = min(
            OBSERVERS_RATE, self.observers.tokens + (now - self.observers.stamp) * OBSERVERS_RATE
        )
        self.observers.stamp = now
        try:
            # over its own share, or (all observers being over theirs) among those using much
            if p.tokens < 0.0 or (self.observers.tokens < 0.0 and p.tokens < 0.5 * PEER_BURST):
                rid = P._leading_id(frames[1].bytes) if len(frames) == 2 else None
                v = P.leading_version(frames[1].bytes) if len(frames) == 2 else P.VERSION
                self._reply(ident, P.encode_reply(rid, error=RATE_LIMITED, v=v))
            else:
                self._answer(ident, frames, p, now)
        finally:
            # what it cost, refusals included: the time and the bytes moved; a debt is kept for
            # at most about a second of the rate that repays it
            spent = time.perf_counter() - tick + BYTE_COST * (sum(len(f) for f in frames) + self._sent)
            p.tokens = max(p.tokens - spent, -PEER_RATE)
            self.observers.tokens = max(self.observers.tokens - spent, -OBSERVERS_RATE)

    def _answer(self, ident, frames, p: Peer, now):
        if len(frames) != 2:
            # not a client of this protocol (a request is one frame, and ZeroMQ cannot bound the
            # number of frames): its connection is closed, as a frame over the size limit closes
            # it, so that a flood of them pays a new connection for every message instead of
            # streaming megabytes past the budgets; the error reply is sent first, but the
            # closing usually overtakes it: the server's log says why
            self._reply(ident, P.encode_reply(None, error=P.ProtocolError("a request is one frame")))
            self._drop_many_frames(frames, now)
            return
        frame = frames[1].bytes
        try:
            req = P.decode_request(frame)
        except LFAError as exc:
            v = getattr(exc, "version", P.VERSION)
            self._reply(ident, P.encode_reply(getattr(exc, "request_id", None), error=exc, v=v))
            return
        if self.o.verbose:
            self._log(f"lfa-sim: {ident.hex()[:8]} {req.op} {req.name or ''}".rstrip())
        if req.op == "fetch":
            self._fetch(ident, req, p, now, frame)
            return
        stamps = self._stamps(req.v)
        try:
            value = self._value(ident, req, p, now, frame, frames[1])
            if value is _WAITING:
                return  # answered when instrument time gets there
            out = P.encode_reply(req.id, value, v=req.v, **stamps)
        except LFAError as exc:
            out = P.encode_reply(req.id, error=exc, v=req.v, **stamps)
        except Exception as exc:  # noqa: BLE001 - the server never dies of a request
            err = LFAError("HardwareError", f"{type(exc).__name__}: {exc}")
            out = P.encode_reply(req.id, error=err, v=req.v, **stamps)
        self._reply(ident, out)
        if req.op in ("change", "do", "lease"):
            self._publish_events()

    def _value(self, ident, req, p: Peer, now, frame, source=None):
        """The value of a reply (raises LFAError for an error reply)."""
        if req.op == "wait_until":
            session = req.args.get("session") if isinstance(req.args, dict) else None
            if session is not None and not isinstance(session, str):
                raise LFAError("WrongType", "args.session: the session's id (a string)", "args")
            value = self.device.wait_until(ident, req.id, req.value, req.v, session=session)
            if value is None:
                self._watch(ident, source)
            return _WAITING if value is None else value
        value = self.device.handle(req, now, peer=ident, digest=digest(frame))
        if req.client is not None and req.client == self.device.lease_token:
            p.token = req.client  # it controls: no budget limits
        if req.op == "lease" and isinstance(value, dict) and "token" in value:
            p.token = value["token"]
        if req.op == "identify":
            value = dict(value, data_endpoint=self.data_bind)
            if not P.speaks_1_1(req.v):
                value = {k: v for k, v in value.items() if k != "versions"}
                value["protocol"] = req.v
        return value

    def _watch(self, ident: bytes, source) -> None:
        """Note the connection a waiting client's request came in on: when it closes, the
        client's waits go (:meth:`_serve_monitor`)."""
        try:
            fd = source.get(zmq.SRCFD) if source is not None else None
        except (zmq.ZMQError, AttributeError):
            fd = None
        if isinstance(fd, int) and fd >= 0:
            self._waiting.setdefault(fd, set()).add(ident)

    def _serve_monitor(self):
        """Connections closed: the waits of the clients they carried are dropped."""
        while True:
            try:
                ev = recv_monitor_message(self.monitor, zmq.NOBLOCK)
            except zmq.Again:
                return
            if ev["event"] == zmq.EVENT_DISCONNECTED:
                for ident in self._waiting.pop(ev["value"], ()):
                    self.device.forget_waits(ident)

    def _fetch(self, ident, req, p: Peer, now, frame):
        """``fetch`` spliced from the ring's frames; refused while this peer (or all peers) has too
        much fetched data it has not read off its socket."""
        mine = p.in_flight()
        total = sum(q.in_flight() for q in self.peers.values() if q.fetches)
        if mine > FETCH_PEER or total > FETCH_ALL:
            who = "this client" if mine > FETCH_PEER else "the clients"
            err = LFAError(
                "IsBusy", f"{(mine if mine > FETCH_PEER else total) / 2**20:.0f} MiB fetched by {who} "
                "is still waiting to be read; read the replies first", "args",
            )  # fmt: skip
            self._reply(ident, P.encode_reply(req.id, error=err))
            return
        try:
            frames = self.device.handle(req, now, peer=ident, digest=digest(frame))
            out = P.encode_blocks_reply(req.id, frames, v=req.v)
        except LFAError as exc:
            self._reply(ident, P.encode_reply(req.id, error=exc, v=req.v))
            return
        tracker = self._reply(ident, out, track=True)
        if tracker is not None and not tracker.done:
            p.fetches.append((tracker, len(out)))

    def _serve_requests(self, until: float):
        """Requests, until none is waiting or ``until`` (monotonic s) has come.  While the
        observers together are over their budget, at most :data:`THROTTLE_READS` requests are
        read per :data:`THROTTLE_SLICE`: a flood then waits in its senders' buffers instead of
        taking the core from the clock and the controller (whose request, fair-queued among at
        most one of each peer's, is among those read)."""
        while True:
            if self.observers.tokens < 0.0:
                now = time.monotonic()
                if now - self._slice[0] >= THROTTLE_SLICE:
                    self._slice = [now, 0]
                if self._slice[1] >= THROTTLE_READS:
                    self._resume = self._slice[0] + THROTTLE_SLICE
                    return
                self._slice[1] += 1
            try:
                frames = self.router.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                return
            self._handle(frames, time.monotonic())
            if time.monotonic() >= until:
                return

    # -- the clock ------------------------------------------------------------------------------
    def _produce(self):
        dev = self.device
        blk = dev.advance()  # never raises: a failure inside the step latches a fault
        frame = dev.ring[-1][1]
        if self.recorder and not self.recorder.error:
            self._record(blk)
        if self.secop:
            try:
                self.secop.after_block(blk, time.time())
            except Exception as exc:  # noqa: BLE001 - the clock goes on; the SECoP face reports it
                self._log(f"lfa-sim: the SECoP node failed on a block ({type(exc).__name__}: {exc})")
        self._reply_due_waits()
        self._publish_events()
        if self._drop_blocks > 0:  # an injected fault: the block is lost on the way (the ring has it)
            self._drop_blocks -= 1
            return
        try:
            self.pub.send_multipart([P.TOPIC_DATA, frame], zmq.NOBLOCK, copy=False)
        except zmq.Again:
            pass  # a slow subscriber loses it live; it can fetch it from the ring
        if self.o.verbose and dev.state != self._state:
            self._log(
                f"lfa-sim: state {self._state} -> {dev.state}" + (f" ({dev.fault})" if dev.fault else "")
            )
        self._state = dev.state

    def _step(self):
        """One block; whatever fails in it latches a fault and the server goes on serving."""
        try:
            self._produce()
        except Exception as exc:  # noqa: BLE001 - the server's loop never dies of its own step
            text = f"internal error in the instrument's step: {type(exc).__name__}: {exc}"[:300]
            self._log(f"lfa-sim: {text}; the fault is latched, serving goes on")
            if not self.device.fault:
                self.device.trip(text)

    def run(self):
        dev = self.device
        poller = zmq.Poller()
        poller.register(self.router, zmq.POLLIN)
        poller.register(self.monitor, zmq.POLLIN)
        if self.zap is not None:
            poller.register(self.zap, zmq.POLLIN)
        secop_registered: set = set()
        scale = None
        next_due = time.monotonic()
        behind_logged = -1e9
        keys_checked = time.monotonic()
        pace = (time.monotonic(), dev.engine.time, dev.session)  # for the real-time check
        while self.running:
            now = time.monotonic()
            if dev.pace != scale:  # a new pace (sim.time_scale, a lease taken or given up) applies now
                scale = dev.pace
                block_wall = dev.block_seconds / scale if scale != float("inf") else 0.0
                next_due = now
            wait = min(max(0.0, next_due - now), 0.05)  # lease and pace are checked every 50 ms at least
            secop_registered = self._register_secop(poller, secop_registered)
            ready = self._poll(poller, wait if block_wall else 0.0, now)
            self._guarded(self._serve_ready, ready, min(now + TURN_BUDGET, max(next_due, now + 0.001)))
            now = time.monotonic()
            self._guarded(self._serve_secop, ready, now)
            if dev.computer:
                self._guarded(self._computer_faults)
                now = time.monotonic()
            dev.check_lease(now)
            if now >= next_due:
                self._step()
                next_due = max(next_due + block_wall, now - 5 * block_wall)
            if now - pace[0] > 5.0:  # over 5 s: did instrument time keep the pace asked for?
                if block_wall and dev.session == pace[2] and scale == dev.pace:
                    got = (dev.engine.time - pace[1]) / (now - pace[0])
                    if got < 0.8 * scale and now - behind_logged > 30.0:
                        self._log(
                            f"lfa-sim: cannot keep {scale:g}x real time with this scene: it runs at "
                            f"{got:.3g}x (the integration's tolerance or the DAQ's rate may be too high)"
                        )
                        behind_logged = now
                pace = (now, dev.engine.time, dev.session)
            if now - keys_checked > 2.0:
                self._reload_keys()
                if self._trim:
                    self._trim(0)
                keys_checked = now
        self.close()

    def _computer_faults(self):
        """The computer's faults injected (``do inject``), as the server would suffer them."""
        dev = self.device
        while dev.computer:
            f = dev.computer.pop(0)
            kind = f["kind"]
            self._log(f"lfa-sim: injected fault: {kind} (size {f['size']:g})")
            if kind == "dropped_blocks":
                self._drop_blocks += int(f["size"])
            elif kind == "server_stall":
                time.sleep(f["size"])  # nothing answered, nothing published: a stalled server
            elif kind in ("drop_connections", "restart"):
                if kind == "restart":
                    dev.restart()
                    self._snapshot = dev.snapshot()
                self._drop_connections()

    def _drop_connections(self):
        """Every connection dropped: the endpoints unbound (libzmq closes the connections accepted
        through them) and bound again; clients reconnect by themselves, their requests in flight
        lost (a driver retries them)."""
        for sock, endpoint in ((self.router, self.o.bind), (self.pub, self.data_bind)):
            bound = sock.getsockopt_string(zmq.LAST_ENDPOINT) or endpoint
            try:
                sock.unbind(bound)
            except zmq.ZMQError:
                pass
            for attempt in range(200):  # libzmq closes the listener in its own thread: bind once it has
                try:
                    sock.bind(endpoint)
                    break
                except zmq.ZMQError:
                    if attempt == 199:
                        raise
                    time.sleep(0.01)

    def _guarded(self, serve, *args):
        """Serve, and survive what fails in it (a system out of file descriptors, a bug): the
        server's log says what, at most every 10 s, and the loop goes on."""
        try:
            serve(*args)
        except Exception as exc:  # noqa: BLE001 - the server's loop never dies of its clients
            now = time.monotonic()
            if now - self._failed_logged > 10.0:
                self._log(f"lfa-sim: serving failed ({type(exc).__name__}: {exc}); serving goes on")
                self._failed_logged = now
            time.sleep(0.001)  # a failure that repeats does not spin the core

    def _serve_ready(self, ready: dict, until: float):
        """The ZeroMQ sockets the poller found ready: handshakes, closed connections, requests
        (until ``until``, monotonic s)."""
        if self.zap is not None and self.zap in ready:
            self._serve_zap()
        if self.monitor in ready:
            self._serve_monitor()
        if self.router in ready:
            self._serve_requests(until)

    def _poll(self, poller, wait: float, now: float) -> dict:
        """The sockets ready within ``wait`` s; while throttled, the command socket is not asked."""
        if now < self._resume:  # throttled: the requests wait, the clock does not
            time.sleep(min(self._resume - now, wait))
            ready = dict(poller.poll(0))
            ready.pop(self.router, None)
            return ready
        return dict(poller.poll(int(wait * 1000)))

    def _serve_secop(self, ready: dict, now: float):
        if self.secop:
            if ready or self.secop.pending():
                self.secop.serve(ready, now, time.time())
            self.secop.tick(now)

    def _register_secop(self, poller, registered: set) -> set:
        """The SECoP shell's sockets in the poller: new connections in, closed ones out."""
        if not self.secop:
            return registered
        now = set(self.secop.sockets())
        for s in registered - now:
            try:
                poller.unregister(s)
            except KeyError:
                pass
        for s in now - registered:
            poller.register(s, zmq.POLLIN)
        return now

    def close(self):
        if self.secop:
            self.secop.close()
        if self.recorder:
            self.recorder.close()
            if self.recorder.error:
                self._log(f"lfa-sim: {self.recorder.error}")
        self._close_sockets()

    def _close_sockets(self):
        monitor = getattr(self, "monitor", None)
        if monitor is not None:
            self.router.disable_monitor()
            monitor.close(linger=0)
        for s in (self.router, self.pub):
            s.close(linger=100)
        if self.zap is not None:
            self.zap.close(linger=0)
        if self.auth:
            self.auth.stop()
        self.ctx.term()


def _return_freed_memory():
    """Large frames (a flood of fetch replies) are allocated by libzmq: have the C allocator map
    those over 1 MiB singly, so that their memory goes back to the system once sent, instead of
    staying in a fragmented heap (glibc; elsewhere nothing is done).  Requests are at most
    16 KiB (``ZMQ_MAXMSGSIZE``); a lower threshold (8 KiB) also mapped every block's arrays and
    cost a fifth more CPU and round-trip time (bench interface, 60 s side by side: 6.3% of a core,
    p50 0.75 / p99 2.41 ms against 5.1%, 0.64 / 2.18 ms)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD: 1 MiB
        return libc.malloc_trim
    except (OSError, AttributeError):
        return None


def _loading_notice() -> str:
    from ... import cache

    ticks = os.path.join(os.path.dirname(cache.__file__), "engine", "ticks.py")
    if cache.is_compiled(ticks, "ticks"):
        return "lfa-sim: loading the instrument"
    return "lfa-sim: compiling the instrument's tick loop (first run on this machine only, about 10-40 s)"


def serve(options: ServeOptions | None = None, **kw):
    srv = Server(options, **kw)

    def stop(*_):
        srv.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a file-size limit is an error to report, not a kill
    # what is loaded now (numba, numpy, the scene) lives as long as the server: out of the cyclic
    # collector's way, whose full passes over it would otherwise stall the loop for tens of ms
    gc.collect()
    gc.freeze()
    o = srv.o
    rec = (
        f", recording to {o.record} (SWMR: if this server is killed, non-SWMR readers need "
        f"`h5clear -s {o.record}`)"
        if o.record
        else ""
    )
    srv._log(
        f"lfa-sim serving {o.scene} on {srv.bind} (data on {srv.data_bind}), speed "
        f"{'max' if o.speed == float('inf') else f'{o.speed:g}x'}{rec}"
        + (f", SECoP on {srv.secop.address}" if srv.secop else "")
        + "; Ctrl-C stops"
    )
    srv.run()
    if o.record:
        srv._log(f"lfa-sim: stopped; {o.record} is closed")


#: with the admission's names that lfa_sim.server held before they had a module of their own
#: (that old path is kept until 0.3, as this module)
__all__ = [
    "Server", "ServeOptions", "serve", "make_keys", "is_loopback", "data_endpoint_for",
    "FLOOD_MESSAGES", "REFUSE_AFTER_MANY_FRAMES", "KEY_NAME", "ZAP_ENDPOINT", "PEERS",
]  # fmt: skip
