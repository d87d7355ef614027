"""``lfa-sim bench abuse``: the served instrument under attack, one attack at a time.

A server runs fig6 at real time, with its SECoP node.  A well-behaved *bystander* holds the control
lease, slides at 10 um/s, pings the command socket every 10 ms and subscribes to
the data.  Then each attack runs for ``seconds`` from eight attacker processes at
full rate (as fast as the server takes their frames).  Each row says what was
sent, whether the server is alive and still sliding for its controller, the
server's resident memory before and after, and the bystander's command round
trip (p50, p99) and missed blocks during the attack.

Attackers are usually on other machines.  Here they share one host, so where the
processes run decides what is measured.  ``placement="split"`` (the default on
two or more cores) keeps the attackers on the last core and the server and the
bystander on the others, as if the attackers were elsewhere; ``"shared"`` lets
every process run anywhere, the attackers at the lowest priority.  A last row
measures the host alone under the same placement: a trivial ZeroMQ echo (no
lfa-sim) pinged every 10 ms while eight processes spin, the floor under the
bystander's numbers.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time

import numpy as np

from .machine import free_port, wait_ready

ATTACKS = {
    "garbage frames": "random bytes, 1-200 long",
    "heavy frames": "valid-looking 64 KiB requests, slow to unpack",
    "oversized frames": "frames over the size limit (each drops the peer, which reconnects)",
    "many-frame messages": "messages of 300 frames, each just under the size limit",
    "fetch, never read": "fetches of 100 blocks whose replies are never read",
    "fetch the ring": "fetches of 100 blocks, read",
    "lease races": "lease acquire, renew and release with made-up tokens",
    "connect and close": "a new connection for every request",
    "SECoP line flood": "64 KiB writes of 'activate' and 'ping' lines to the SECoP node, the replies read",
    "SECoP connections": "SECoP connections opened and held idle, as many as are taken",
    "wait table": "wait_until far ahead, 16 per connection, a new connection every 16",
    "a bad message now and then": "one message of 3 frames every 1.5 s per attacker, then a ping",
}


def _rss(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def _heavy_frame() -> bytes:
    import lfa_protocol as P
    import msgpack

    inner = {f"k{i}": [i, -i, float(i)] for i in range(200)}
    frame = msgpack.packb({"v": P.VERSION, "id": 1, "op": "ping", "args": {f"a{j}": inner for j in range(4)}})
    return frame[: P.MAX_MESSAGE - 16] if len(frame) > P.MAX_MESSAGE else frame


class _Attack:
    """One attacker's socket and its frames; ``send(n)`` sends the n-th message of ``kind``."""

    def __init__(self, kind: str, endpoint: str, secop_port: int | None = None):
        import lfa_protocol as P
        import zmq

        self.P, self.zmq = P, zmq
        self.kind, self.endpoint, self.secop_port = kind, endpoint, secop_port
        self.held: list = []  # SECoP connections held open
        self.rng = np.random.default_rng(os.getpid())
        self.s = self.sock()
        if kind == "fetch, never read":
            self.s.setsockopt(zmq.RCVHWM, 1)
        self.heavy = _heavy_frame()
        self.big = b"\x00" * (P.MAX_MESSAGE + 4096)
        self.part = b"\x01" * (P.MAX_MESSAGE - 64)  # each frame just under the size check
        self.seq = None

    def sock(self):
        s = self.zmq.Context.instance().socket(self.zmq.DEALER)
        s.setsockopt(self.zmq.LINGER, 0)
        s.setsockopt(self.zmq.SNDHWM, 20)
        s.connect(self.endpoint)
        return s

    def reconnect(self):
        self.s.close(linger=0)
        self.s = self.sock()

    def request(self, n, op, **kw):
        self.s.send(self.P.encode_request(self.P.Request(id=n, op=op, **kw)), self.zmq.NOBLOCK)

    def send(self, n: int):
        kind, s, NB = self.kind, self.s, self.zmq.NOBLOCK
        if kind == "garbage frames":
            s.send(self.rng.bytes(int(self.rng.integers(1, 200))), NB)
        elif kind == "heavy frames":
            s.send(self.heavy, NB)
        elif kind == "oversized frames":
            s.send(self.big, NB)
            time.sleep(0.01)
            self.reconnect()
        elif kind == "many-frame messages":
            s.send_multipart([self.part] * 300, NB)
        elif kind in ("fetch, never read", "fetch the ring"):
            self.fetch(n)
        elif kind == "lease races":
            self.request(n, "lease", value=("acquire", "renew", "release")[n % 3], client=f"t{n}")
        elif kind == "connect and close":
            self.request(n, "ping")
            s.poll(100)
            self.reconnect()
        elif kind.startswith("SECoP"):
            self.secop(n)
        elif kind == "wait table":
            if n % 16 == 0:
                self.reconnect()
            self.request(n, "wait_until", value=1e8)
        elif kind == "a bad message now and then":
            s.send_multipart([b"\x01" * 100] * 3, NB)
            time.sleep(1.5)
            self.reconnect()
            self.request(n, "ping")

    def secop(self, n: int):
        import socket

        if self.kind == "SECoP connections":
            try:
                self.held.append(socket.create_connection(("127.0.0.1", self.secop_port), timeout=1))
            except OSError:
                pass
            time.sleep(0.05)
            return
        if not self.held:
            c = socket.create_connection(("127.0.0.1", self.secop_port), timeout=1)
            c.setblocking(False)
            self.held.append(c)
            self.chunk = (b"activate\n" + b"ping x\n") * (65536 // 16)
        c = self.held[0]
        try:
            c.send(self.chunk)
        except (BlockingIOError, InterruptedError):
            time.sleep(0.001)
        except OSError:
            self.held = []  # closed by the node: open another
        try:
            while c.recv(1 << 20):
                pass
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self.held = []

    def fetch(self, n: int):
        if self.seq is None:
            self.s.send(self.P.encode_request(self.P.Request(id=0, op="status")))
            if self.s.poll(5000):
                self.seq = self.P.decode_reply(self.s.recv())["value"]["seq"]
            return
        a = max(0, self.seq - 500)
        self.request(n, "fetch", args={"from_seq": a, "to_seq": a + 99})


def _place(cpus):
    """Run this process (and the threads it starts from now on) on ``cpus`` (None: anywhere)."""
    if cpus:
        os.sched_setaffinity(0, cpus)


def _lowest_priority():
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(19)


def placements(placement: str) -> tuple[set | None, set | None]:
    """The cores of (the server and the bystander, the attackers) for ``placement``."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this system: everything shares
        return None, None
    if placement == "split" and len(cpus) >= 2:
        return set(cpus[:-1]), {cpus[-1]}
    return None, None


def _attacker(kind: str, endpoint: str, go, stop, ready, counter, cpus=None, secop_port=None):
    """One attacker process: sends ``kind`` as fast as the server takes it, until ``stop``.

    It runs in the scheduler's idle class (or at the lowest priority): on a machine of two
    cores, eight busy attackers would otherwise take the cores from the server and the
    bystander alike, and the bench would measure the operating system's scheduler rather than
    the server (attackers are usually on other machines)."""
    import zmq

    _place(cpus)
    _lowest_priority()
    parent = os.getppid()
    a = _Attack(kind, endpoint, secop_port)
    ready.release()  # set up (its imports, its core, its priority): the attack starts on ``go``
    go.wait()
    n = 0
    stuck = None  # since when the socket has had no connection to send on
    while not stop.is_set() and os.getppid() == parent:  # an orphan stops
        try:
            a.send(n)
            n += 1
            stuck = None
        except zmq.Again:
            time.sleep(0.0005)
            if kind == "many-frame messages":
                # the server refuses this address's connections for a while after such a
                # message, and a refused socket gives up: a determined attacker opens another
                # every 100 ms (libzmq's own reconnection interval)
                now = time.monotonic()
                stuck = stuck or now
                if now - stuck >= 0.1:
                    a.reconnect()
                    stuck = None
        if kind != "fetch, never read":
            while a.s.poll(0):
                a.s.recv_multipart()
    with counter.get_lock():
        counter.value += n
    a.s.close(linger=0)
    for c in a.held:
        c.close()


def _bystander(endpoint: str, stop, out, cpus=None):
    """The well-behaved controller: slides, pings every 10 ms, counts the blocks it receives."""
    _place(cpus)
    import gc
    import threading

    import lfa_protocol as P
    import zmq
    from lfa_driver import LFA

    pings, seqs = [], []
    gc.freeze()  # its imports out of the collector's way: the pauses measured are the server's
    with LFA(endpoint, timeout=10) as lfa:
        data = lfa.identify()["data_endpoint"]
        sub = zmq.Context.instance().socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
        sub.connect(data)
        done = threading.Event()

        def listen():
            while not done.is_set():
                if sub.poll(100):
                    seqs.append((time.monotonic(), P.decode_block(sub.recv_multipart()[1])["seq"]))

        t = threading.Thread(target=listen)
        t.start()
        with lfa.control():
            lfa.do("home_stage")
            lfa.approach(normal_force=7.2e-3)
            lfa.set_drive_speed(10e-6)
            lfa.start()
            out.put(("ready", None))
            while not stop.is_set():
                tick = time.perf_counter()
                lfa.request("ping")
                pings.append((time.monotonic(), time.perf_counter() - tick))
                time.sleep(0.01)
            state = lfa.read("state")
            lfa.stop()
        done.set()
        t.join()
        sub.close(linger=0)
    out.put(("result", {"pings": pings, "seqs": seqs, "state": state}))


def _spinner(stop, ready, cpus=None):
    """A busy process that sends nothing: the load of an attacker without its traffic."""
    _place(cpus)
    _lowest_priority()
    ready.release()
    parent = os.getppid()
    x = 0
    while not stop.is_set() and os.getppid() == parent:
        for _ in range(100000):
            x += 1


def _echo(endpoint: str, cpus=None):
    import zmq

    _place(cpus)
    s = zmq.Context.instance().socket(zmq.ROUTER)
    s.bind(endpoint)
    parent = os.getppid()
    while os.getppid() == parent:
        if s.poll(500):
            s.send_multipart(s.recv_multipart())


def echo_floor(seconds: float, spinners: int, placement: str = "split") -> dict:
    """The host alone: a trivial ZeroMQ echo's round trip (pinged every 10 ms) while ``spinners``
    processes spin at the lowest priority, placed as the attackers are."""
    import zmq

    mine, theirs = placements(placement)
    ctx = multiprocessing.get_context("spawn")
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    echo = ctx.Process(target=_echo, args=(endpoint, mine), daemon=True)
    echo.start()
    stop, ready = ctx.Event(), ctx.Semaphore(0)
    procs = [ctx.Process(target=_spinner, args=(stop, ready, theirs), daemon=True) for _ in range(spinners)]
    old = os.sched_getaffinity(0) if mine else None
    try:
        _place(mine)
        c = zmq.Context().socket(zmq.DEALER)
        c.setsockopt(zmq.LINGER, 0)
        c.connect(endpoint)
        c.send(b"x")
        if not c.poll(30000):
            raise RuntimeError("the echo process did not answer")
        c.recv()
        for p in procs:
            p.start()
        _await(ready, spinners)
        time.sleep(0.5)
        rtt = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            tick = time.perf_counter()
            c.send(b"x")
            if c.poll(5000):
                c.recv()
            rtt.append(time.perf_counter() - tick)
            time.sleep(0.01)
        c.close(linger=0)
    finally:
        stop.set()
        for p in procs:
            p.join(10)
        echo.terminate()
        echo.join(10)
        if old:
            os.sched_setaffinity(0, old)
    r = np.array(rtt) * 1e3
    return {
        "pings": int(r.size),
        "p50_ms": float(np.percentile(r, 50)),
        "p99_ms": float(np.percentile(r, 99)),
    }


def abuse(
    seconds: float = 10.0, attackers: int = 8, progress=print, placement: str = "split", only=None
) -> dict:
    """Every attack of :data:`ATTACKS` (or those named in ``only``) against a served fig6."""
    if placement not in ("split", "shared"):
        raise ValueError(f"placement: {placement!r}; expected 'split' or 'shared'")
    for name in only or ():
        if name not in ATTACKS:
            raise ValueError(f"attack: {name!r}; expected one of {', '.join(ATTACKS)}")
    mine, theirs = placements(placement)
    p1, p2, ps = free_port(), free_port(), free_port()
    endpoint = f"tcp://127.0.0.1:{p1}"
    cmd = [sys.executable, "-m", "lfa_sim.cli", "serve", "fig6", "--bind", endpoint,
           "--data-bind", f"tcp://127.0.0.1:{p2}", "--speed", "realtime",
           "--secop", f"127.0.0.1:{ps}"]  # fmt: skip
    server = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=(lambda: _place(mine)) if mine else None,
    )
    ctx = multiprocessing.get_context("spawn")
    rows = []
    try:
        wait_ready(endpoint, server)
        _fill_ring(endpoint)
        stop_by, out = ctx.Event(), ctx.Queue()
        by = ctx.Process(target=_bystander, args=(endpoint, stop_by, out, mine), daemon=True)
        by.start()
        assert out.get(timeout=120)[0] == "ready"
        time.sleep(2.0)
        windows = [("none (baseline)", time.monotonic(), None, 0)]
        rss = {"none (baseline)": (_rss(server.pid), None)}
        time.sleep(seconds)
        windows[0] = (*windows[0][:2], time.monotonic(), 0)
        rss["none (baseline)"] = (rss["none (baseline)"][0], _rss(server.pid))
        for kind in [k for k in ATTACKS if not only or k in only]:
            progress(f"  attack: {kind} ...")
            before = _rss(server.pid)
            go, stop, ready, counter = ctx.Event(), ctx.Event(), ctx.Semaphore(0), ctx.Value("q", 0)
            procs = [
                ctx.Process(target=_attacker, args=(kind, endpoint, go, stop, ready, counter, theirs, ps))
                for _ in range(attackers)
            ]
            for p in procs:
                p.start()
            _await(ready, attackers)  # started, imported and placed: only the attack is measured
            t0 = time.monotonic()
            go.set()
            time.sleep(seconds)
            peak = _rss(server.pid)
            stop.set()
            for p in procs:
                p.join(30)
            t1 = time.monotonic()
            time.sleep(1.0)  # what the attack left queued drains
            windows.append((kind, t0, t1, counter.value))
            rss[kind] = (before, max(peak, _rss(server.pid)))
        stop_by.set()
        kind, res = out.get(timeout=60)
        by.join(30)
        alive = server.poll() is None
        pings = np.array(res["pings"])
        seqs = np.array(res["seqs"])
        for kind, t0, t1, sent in windows:
            w = pings[(pings[:, 0] >= t0) & (pings[:, 0] <= t1)][:, 1] * 1e3 if pings.size else np.zeros(0)
            s = seqs[(seqs[:, 0] >= t0) & (seqs[:, 0] <= t1)][:, 1] if seqs.size else np.zeros(0)
            missed = int(np.sum(np.diff(s) - 1)) if s.size > 1 else 0
            expected = int(round((t1 - t0) / 0.1))
            rows.append(
                {
                    "attack": kind,
                    "what": ATTACKS.get(kind, "the bystander alone"),
                    "sent": int(sent),
                    "server_alive": alive,
                    "rss_before_MB": rss[kind][0] / 2**20,
                    "rss_after_MB": rss[kind][1] / 2**20,
                    "rss_growth_MB": (rss[kind][1] - rss[kind][0]) / 2**20,
                    "bystander_p50_ms": float(np.percentile(w, 50)) if w.size else None,
                    "bystander_p99_ms": float(np.percentile(w, 99)) if w.size else None,
                    "bystander_pings": int(w.size),
                    "blocks_received": int(s.size),
                    "blocks_published": expected,
                    "blocks_missed": missed,
                }
            )
        server.terminate()
        server.wait(10)
        progress("  the host alone: a trivial echo while eight processes spin ...")
        floor = echo_floor(seconds, attackers, placement)
        return {
            "seconds_per_attack": seconds,
            "attackers": attackers,
            "placement": placement,
            "cores": {
                "server_and_bystander": sorted(mine) if mine else "any",
                "attackers": sorted(theirs) if theirs else "any",
            },
            "echo_floor": floor,
            "rows": rows,
            "server_alive": alive,
            "bystander_still_sliding": res["state"] == "sliding",
        }
    finally:
        if server.poll() is None:
            server.terminate()
            server.wait(10)


def _await(ready, n: int, timeout: float = 120.0):
    """Until ``n`` processes have released ``ready``."""
    for _ in range(n):
        if not ready.acquire(timeout=timeout):
            raise RuntimeError("an attacker process did not start")


def _fill_ring(endpoint: str):
    """Run 70 s of instrument time at 20x, so that the ring of 600 blocks is full before the
    memory is measured (at real time it would fill during the first attacks)."""
    from lfa_driver import LFA

    with LFA(endpoint, timeout=10) as lfa, lfa.control():
        lfa.do("sim.time_scale", factor=20)
        t0 = lfa.status()["time"]
        while lfa.status()["time"] - t0 < 70.0:
            time.sleep(0.2)
        lfa.do("sim.time_scale", factor=1)


__all__ = ["abuse", "echo_floor", "placements", "ATTACKS"]
