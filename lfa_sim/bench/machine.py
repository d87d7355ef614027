"""What a benchmark ran on: the versions that set its speed, and the machine."""

from __future__ import annotations

import os
import platform
import sys


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict:
    """``python``, ``numpy``, ``numba``, ``llvmlite``, ``scipy``, ``lfa_sim`` versions, and the
    machine: CPU model, the cores this process may use, the OS, the load average at the start."""
    from importlib.metadata import version

    import numpy
    import scipy

    from .. import __version__

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    return {
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": version("numba"),
        "llvmlite": version("llvmlite"),
        "scipy": scipy.__version__,
        "lfa_sim": __version__,
        "cpu": _cpu_model(),
        "cores": cores,
        "os": f"{platform.system()} {platform.release()}",
        "load_average_1min": load,
        "executable": sys.executable,
    }


def wait_ready(endpoint: str, proc=None, limit: float = 120.0) -> None:
    """Until the server at ``endpoint`` answers ``identify`` (it may be compiling its tick loop);
    RuntimeError if ``proc`` (its process) exits first or ``limit`` s pass."""
    import time

    from lfa_driver import LFA, LFAError

    deadline = time.monotonic() + limit
    while True:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"lfa-sim serve exited with status {proc.returncode} before answering")
        try:
            with LFA(endpoint, timeout=1.0, retries=0) as lfa:
                lfa.identify()
            return
        except LFAError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"lfa-sim serve did not answer at {endpoint} within {limit:g} s") from None
            time.sleep(0.2)


def free_port() -> int:
    """A TCP port free on loopback now (for a server the bench starts)."""
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def describe(env: dict) -> str:
    """One line for a benchmark's printed report."""
    load = "" if env["load_average_1min"] is None else f", load {env['load_average_1min']:.2f}"
    return (
        f"python {env['python']}, numpy {env['numpy']}, numba {env['numba']}, llvmlite {env['llvmlite']}, "
        f"scipy {env['scipy']}, lfa-sim {env['lfa_sim']}; {env['cpu']}, {env['cores']} cores{load}"
    )
