"""``lfa-sim bench cold-start``: each entry point on an empty kernel cache, then on the warm one.

Each entry runs as a fresh process with ``NUMBA_CACHE_DIR`` pointed at an empty temporary
folder (so nothing compiled before is found), then again with the folder it filled:

* ``serve fig6``: from the process's start until it answers ``identify`` on its command socket;
* ``run fig6 --duration 2``: the whole command (the instrument, 2 s of instrument time);
* ``simulate``: the whole command (the default scene, 20 s of Eq. (26)).

The times are wall times of one run each on the machine as it is: a compile is single-threaded
and takes what the machine gives it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from .machine import free_port

ENTRIES = {
    "serve": "serve fig6, until it answers identify",
    "run": "run fig6 --duration 2",
    "simulate": "simulate (the default scene, 20 s)",
}


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "lfa_sim.cli", *args]


def _serve(env: dict, deadline: float) -> float:
    from lfa_driver import LFA, LFAError

    p1, p2 = free_port(), free_port()
    endpoint = f"tcp://127.0.0.1:{p1}"
    tick = time.monotonic()
    proc = subprocess.Popen(
        _cli("serve", "fig6", "--bind", endpoint, "--data-bind", f"tcp://127.0.0.1:{p2}"),
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"lfa-sim serve stopped with status {proc.returncode} before answering")
            try:
                with LFA(endpoint, timeout=0.5, retries=0) as lfa:
                    lfa.identify()
                return time.monotonic() - tick
            except LFAError:
                if time.monotonic() - tick > deadline:
                    raise RuntimeError(f"lfa-sim serve did not answer within {deadline:g} s") from None
                time.sleep(0.05)
    finally:
        proc.terminate()
        proc.wait(30)


def _command(args: list[str], env: dict) -> float:
    tick = time.monotonic()
    r = subprocess.run(_cli(*args), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"lfa-sim {' '.join(args)} failed: {r.stderr.strip()[-500:]}")
    return time.monotonic() - tick


def cold_start(entries=tuple(ENTRIES), progress=print, deadline: float = 600.0) -> dict:
    """``{entry: {"cold_s", "warm_s"}}`` for each of ``entries`` (names of :data:`ENTRIES`)."""
    rows = {}
    for name in entries:
        if name not in ENTRIES:
            raise ValueError(f"entry: {name!r}; expected one of {', '.join(ENTRIES)}")
        with tempfile.TemporaryDirectory(prefix="lfa-sim-cold-") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            times = []
            for which in ("cold", "warm"):
                progress(f"  {name}, {which} cache ...")
                if name == "serve":
                    times.append(_serve(env, deadline))
                elif name == "run":
                    times.append(_command(["run", "fig6", "--duration", "2"], env))
                else:
                    times.append(_command(["simulate"], env))
        rows[name] = {"what": ENTRIES[name], "cold_s": times[0], "warm_s": times[1]}
    return {"entries": rows}


__all__ = ["cold_start", "ENTRIES"]
