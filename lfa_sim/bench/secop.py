"""``lfa-sim bench secop``: what the SECoP node sends its clients, and what they cost the instrument.

* at real time: the update lines a second one activated client receives;
* at ``--speed max`` (an lfa-zmq controller holds the lease and slides, so the instrument runs as
  fast as it can): the lines a second one client receives, and the instrument's real-time factor
  with three activated clients against none, measured in turn over several rounds.
"""

from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import threading
import time

from .machine import free_port, wait_ready


class Counter:
    """An activated SECoP client that reads and counts lines on a thread of its own."""

    def __init__(self, port: int):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.sock.sendall(b"activate\n")
        self.lines = 0
        self.dropped = False  # the node closed the connection
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        buf = b""
        self.sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                data = self.sock.recv(1 << 16)
            except TimeoutError:
                continue
            if not data:
                self.dropped = True
                return
            buf += data
            *done, buf = buf.split(b"\n")
            self.lines += len(done)

    def count_over(self, seconds: float) -> float:
        """Lines a second received over ``seconds``."""
        n0, t0 = self.lines, time.monotonic()
        time.sleep(seconds)
        return (self.lines - n0) / (time.monotonic() - t0)

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def _serve(speed: str):
    p1, p2, ps = free_port(), free_port(), free_port()
    cmd = [sys.executable, "-m", "lfa_sim.cli", "serve", "fig6", "--bind", f"tcp://127.0.0.1:{p1}"]
    cmd += ["--data-bind", f"tcp://127.0.0.1:{p2}", "--speed", speed, "--secop", f"127.0.0.1:{ps}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return proc, f"tcp://127.0.0.1:{p1}", ps


def _rate(lfa, seconds: float) -> float:
    """Instrument seconds per wall second over ``seconds``."""
    t0, w0 = float(lfa.status()["time"]), time.monotonic()
    time.sleep(seconds)
    return (float(lfa.status()["time"]) - t0) / (time.monotonic() - w0)


def secop_bench(seconds: float = 8.0, rounds: int = 3, clients: int = 3, progress=print) -> dict:
    from lfa_driver import LFA

    out: dict = {"seconds": seconds, "rounds": rounds, "clients": clients}
    # real time: one activated client, the tip sliding
    proc, endpoint, port = _serve("realtime")
    try:
        wait_ready(endpoint, proc)
        with LFA(endpoint, timeout=5.0) as lfa, lfa.control():
            lfa.approach(normal_force=7.2e-3)
            lfa.set_drive_speed(10e-6)
            lfa.start()
            c = Counter(port)
            time.sleep(1.0)  # past the initial updates
            out["lines_per_s_realtime"] = c.count_over(seconds)
            c.close()
        progress(f"  real time: {out['lines_per_s_realtime']:.0f} lines/s to one client")
    finally:
        proc.terminate()
        proc.wait(10)
    # as fast as it runs: none against three activated clients, in turn
    proc, endpoint, port = _serve("max")
    try:
        wait_ready(endpoint, proc)
        with LFA(endpoint, timeout=5.0) as lfa, lfa.control():
            none, three, one, dropped = [], [], [], 0
            for r in range(rounds):
                lfa.do("home_stage")
                lfa.approach(normal_force=7.2e-3)
                lfa.set_drive_speed(1e-6)  # at a few hundred times real time, 10 mm of travel last
                lfa.start()
                none.append(_rate(lfa, seconds))
                cs = [Counter(port) for _ in range(clients)]
                time.sleep(0.5)
                three.append(_rate(lfa, seconds))
                one.append(cs[0].count_over(1.0))
                dropped += sum(c.dropped for c in cs)
                for c in cs:
                    c.close()
                lfa.retract()
                progress(
                    f"  round {r + 1}: {none[-1]:.0f}x real time with no SECoP client, {three[-1]:.0f}x "
                    f"with {clients}; {one[-1]:.0f} lines/s to each"
                )
        out["realtime_factor_none"] = none
        out["realtime_factor_clients"] = three
        out["lines_per_s_max"] = statistics.median(one)
        ratios = [b / a for a, b in zip(none, three)]
        out["ratio_median"] = statistics.median(ratios)
        out["ratio_range"] = [min(ratios), max(ratios)]
        out["clients_dropped"] = dropped
    finally:
        proc.terminate()
        proc.wait(10)
    return out


__all__ = ["secop_bench"]
