"""A new user's first hour against a real server: tare, an idle clock, Ctrl-C, ``lfa-sim ctl``,
endpoints that answer nothing, and one-line errors where tracebacks were."""

import json
import pathlib
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from lfa_driver import LFA, LFAError, NoServer

from .conftest import free_ports

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args], capture_output=True, text=True, **kw)


def test_an_idle_server_at_max_speed_keeps_real_time(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as lfa:
        t0, w0 = lfa.status()["time"], time.monotonic()
        time.sleep(2.0)
        idle = (lfa.status()["time"] - t0) / (time.monotonic() - w0)
        with lfa.control():
            t1, w1 = lfa.status()["time"], time.monotonic()
            time.sleep(2.0)
            controlled = (lfa.status()["time"] - t1) / (time.monotonic() - w1)
    # nobody in control: about real time (a block of 0.1 s either way); in control: far faster
    assert 0.5 < idle < 1.6, idle
    assert controlled > 3.0 * idle, (idle, controlled)


def test_tare_over_the_wire(server_factory):
    """(How well a tare takes out the drift: tests/device/test_device.py, on seeded noise.)"""
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as lfa:
        with lfa.control():
            lfa.retract()  # just retracted: the driver waits for a block with the tip free
            assert lfa.tare() == {"state": "idle"}
            tared = lfa.acquire(seconds=1.0)
    # within a few of the ADC's steps (6 nm of the normal head: about 6 uN); how well a tare takes
    # out drift, on seeded noise: tests/device/test_device.py
    for name in ("normal_force", "lateral_force"):
        assert abs(float(np.mean(tared[name]))) < 15e-6, name


def test_tare_is_refused_in_contact(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as lfa, lfa.control():
        lfa.approach(normal_force=2e-3)
        with pytest.raises(LFAError) as err:
            lfa.do("tare")
        assert err.value.error_class == "IsBusy"


def test_ctl_status_watch_stop_retract_clear_fault_tare(server_factory):
    srv = server_factory(speed="max").wait_ready()
    ep = ("--endpoint", srv.endpoint)
    r = cli("ctl", "status", *ep, "--json")
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    assert st["state"] == "idle" and "normal_force" in st and st["controlled"] is False
    r = cli("ctl", "watch", *ep, "--count", "2", "--interval", "0.1")
    assert r.returncode == 0 and len(r.stdout.strip().splitlines()) == 3 and "idle" in r.stdout
    assert cli("ctl", "tare", *ep).returncode == 0
    with LFA(srv.endpoint) as lfa:
        with lfa.control():
            lfa.approach(normal_force=2e-3)
            lfa.set_drive_speed(20e-6)
            lfa.start()
        # released while sliding: the stage stopped by itself
        assert lfa.read("state") == "in_contact"
        with lfa.control():  # its heartbeat keeps the lease however long the command takes to start
            lfa.start()
            assert cli("ctl", "stop", *ep).returncode == 1  # someone holds the lease: refused, one line
        lfa.wait_for("in_contact", 10)  # and released while sliding again: stopped by itself
    assert cli("ctl", "retract", *ep).returncode == 0
    with LFA(srv.endpoint) as lfa, lfa.control():
        lfa.request("do", name="sim.inject_fault", args={"text": "test"})
    r = cli("ctl", "clear-fault", *ep)
    assert r.returncode == 0, r.stderr
    assert json.loads(cli("ctl", "status", *ep, "--json").stdout)["state"] == "idle"


def test_ctl_against_nothing_says_no_server_within_its_timeout():
    port = free_ports(1)[0]
    t0 = time.monotonic()
    r = cli("ctl", "status", "--endpoint", f"tcp://127.0.0.1:{port}", "--timeout", "1")
    assert r.returncode == 1 and "no server answering at" in r.stderr and "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 60  # the driver's deadline held (a generous bound for a loaded machine)


def test_the_driver_says_no_server_within_its_timeout():
    port = free_ports(1)[0]
    t0 = time.monotonic()
    with LFA(f"tcp://127.0.0.1:{port}", timeout=1.0) as lfa, pytest.raises(NoServer) as err:
        lfa.identify()
    assert time.monotonic() - t0 < 10 and "no server answering at" in str(err.value)


def test_the_asyncio_driver_says_no_server_too_and_does_not_hang():
    # a request that cannot be sent (no connection is up) is not waited for beyond the deadline
    import asyncio

    from lfa_driver.aio import AsyncLFA

    async def ask():
        async with AsyncLFA(f"tcp://127.0.0.1:{free_ports(1)[0]}", timeout=1.0) as lfa:
            return await lfa.identify()

    with pytest.raises(NoServer, match="no server answering at"):
        asyncio.run(asyncio.wait_for(ask(), 120.0))  # far past the 1 s deadline: a hang fails here


def test_keys_against_a_server_without_them_fail_within_the_timeout(server_factory, tmp_path):
    srv = server_factory(speed="realtime").wait_ready()
    for name in ("server", "alice"):
        cli("keys", str(tmp_path), "--name", name, check=True)
    creds = dict(
        server_public_key=str(tmp_path / "server.key"), client_key=str(tmp_path / "alice.key_secret")
    )
    t0 = time.monotonic()
    with LFA(srv.endpoint, timeout=1.0, **creds) as lfa, pytest.raises(LFAError) as err:
        lfa.identify()
    assert time.monotonic() - t0 < 10 and "CurveZMQ" in str(err.value)


def test_serve_on_a_busy_port_is_one_line():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        port = s.getsockname()[1]
        r = cli(
            "serve", "--bind", f"tcp://127.0.0.1:{port}", "--data-bind", f"tcp://127.0.0.1:{free_ports(1)[0]}"
        )
    finally:
        s.close()
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--bind" in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2  # the loading notice, the error


def test_a_script_given_an_endpoint_without_a_scheme_says_so():
    r = subprocess.run(
        [sys.executable, str(SCRIPTS / "record_trace.py"), "--endpoint", "localhost:5555", "--quiet"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr and "tcp://" in r.stderr


def _as_from_a_terminal():
    """SIGINT as a shell's foreground job has it: a test run started in the background (``cmd
    &`` without job control) ignores SIGINT, and a child inherits that, so Python in it would
    never raise KeyboardInterrupt (the script ran its full 70 s and exited 0)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_in_a_script_stops_and_retracts(server_factory, tmp_path):
    srv = server_factory(speed="realtime").wait_ready()
    child = subprocess.Popen(
        [sys.executable, str(SCRIPTS / "record_trace.py"), "--endpoint", srv.endpoint, "--out",
         str(tmp_path / "t"), "--quiet", "--settle", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_as_from_a_terminal,
    )  # fmt: skip
    with LFA(srv.endpoint) as lfa:
        deadline = time.monotonic() + 120
        while lfa.read("state") != "sliding":
            assert time.monotonic() < deadline and child.poll() is None
            time.sleep(0.1)
        child.send_signal(signal.SIGINT)
        _, err = child.communicate()
        assert child.returncode == 130 and "Traceback" not in err and "retracted" in err, err
        st = lfa.status()
        assert st["state"] == "idle" and not st["fault"] and not st["controlled"]
        # and the instrument is ready for the next script at once
        with lfa.control():
            lfa.approach(normal_force=2e-3)
