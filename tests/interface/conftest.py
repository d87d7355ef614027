"""A real server process on free ports, for the interface tests."""

import socket
import subprocess
import sys
import time

import pytest
from lfa_driver import LFA, LFAError


def free_ports(n=2):
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class ServerProcess:
    def __init__(self, *extra, scene="fig6", speed="max", host="127.0.0.1", connect_host="127.0.0.1"):
        p1, p2 = free_ports()
        self.bind = f"tcp://{host}:{p1}"
        self.endpoint = f"tcp://{connect_host}:{p1}"
        cmd = [sys.executable, "-m", "lfa_sim.cli", "serve", scene, "--bind", self.bind]
        cmd += ["--data-bind", f"tcp://{host}:{p2}", "--speed", speed, *extra]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def wait_ready(self, **kw):
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError("server exited: " + self.proc.stderr.read())
            try:
                with LFA(self.endpoint, timeout=1.0, retries=0, **kw) as lfa:
                    lfa.identify()
                    return self
            except LFAError:
                time.sleep(0.2)
        raise RuntimeError("server did not come up")

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        self.proc.stderr.close()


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
