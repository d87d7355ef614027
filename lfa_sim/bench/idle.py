"""``lfa-sim bench idle``: what an idle served instrument costs, at --speed max and at real time."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from .machine import free_port


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def idle(seconds: float = 10.0, progress=print) -> dict:
    """Serve fig6 with nobody connected, at each pace, and measure the server's CPU time over
    ``seconds`` of wall time (after it is ready); also how far instrument time went meanwhile."""
    from lfa_driver import LFA

    out = {}
    for speed in ("max", "realtime"):
        p1, p2 = free_port(), free_port()
        endpoint = f"tcp://127.0.0.1:{p1}"
        cmd = [sys.executable, "-m", "lfa_sim.cli", "serve", "fig6", "--bind", endpoint,
               "--data-bind", f"tcp://127.0.0.1:{p2}", "--speed", speed]  # fmt: skip
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            progress(f"  idle at --speed {speed} ...")
            with LFA(endpoint, timeout=120) as lfa:
                lfa.identify()
                t0 = lfa.status()["time"]
            c0, w0 = _cpu_seconds(proc.pid), time.monotonic()
            time.sleep(seconds)
            c1, w1 = _cpu_seconds(proc.pid), time.monotonic()
            with LFA(endpoint, timeout=10) as lfa:
                t1 = lfa.status()["time"]
            out[speed] = {
                "cpu_fraction_of_a_core": (c1 - c0) / (w1 - w0),
                "instrument_seconds_per_wall_second": (t1 - t0) / (w1 - w0),
            }
        finally:
            proc.terminate()
            proc.wait(10)
    return {"seconds": seconds, "paces": out}


__all__ = ["idle"]
