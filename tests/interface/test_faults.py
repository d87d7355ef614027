"""Faults on demand over lfa-zmq/1.2, against a real server: the kinds in ``describe``, injected by
a client that does not hold the lease, the computer's faults as the server suffers them, the
interlock that latches on them, and the shell's ``ctl inject``."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from lfa_driver import LFA, LFAError


def cli(*args):
    return subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args], capture_output=True, text=True)


def test_describe_lists_the_kinds_and_only_1_2_sees_the_commands(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as new, LFA(srv.endpoint, protocol="lfa-zmq/1.1") as old:
        assert new.identify()["protocol"] == "lfa-zmq/1.2"
        kinds = new.describe()["faults"]
        assert len(kinds) >= 12
        assert kinds["mains_pickup"]["size"]["units"] == "V"
        assert kinds["mains_pickup"]["parameters"]["frequency"]["units"] == "Hz"
        assert "inject" in new.describe()["commands"]
        assert "faults" not in old.describe() and "inject" not in old.describe()["commands"]
        with pytest.raises(LFAError) as err:
            old.do("inject", kind="noise_burst")
        assert err.value.error_class == "NoSuchCommand" and "1.2" in str(err.value)


def test_a_tester_injects_while_the_script_holds_the_lease(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as script, LFA(srv.endpoint) as tester, script.control():
        script.approach(normal_force=2e-3)
        f = tester.inject("drift_step", 0.2e-6, duration=0.5, head="lateral")
        assert f["kind"] == "drift_step" and f["size"] == pytest.approx(0.2e-6)
        assert [g["kind"] for g in tester.status()["injected"]] == ["drift_step"]
        with pytest.raises(LFAError) as err:
            tester.inject("drift_step", 1.0)  # 1 m: out of the kind's range
        assert err.value.error_class == "RangeError" and "size" in str(err.value) and "m" in str(err.value)
        assert tester.clear_injected() == 1 and "injected" not in tester.status()


def test_dropped_blocks_leave_gaps_the_driver_fills_from_the_ring(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as lfa, lfa.control():
        lfa.approach(normal_force=2e-3)
        lfa.inject("dropped_blocks", 5)
        data = lfa.acquire(seconds=2.0)
    t = data["time"]
    assert t.size == 20_000 and np.allclose(np.diff(t), 1e-4)  # whole: nothing lost, nothing twice
    assert srv.log().count("injected fault: dropped_blocks") == 1


def test_a_stalled_server_answers_nothing_for_as_long(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=20) as lfa:
        lfa.inject("server_stall", 1.5)
        time.sleep(0.2)  # the server stalls at its next turn
        tick = time.monotonic()
        lfa.status()
        assert time.monotonic() - tick > 1.0


def test_a_restart_is_a_new_session_and_every_connection_drop_is_survived(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa:
        before = lfa.identify()["session"]
        lfa.inject("drop_connections")
        time.sleep(0.3)
        assert lfa.identify()["session"] == before  # the driver reconnected; same session
        lfa.acquire(seconds=0.3)  # and the stream came back
        lfa.inject("restart")
        time.sleep(0.3)
        assert lfa.identify()["session"] != before
        st = lfa.status()
        assert st["state"] == "idle" and not st["controlled"] and st["seq"] < 20  # blocks counted anew


def test_the_normal_heads_light_lost_latches_a_fault_and_makes_the_instrument_safe(server_factory):
    srv = server_factory(speed="max").wait_ready()
    with LFA(srv.endpoint) as lfa, lfa.control():
        lfa.approach(normal_force=2e-3)
        lfa.inject("head_power_loss", 0.5, head="normal")
        lfa.wait_for("fault", 30)
        assert "normal head's light low" in lfa.status()["fault"]
        deadline = time.monotonic() + 60  # the tip retracts (a guard against a hang, not a limit)
        while abs(lfa.read("normal_force")) > 50e-6 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert abs(lfa.read("normal_force")) < 50e-6  # off the sample


def test_ctl_injects_and_clears_from_the_shell(server_factory):
    srv = server_factory(speed="max").wait_ready()
    r = cli("ctl", "inject", "mains_pickup", "--size", "0.01", "--for", "600", "--param", "frequency=60",
            "--endpoint", srv.endpoint)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "injected mains_pickup, size 0.01 V, for 600 s" in r.stdout
    r = cli("ctl", "status", "--endpoint", srv.endpoint)
    assert "injected: mains_pickup" in r.stdout
    r = cli("ctl", "inject", "mains_pickup", "--size", "50", "--endpoint", srv.endpoint)
    assert r.returncode == 1 and "size" in r.stderr and "Traceback" not in r.stderr
    r = cli("ctl", "clear-injected", "--json", "--endpoint", srv.endpoint)
    assert r.returncode == 0 and json.loads(r.stdout)["cleared"] == 1
