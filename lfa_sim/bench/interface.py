"""``lfa-sim bench interface``: the served instrument under load."""

from __future__ import annotations

import os
import time

import numpy as np


def interface(seconds=600.0, scene_name="fig6", progress=print):
    """The served instrument under load, at real time: ``seconds`` of streaming.

    Three subscribers that keep up and one throttled to a third of the block
    rate; a client pinging the command socket meanwhile.  Reports the round
    trip's percentiles, every subscriber's gap count from the sequence numbers
    (checked against the blocks it did receive), and the server's CPU use.
    """
    import multiprocessing
    import subprocess
    import sys

    from lfa_driver import LFA, LFAError

    from .machine import free_port

    p1, p2 = free_port(), free_port()
    cmd = [sys.executable, "-m", "lfa_sim.cli", "serve", scene_name, "--bind", f"tcp://127.0.0.1:{p1}"]
    cmd += ["--data-bind", f"tcp://127.0.0.1:{p2}", "--speed", "realtime"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    endpoint = f"tcp://127.0.0.1:{p1}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with LFA(endpoint, timeout=1.0, retries=0) as lfa:
                    info = lfa.identify()
                break
            except LFAError:  # not serving yet (NoServer is one)
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

        def cpu_seconds():
            with open(f"/proc/{proc.pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

        # subscribers in their own processes: in threads they would share the GIL with the
        # pinging client and inflate the round trips this measures
        ctx_mp = multiprocessing.get_context("spawn")
        stop = ctx_mp.Event()
        queue = ctx_mp.Queue()
        results = {}

        block_wall = 0.1
        jobs = [(f"subscriber {i + 1}", 0.0) for i in range(3)] + [("throttled", 3 * block_wall)]
        threads = [
            ctx_mp.Process(target=_subscriber, args=(name, delay, info["data_endpoint"], stop, queue))
            for name, delay in jobs
        ]
        cpu0 = cpu_seconds()
        t0 = time.monotonic()
        for th in threads:
            th.start()
        rtts = []
        with LFA(endpoint, timeout=5.0) as lfa:
            with lfa.control():
                lfa.do("home_stage")
                lfa.approach(normal_force=7.2e-3, timeout=120)
                lfa.set_drive_speed(10e-6)  # stick-slip, and 10 minutes stay within the 10 mm travel
                lfa.start()
                next_report = t0 + 60
                while time.monotonic() - t0 < seconds:
                    t = time.perf_counter()
                    lfa.request("ping")
                    rtts.append(time.perf_counter() - t)
                    time.sleep(0.01)
                    if time.monotonic() > next_report:
                        progress(f"  {time.monotonic() - t0:.0f} s streamed")
                        next_report += 60
                state = lfa.read("state")
                if state != "sliding":
                    raise RuntimeError(
                        f"the instrument left sliding during the bench: {state}, {lfa.read('fault')}"
                    )
                lfa.stop()
        wall = time.monotonic() - t0
        cpu = cpu_seconds() - cpu0
        stop.set()
        for _ in threads:
            name, res = queue.get(timeout=60)
            results[name] = res
        for th in threads:
            th.join(10)
    finally:
        proc.terminate()
        proc.wait(10)
    r = np.array(rtts) * 1e3
    return {
        "seconds": wall,
        "round_trip_ms": {
            "p50": float(np.percentile(r, 50)),
            "p99": float(np.percentile(r, 99)),
            "n": int(r.size),
        },
        "subscribers": results,
        "server_cpu_fraction": cpu / wall,
    }


def _subscriber(name, delay, endpoint, stop, queue):
    """One subscriber of the interface bench (a process of its own): counts its gaps."""
    import lfa_protocol as P
    import zmq

    sub = zmq.Context.instance().socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
    sub.connect(endpoint)
    seqs = []
    while not stop.is_set():
        if not sub.poll(200):
            continue
        seqs.append(P.decode_block(sub.recv_multipart()[1])["seq"])
        if delay:
            time.sleep(delay)
    sub.close(linger=0)
    s = np.array(seqs)
    gaps = int(np.sum(np.diff(s) - 1)) if s.size > 1 else 0
    span = int(s[-1] - s[0] + 1) if s.size else 0
    queue.put(
        (name, {"received": int(s.size), "gaps": gaps, "span": span, "consistent": span == s.size + gaps})
    )


__all__ = ["interface"]
