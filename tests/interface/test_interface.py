"""The device over ZeroMQ: acquisition, control lease, observers, bad input, security."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import lfa_protocol as P
import numpy as np
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lfa_driver import LFA, LFAError


def test_a_whole_acquisition(server_factory):
    srv = server_factory().wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa:
        info = lfa.identify()
        assert info["protocol"] == P.VERSION and info["simulated"] is True
        with lfa.control():
            lfa.approach(normal_force=7.2e-3)
            lfa.set_drive_speed(28e-6)
            lfa.start()
            data = lfa.acquire(seconds=2.0)
            lfa.stop()
            lfa.retract()
        assert lfa.status()["state"] == "idle"
    rate = info["sample_rate"]
    for name in info["channels"]:
        assert data[name].shape == (int(rate * 2.0),), name
    seq = data["_seq"]
    assert np.array_equal(seq, np.arange(seq[0], seq[0] + seq.size))
    assert np.allclose(np.diff(data["time"]), 1 / rate)
    assert np.mean(data["normal_force"]) == pytest.approx(7.2e-3, rel=0.05)


def test_observers_read_but_cannot_write(server_factory):
    srv = server_factory().wait_ready()
    with LFA(srv.endpoint, timeout=10) as owner, LFA(srv.endpoint, timeout=10) as observer:
        with owner.control():
            assert observer.read("state") == "idle"
            with pytest.raises(LFAError) as err:
                observer.start()
            assert err.value.error_class == "NotControlling"
            with pytest.raises(LFAError) as err:
                observer.change("drive_speed", 1e-6)
            assert err.value.error_class == "NotControlling"
            with pytest.raises(LFAError) as err:
                with observer.control():
                    pass
            assert err.value.error_class == "IsBusy"


CONTROLLER = textwrap.dedent(
    """
    import sys, time
    from lfa_driver import LFA
    lfa = LFA(sys.argv[1], timeout=10)
    with lfa.control():
        lfa.approach(normal_force=7.2e-3)
        lfa.set_drive_speed(28e-6)
        lfa.start()
        print("sliding", flush=True)
        time.sleep(600)
    """
)


def test_a_killed_controller_stops_the_stage_and_latches_a_fault(server_factory):
    srv = server_factory(speed="10").wait_ready()
    child = subprocess.Popen(
        [sys.executable, "-c", CONTROLLER, srv.endpoint], stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "sliding"
        with LFA(srv.endpoint, timeout=10) as obs:
            assert obs.read("state") == "sliding"
            child.send_signal(signal.SIGKILL)
            child.wait(5)
            killed = time.monotonic()
            while obs.read("state") == "sliding":
                assert time.monotonic() - killed < 3.0
                time.sleep(0.05)
            assert time.monotonic() - killed <= 2.0 + 0.5  # the lease time, plus a poll
            assert obs.read("state") in ("retracting", "fault") and obs.read("fault")
            # the stage brakes at its acceleration: 28 um/s to rest takes 28 ms and 0.39 um
            # (2.8 ms here at 10x); read it once that is over
            time.sleep(0.1)
            x1 = obs.read("stage_position")
            time.sleep(0.3)
            assert obs.read("stage_position") == pytest.approx(x1, abs=1e-9)  # stopped
            assert obs.status()["state"] == "fault"  # latched
            # a new controller takes over and clears it once the tip is back
            with obs.control():
                deadline = time.monotonic() + 20
                while True:
                    try:
                        obs.do("clear_fault")
                        break
                    except LFAError as exc:
                        assert exc.error_class == "IsBusy" and time.monotonic() < deadline
                        time.sleep(0.1)
                assert obs.read("state") == "idle"
                obs.approach(normal_force=3e-3)
                assert obs.read("state") == "in_contact"
    finally:
        child.kill()
        child.wait(5)
        child.stdout.close()


def test_retried_commands_run_once(server_factory):
    srv = server_factory().wait_ready()
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.connect(srv.endpoint)
    try:
        lease = P.encode_request(P.Request(id=1, op="lease", value="acquire"))
        s.send(lease)
        tok = P.decode_reply(s.recv())["value"]["token"]
        ask = P.encode_request(
            P.Request(id=2, op="do", name="approach", args={"normal_force": 1e-3}, client=tok)
        )
        s.send(ask)
        first = P.decode_reply(s.recv())
        s.send(ask)  # the same id again: a retry
        second = P.decode_reply(s.recv())
        assert first["ok"] and second["ok"] and first["value"] == second["value"]
        again = P.encode_request(P.Request(id=3, op="do", name="approach", client=tok))
        s.send(again)  # a new request: now refused, approaching is under way
        third = P.decode_reply(s.recv())
        assert not third["ok"] and third["error"]["class"] == "IsBusy"
    finally:
        s.close(linger=0)


# -- bad input --------------------------------------------------------------------------------
KEYS = st.sampled_from(["v", "id", "op", "name", "value", "args", "client", "x", "~nd"])
VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8,
)  # fmt: skip
OPS = st.sampled_from([*P.OPS, "frobnicate", ""])
NAMES = st.sampled_from(["drive_speed", "state", "start", "approach", "x" * 200]) | st.text()
REQUESTS = st.fixed_dictionaries(
    {
        "v": st.sampled_from([P.VERSION, "lfa-zmq/0.9", 1]),
        "id": st.integers(-5, 10**6) | st.text(max_size=70),
    },
    optional={"op": OPS, "name": NAMES, "value": VALUES, "args": VALUES, "client": VALUES},
)


def _packb(m):
    import msgpack

    return msgpack.packb(m, use_bin_type=True)


FRAMES = (
    st.binary(max_size=200) | REQUESTS.map(_packb) | st.dictionaries(KEYS, VALUES, max_size=6).map(_packb)
)


@pytest.fixture(scope="module")
def fuzz_target():
    from tests.interface.conftest import ServerProcess

    srv = ServerProcess(speed="realtime").wait_ready()
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(srv.endpoint)
    with LFA(srv.endpoint, timeout=10) as lfa:
        before = (lfa.read("state"), lfa.read("drive_speed"), lfa.read("normal_force_setpoint"))
    yield srv, sock, before
    sock.close(linger=0)
    srv.stop()


@settings(max_examples=1_500, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(frame=FRAMES)
def test_hostile_frames_get_error_replies_and_change_nothing(fuzz_target, frame):
    srv, sock, _ = fuzz_target
    sock.send(frame)
    assert sock.poll(5000), "no reply"
    reply = P.decode_reply(sock.recv())
    try:
        req = P.decode_request(frame)
    except P.LFAError:
        assert not reply["ok"] and reply["error"]["class"] in P.ERROR_CLASSES
        return
    if req.op in ("change", "do"):
        assert not reply["ok"]  # nobody in the fuzzer holds a valid lease token


def test_after_the_fuzzer_the_instrument_is_as_it_was(fuzz_target):
    srv, _, before = fuzz_target
    assert srv.proc.poll() is None  # alive
    with LFA(srv.endpoint, timeout=10) as lfa:
        assert (lfa.read("state"), lfa.read("drive_speed"), lfa.read("normal_force_setpoint")) == before


def test_oversized_and_multipart_frames_are_refused(server_factory):
    srv = server_factory().wait_ready()
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(srv.endpoint)
    t = None
    try:
        s.send_multipart([b"a", b"b"])  # more than one frame: the server drops the connection;
        # a new socket from the same address is answered as ever (test_abuse_faces follows a flood)
        t = ctx.socket(zmq.DEALER)
        t.setsockopt(zmq.LINGER, 0)
        t.connect(srv.endpoint)
        t.send(P.encode_request(P.Request(id=1, op="ping")))
        assert t.poll(10_000)
        reply = P.decode_reply(t.recv())
        assert reply["id"] == 1 and reply["ok"]
        t.send(b"\x00" * (P.MAX_MESSAGE + 10_000))  # over MAXMSGSIZE: the server drops the peer
        with LFA(srv.endpoint, timeout=5) as lfa:
            assert lfa.identify()["simulated"]  # and keeps serving everyone else
    finally:
        s.close(linger=0)
        if t is not None:
            t.close(linger=0)


# -- security ---------------------------------------------------------------------------------
def test_non_loopback_binds_need_curve_and_admit_only_listed_clients(server_factory, tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "lfa_sim.cli", "serve", "--bind", "tcp://0.0.0.0:5999"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2 and "CurveZMQ" in r.stderr
    keys = tmp_path / "keys"
    clients = tmp_path / "clients"
    for args in (["keys", str(keys), "--name", "server"], ["keys", str(keys), "--name", "alice"],
                 ["keys", str(keys), "--name", "mallory"]):  # fmt: skip
        assert subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args]).returncode == 0
    clients.mkdir()
    os.link(keys / "alice.key", clients / "alice.key")  # public keys are NAME.key
    srv = server_factory(
        "--server-key", str(keys / "server.key_secret"), "--client-keys", str(clients), host="0.0.0.0"
    )
    srv.wait_ready(server_public_key=str(keys / "server.key"), client_key=str(keys / "alice.key_secret"))
    with LFA(srv.endpoint, timeout=1.0, retries=0) as plain:
        with pytest.raises(LFAError) as err:
            plain.identify()
        assert err.value.error_class == "Timeout"
    with LFA(srv.endpoint, timeout=1.0, retries=0, server_public_key=str(keys / "server.key"),
             client_key=str(keys / "mallory.key_secret")) as mallory:  # fmt: skip
        with pytest.raises(LFAError):
            mallory.identify()

    # the asyncio driver (and the ophyd-async device over it) speaks CurveZMQ too, on both sockets
    import asyncio

    from lfa_driver.aio import AsyncLFA

    async def remote(client_key):
        async with AsyncLFA(srv.endpoint, timeout=1.0, retries=0, server_public_key=str(keys / "server.key"),
                            client_key=client_key) as lfa:  # fmt: skip
            await lfa.identify()
            return await lfa.acquire(0.2, allow_state_change=True)

    d = asyncio.run(remote(str(keys / "alice.key_secret")))
    assert d["normal_force"].size == 2000
    with pytest.raises(LFAError):
        asyncio.run(remote(str(keys / "mallory.key_secret")))


def test_missed_blocks_show_in_the_sequence_and_can_be_fetched(server_factory):
    srv = server_factory(speed="20").wait_ready()  # 200 blocks a second
    with LFA(srv.endpoint, timeout=10) as lfa:
        endpoint = lfa.identify()["data_endpoint"]
        ctx = zmq.Context.instance()

        def subscriber():
            sub = ctx.socket(zmq.SUB)
            sub.setsockopt(zmq.LINGER, 0)
            sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
            sub.connect(endpoint)
            return sub

        def next_seq(sub):
            assert sub.poll(10_000)
            return P.decode_block(sub.recv_multipart()[1])["seq"]

        sub = subscriber()
        before = [next_seq(sub) for _ in range(5)]
        assert before == list(range(before[0], before[0] + 5))
        sub.close(linger=0)
        time.sleep(0.5)  # cut off: about 100 blocks go by
        sub = subscriber()
        try:
            after = next_seq(sub)
            missing = list(range(before[-1] + 1, after))
            assert len(missing) > 20  # the gap shows in the sequence numbers
            got = []
            for a in range(missing[0], missing[-1] + 1, 100):
                b = min(a + 99, missing[-1])
                got += lfa.request("fetch", args={"from_seq": a, "to_seq": b})
            assert [blk["seq"] for blk in got] == missing
            assert all(blk["channels"]["normal_force"].size == 1000 for blk in got)
            future = lfa.status()["seq"] + 10_000
            with pytest.raises(LFAError) as err:  # not in the ring: an error, never partial data
                lfa.request("fetch", args={"from_seq": future, "to_seq": future + 1})
            assert err.value.error_class == "RangeError"
        finally:
            sub.close(linger=0)


def test_sim_namespace_and_describe(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa:
        d = lfa.describe()
        assert d["normal_force_setpoint"]["units"] == "N" and d["state"]["readonly"]
        assert "sim.load_scene" in d["commands"]
        with lfa.control():
            lfa.do("sim.time_scale", factor=50)
            s0 = lfa.status()["time"]
            time.sleep(0.5)
            assert lfa.status()["time"] - s0 > 5.0  # 50x
            before = lfa.identify()["session"]
            lfa.do("sim.load_scene", scene="table1")
            info = lfa.identify()
            assert info["scene"] == "table1" and info["session"] != before  # seq restarts with it
            assert lfa.acquire(seconds=0.2)["normal_force"].size == 2000  # the new session streams
            with pytest.raises(LFAError) as err:
                lfa.do("sim.load_scene", scene="nosuch")
            assert err.value.error_class == "RangeError"
            with pytest.raises(LFAError) as err:
                lfa.change("normal_force_setpoint", 1.0)
            assert err.value.error_class == "RangeError" and err.value.field == "value"
            with pytest.raises(LFAError) as err:
                lfa.change("state", "idle")
            assert err.value.error_class == "ReadOnly"


def test_a_killed_recording_server_leaves_a_readable_file(server_factory, tmp_path):
    import h5py

    from lfa_sim.outputs.recording import read

    path = tmp_path / "run.h5"
    srv = server_factory("--record", str(path), speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa:
        time.sleep(3.0)
        produced = lfa.status()["seq"] * 1000  # samples published so far
        srv.proc.send_signal(signal.SIGKILL)
        srv.proc.wait(5)
    d = read(path)
    n = d["lateral_force"].size
    assert n % 10_000 == 0 and n >= produced - 10_000 - 2_000  # all but the last second
    assert np.allclose(np.diff(d["time"]), 1e-4)
    with h5py.File(path, "r", swmr=True) as f:
        from tests.scripts.test_scripts import nexus_default_plot

        assert nexus_default_plot(f).name == "/entry/data/lateral_force"
        entry = f["entry"]
        assert entry.attrs["NX_class"] == "NXentry" and entry.attrs["default"] == "data"
        data = entry["data"]
        assert data.attrs["signal"] == "lateral_force" and data.attrs["axes"] == "time"
        assert entry["instrument/normal_force/value"].attrs["units"] == "N"
        assert entry["instrument/calibration"].attrs["NX_class"] == "NXparameters"
        assert entry["instrument/calibration/springs.k_l"].attrs["units"] == "N/m"
        note = json.loads(entry["note/data"][()])
        # every value of every section of the instrument, as the scene in the note lists them
        cal = entry["instrument/calibration"]
        for section in ("springs", "daq", "piezo", "loop", "stage", "approach"):
            for key, value in note["scene"][section].items():
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    assert cal[f"{section}.{key}"][()] == value, f"{section}.{key}"
        assert cal["heads.normal.sensitivity"].attrs["units"] == "V/m"
        assert note["protocol"] == P.VERSION and note["scene"]["name"] == "fig6"
