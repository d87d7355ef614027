"""A real server process on free ports, for the interface tests."""

import hashlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from lfa_driver import LFA, LFAError

CLIENTS = Path(__file__).parent / "clients"


def free_ports(n=2, family=socket.AF_INET, host="127.0.0.1"):
    socks = []
    for _ in range(n):
        s = socket.socket(family)
        s.bind((host, 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def rss_bytes(pid: int) -> int:
    """Resident set size of a process (bytes), from /proc."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


class ServerProcess:
    def __init__(
        self, *extra, scene="fig6", speed="max", host="127.0.0.1", connect_host="127.0.0.1", ports=None,
        preexec_fn=None,
    ):  # fmt: skip
        self._chosen_ports = ports is not None
        self._spawn = (extra, scene, speed, host, connect_host, preexec_fn)
        self._log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
        self._start(ports or free_ports())

    def _start(self, ports):
        extra, scene, speed, host, connect_host, preexec_fn = self._spawn
        p1, p2 = ports
        self.ports = (p1, p2)
        h = f"[{host}]" if ":" in host else host
        c = f"[{connect_host}]" if ":" in connect_host else connect_host
        self.bind = f"tcp://{h}:{p1}"
        self.endpoint = f"tcp://{c}:{p1}"
        cmd = [sys.executable, "-m", "lfa_sim.cli", "serve", scene, "--bind", self.bind]
        cmd += ["--data-bind", f"tcp://{h}:{p2}", "--speed", speed, *extra]
        self._log.seek(0)
        self._log.truncate()
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=self._log, text=True, preexec_fn=preexec_fn
        )

    def log(self) -> str:
        """What the server wrote on stderr so far."""
        with open(self._log.name) as fh:
            return fh.read()

    def wait_ready(self, **kw):
        # a guard against a hang, not a time limit: a cold start compiles the tick loop, and the
        # tests run two at a time
        deadline = time.monotonic() + 900
        races = 0
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                # free ports are chosen, then bound by the server: another test's process may
                # have taken one in between; the server is started again on others
                if not self._chosen_ports and "Address already in use" in self.log() and races < 5:
                    races += 1
                    self._start(free_ports())
                    continue
                raise RuntimeError("server exited: " + self.log())
            try:
                with LFA(self.endpoint, timeout=1.0, retries=0, **kw) as lfa:
                    lfa.identify()
                    return self
            except LFAError:
                time.sleep(0.2)
        raise RuntimeError("server did not come up: " + self.log())

    @property
    def rss(self) -> int:
        return rss_bytes(self.proc.pid)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._log.close()
        if os.path.exists(self._log.name):
            os.unlink(self._log.name)


@pytest.fixture
def server_factory():
    made = []

    def make(*extra, **kw):
        s = ServerProcess(*extra, **kw)
        made.append(s)
        return s

    yield make
    for s in made:
        s.stop()


@pytest.fixture(scope="session")
def secop_ophyd_python() -> str:
    """The python of a venv holding secop-ophyd with the pins of ``clients/secop-ophyd.txt``:
    ``$LFA_SECOP_OPHYD_PYTHON`` (CI makes it), else one made once in the user's cache."""
    given = os.environ.get("LFA_SECOP_OPHYD_PYTHON")
    if given:
        return given
    pins = CLIENTS / "secop-ophyd.txt"
    digest = hashlib.sha256(pins.read_bytes()).hexdigest()[:12]
    base = Path(os.environ.get("LFA_SIM_CACHE", Path.home() / ".cache" / "lfa-sim"))
    venv = base / "venvs" / f"secop-ophyd-{digest}"
    python = venv / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", "-r", str(pins)], check=True)
    return str(python)
