"""The device against hostile and faulty clients: each defect found by attacking it, against a
real server process on loopback.  Each test fails on the server and driver before the fix."""

import os
import resource
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import h5py
import lfa_protocol as P
import msgpack
import numpy as np
import pytest
import zmq
import zmq.utils.monitor
from lfa_driver import LFA, LFAError, SessionChanged, StateChanged

from tests.interface.conftest import ServerProcess, free_ports


def dealer(endpoint):
    s = zmq.Context.instance().socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(endpoint)
    return s


def ask(sock, op, rid, timeout=10.0, **kw):
    sock.send(P.encode_request(P.Request(id=rid, op=op, **kw)))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sock.poll(int(1000 * (deadline - time.monotonic())) + 1):
            msg = P.decode_reply(sock.recv())
            if msg["id"] == rid:
                return msg
    raise AssertionError(f"no reply to {op} within {timeout} s")


def blocks_in(srv, seconds):
    """How many blocks a subscriber receives in ``seconds`` of wall time."""
    with LFA(srv.endpoint, timeout=10) as lfa:
        endpoint = lfa.identify()["data_endpoint"]
    sub = zmq.Context.instance().socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, P.TOPIC_DATA)
    sub.connect(endpoint)
    time.sleep(0.2)
    n = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if sub.poll(100):
            sub.recv_multipart()
            n += 1
    sub.close(linger=0)
    return n


# -- 1. the clock's time scale -------------------------------------------------------------------
def test_time_scale_is_bounded_and_the_pace_resumes(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        for factor in (1e-17, 1e-300, 1e-3, 1e9, float("inf"), -1):
            with pytest.raises(LFAError) as err:
                lfa.do("sim.time_scale", factor=factor)
            assert err.value.error_class in ("RangeError", "WrongType"), factor
        lfa.do("sim.time_scale", factor=0.01)  # a block every 10 s
        time.sleep(0.3)
        lfa.do("sim.time_scale", factor=1)  # and back: blocks again at once
        t0 = lfa.status()["time"]
        time.sleep(1.0)
        assert lfa.status()["time"] - t0 > 0.5
    assert srv.proc.poll() is None
    r = subprocess.run([sys.executable, "-m", "lfa_sim.cli", "serve", "--speed", "1e-300"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "--speed" in r.stderr and "Traceback" not in r.stderr


# -- 2. observers cannot stall the instrument ------------------------------------------------------
def _heavy_frame() -> bytes:
    """A valid-looking request just under the size limit that is slow to unpack: a map of
    small maps."""
    inner = {f"k{i}": [i, -i, float(i)] for i in range(200)}
    body = {"v": P.VERSION, "id": 1, "op": "ping", "args": {f"a{j}": inner for j in range(4)}}
    frame = msgpack.packb(body, use_bin_type=True)
    assert len(frame) < P.MAX_MESSAGE
    return frame


def flood(endpoint, frame, stop):
    s = dealer(endpoint)
    s.setsockopt(zmq.SNDHWM, 10)
    try:
        while not stop.is_set():
            try:
                s.send(frame, zmq.NOBLOCK)
            except zmq.Again:
                time.sleep(0.0005)
            while s.poll(0):
                s.recv()
    finally:
        s.close(linger=0)


def test_observers_sending_heavy_frames_cannot_stop_the_clock(server_factory):
    srv = server_factory("--lease-time", "1", speed="realtime").wait_ready()
    stop = threading.Event()
    frame = _heavy_frame()
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        lfa.do("home_stage")
        lfa.approach(normal_force=7.2e-3)
        lfa.set_drive_speed(10e-6)
        lfa.start()
        threads = [threading.Thread(target=flood, args=(srv.endpoint, frame, stop)) for _ in range(3)]
        for t in threads:
            t.start()
        try:
            got = blocks_in(srv, 3.0)
            state = lfa.read("state")
        finally:
            stop.set()
            for t in threads:
                t.join()
        assert got >= 25  # of 30 published in 3 s at real time (before: none)
        assert state == "sliding"  # the controller's 1 s lease held throughout
        lfa.stop()


# -- 3. memory without the lease ----------------------------------------------------------------------
def test_fetches_never_read_and_many_frames_keep_memory_bounded(server_factory):
    srv = server_factory(speed="20").wait_ready()
    time.sleep(3.0)  # the ring fills: 600 blocks
    base = srv.rss
    with LFA(srv.endpoint, timeout=10) as lfa:
        seq = lfa.status()["seq"]
    s = dealer(srv.endpoint)
    s.setsockopt(zmq.RCVHWM, 1)
    s.setsockopt(zmq.RCVBUF, 4096)
    for i in range(150):  # and never read the replies
        s.send(
            P.encode_request(P.Request(id=i, op="fetch", args={"from_seq": seq - 400, "to_seq": seq - 301}))
        )
    m = dealer(srv.endpoint)
    part = b"\x00" * (P.MAX_MESSAGE - 100)
    m.send_multipart([part] * 300)  # 300 frames, each under the size limit
    time.sleep(3.0)
    assert srv.proc.poll() is None
    grown = srv.rss - base
    assert grown < 50 * 2**20, f"the server grew by {grown / 2**20:.0f} MiB"
    with LFA(srv.endpoint, timeout=10) as lfa:  # and serves everyone else
        assert lfa.identify()["simulated"]
        busy = ask(s, "fetch", 999, args={"from_seq": seq - 10, "to_seq": seq - 9})  # blocked behind its own
    s.close(linger=0)
    m.close(linger=0)
    del busy


def test_a_fetch_refused_while_its_data_wait_unread_says_so(server_factory):
    from lfa_sim.device.budgets import PEER_BURST, PEER_RATE

    SENT = 8  # 7.4 MB each: the client reads none of them until the end, and holds about two
    srv = server_factory(speed="20").wait_ready()
    time.sleep(2.0)
    s = dealer(srv.endpoint)
    s.setsockopt(zmq.RCVHWM, 1)
    s.setsockopt(zmq.RCVBUF, 4096)
    with LFA(srv.endpoint, timeout=10) as lfa:
        for i in range(SENT):
            seq = lfa.status()["seq"]  # blocks the ring still holds (it turns over in 3 s at 20x)
            s.send(
                P.encode_request(
                    P.Request(id=i, op="fetch", args={"from_seq": seq - 150, "to_seq": seq - 51})
                )
            )
            # its share of handling time refills meanwhile, from any debt however loaded the
            # machine (a debt is at most a second's rate): what stops it is the data unread
            time.sleep((PEER_RATE + PEER_BURST) / PEER_RATE + 0.1)
    # every reply read now (7.4 MB each through a 4 KiB buffer: seconds on a loaded machine)
    replies = []
    while len(replies) < SENT and s.poll(60_000):  # a guard against a hang, not a time limit
        replies.append(P.decode_reply(s.recv()))
    assert len(replies) == SENT
    s.close(linger=0)
    refused = [r for r in replies if not r["ok"]]
    assert refused and all(r["error"]["class"] == "IsBusy" for r in refused)
    # the reason: its data waiting unread (or, past that, its share of the server)
    assert any("read the replies" in r["error"]["text"] and r["error"]["field"] == "args" for r in refused)


# -- 4. a full disk while recording ---------------------------------------------------------------------
def _file_size_limit(limit):
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_recording_that_cannot_be_written_stops_and_the_server_serves_on(server_factory, tmp_path):
    path = tmp_path / "run.h5"
    # the file may not grow past 8 MB (as a full disk): a few seconds of data fit
    srv = server_factory(
        "--record", str(path), speed="10", preexec_fn=_file_size_limit(8_000_000)
    ).wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa:
        deadline = time.monotonic() + 60
        while not lfa.status().get("recording", {}).get("error"):
            assert time.monotonic() < deadline, "the recording never failed"
            time.sleep(0.2)
        rec = lfa.status()["recording"]
        assert str(path) in rec["error"]
        t = lfa.status()["time"]
        time.sleep(0.5)
        assert lfa.status()["time"] > t  # serving goes on
    assert srv.proc.poll() is None
    assert "recording" in srv.log() and "serving goes on" in srv.log()
    with h5py.File(path, "r") as f:  # closed cleanly: any reader opens it
        lengths = {f["entry/instrument"][ch]["value"].shape[0] for ch in f["entry/instrument"]
                   if f["entry/instrument"][ch].attrs.get("NX_class") == "NXlog"}  # fmt: skip
        t = f["entry/instrument/lateral_force/time"][()]
    assert len(lengths) == 1 and lengths.pop() % 10_000 == 0  # whole seconds, every channel alike
    assert t.size >= 10_000 and np.all(np.diff(t) > 0)  # no zeroed time stamps at the end


# -- 5. the driver after a change of session -------------------------------------------------------------
def test_acquire_raises_when_the_session_changes(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=5) as lfa, lfa.control():

        def reset_soon():
            time.sleep(0.5)
            with LFA(srv.endpoint, timeout=5) as other:
                other.request("do", name="sim.reset", token=lfa._token)

        t = threading.Thread(target=reset_soon)
        t.start()
        tick = time.monotonic()
        with pytest.raises(SessionChanged):
            lfa.acquire(seconds=5.0)
        t.join()
        assert time.monotonic() - tick < 5.0


def test_acquire_against_a_restarted_server_raises_within_its_deadline(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    ports = srv.ports
    with LFA(srv.endpoint, timeout=3) as lfa:
        lfa.identify()
        holder = {}

        def restart():
            time.sleep(0.5)
            srv.stop()
            holder["new"] = ServerProcess(speed="realtime", ports=ports)

        t = threading.Thread(target=restart)
        t.start()
        tick = time.monotonic()
        try:
            with pytest.raises(LFAError) as err:
                lfa.acquire(seconds=30.0)
            assert isinstance(err.value, SessionChanged) or err.value.error_class == "Timeout"
            assert time.monotonic() - tick < 30.0
        finally:
            t.join()
            holder["new"].stop()


# -- 6. no paths from the wire ---------------------------------------------------------------------------
def test_load_scene_takes_no_path_and_echoes_no_file(server_factory, tmp_path):
    secret = tmp_path / "secret.toml"
    secret.write_text('[contact]\nc = "THE-SECRET-CONTENT"\n')
    offered = tmp_path / "scenes"
    offered.mkdir()
    (offered / "soft.toml").write_text("[springs]\nk_l = 20.0\n")
    srv = server_factory("--scenes", str(offered), speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        for spec in (str(secret), "../secret", str(tmp_path / "secret")):
            with pytest.raises(LFAError) as err:
                lfa.do("sim.load_scene", scene=spec)
            assert err.value.error_class in ("RangeError", "WrongType")
            assert "THE-SECRET" not in str(err.value)
        lfa.do("sim.load_scene", scene="soft")  # a scene the server offers, by name
        assert lfa.identify()["scene"] == "soft"
        lfa.do("sim.load_scene", toml="[springs]\nk_l = 30.0\n")  # or the client's own text
        with pytest.raises(LFAError) as err:
            lfa.do("sim.load_scene", toml="[springs]\nk_l = 3\n")
        assert "springs.k_l" in err.value.text


# -- 7. keys ---------------------------------------------------------------------------------------------
def test_keys_are_private_never_overwritten_and_named_safely(tmp_path):
    folder = tmp_path / "keys"

    def keys(*args):
        return subprocess.run([sys.executable, "-m", "lfa_sim.cli", "keys", str(folder), *args],
                              capture_output=True, text=True)  # fmt: skip

    assert keys("--name", "alice").returncode == 0
    assert oct(os.stat(folder).st_mode & 0o777) == "0o700"
    assert oct(os.stat(folder / "alice.key_secret").st_mode & 0o777) == "0o600"
    before = (folder / "alice.key_secret").read_bytes()
    r = keys("--name", "alice")
    assert (
        r.returncode == 2 and "--force" in r.stderr and (folder / "alice.key_secret").read_bytes() == before
    )
    assert keys("--name", "alice", "--force").returncode == 0
    assert (folder / "alice.key_secret").read_bytes() != before
    r = keys("--name", "../x")
    assert r.returncode == 2 and "--name" in r.stderr and not (tmp_path / "x.key").exists()


# -- 8. the driver never hides a lost lease ------------------------------------------------------------------
STOPPED = textwrap.dedent(
    """
    import os, signal, sys, time
    from lfa_driver import LFA, LFAError
    lfa = LFA(sys.argv[1], timeout=5)
    with lfa.control():
        lfa.approach(normal_force=7.2e-3)
        lfa.set_drive_speed(10e-6)
        lfa.start()
        os.kill(os.getpid(), signal.SIGSTOP)  # the test sends SIGCONT after the lease lapsed
        try:
            lfa.acquire(seconds=1.0)
            print("returned data", flush=True)
        except LFAError as exc:
            print(type(exc).__name__, flush=True)
        try:
            lfa.read("state")
            lfa.stop()
            print("no error", flush=True)
        except LFAError as exc:
            print(type(exc).__name__, flush=True)
    """
)


def test_a_client_stopped_past_its_lease_learns_it_lost_it(server_factory):
    srv = server_factory("--lease-time", "1", speed="realtime").wait_ready()
    child = subprocess.Popen([sys.executable, "-c", STOPPED, srv.endpoint], stdout=subprocess.PIPE, text=True)
    try:
        with LFA(srv.endpoint, timeout=10) as obs:
            deadline = time.monotonic() + 60
            while obs.read("state") != "sliding":
                assert time.monotonic() < deadline
                time.sleep(0.1)
            time.sleep(3.0)  # stopped for three lease times
            assert obs.read("state") in ("retracting", "fault")
        child.send_signal(signal.SIGCONT)
        out, _ = child.communicate()
    finally:
        child.kill()
    first, second = out.split()
    assert first in ("LeaseLost", "InstrumentFault", "StateChanged")  # never data from after the stop
    assert second == "LeaseLost"


def test_acquire_raises_when_the_instrument_leaves_its_state(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=5) as lfa, lfa.control():
        lfa.approach(normal_force=7.2e-3)
        lfa.set_drive_speed(10e-6)
        lfa.start()
        threading.Timer(0.5, lambda: lfa.do("stop")).start()
        with pytest.raises(StateChanged):
            lfa.acquire(seconds=3.0)


# -- 9. one recording, several sessions --------------------------------------------------------------------
def test_a_new_session_is_a_new_entry_and_no_time_axis_goes_back(server_factory, tmp_path):
    path = tmp_path / "run.h5"
    srv = server_factory("--record", str(path), speed="10").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        time.sleep(1.5)
        lfa.do("sim.reset")
        time.sleep(1.5)
        assert lfa.status()["recording"]["entry"] == "entry_2"
    srv.stop()
    with h5py.File(path, "r") as f:
        assert "entry" in f and "entry_2" in f
        for e in ("entry", "entry_2"):
            t = f[e]["instrument/lateral_force/time"][()]
            assert t.size >= 10_000 and t[0] == 0.0 and np.all(np.diff(t) > 0), e
        assert f["entry/session"][()] != f["entry_2/session"][()]


# -- 10. error texts within the protocol's limits ---------------------------------------------------
def test_error_texts_are_cut_and_a_fault_text_cannot_break_status(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    s = dealer(srv.endpoint)
    try:
        huge = "x" * 50_000
        reply = ask(s, "read", 1, name="y" * 100)  # an unknown parameter, echoed
        assert not reply["ok"]
        s.send(P.pack({"v": P.VERSION, "id": 2, "op": "do", "name": "start", "args": {huge[:10_000]: 1}}))
        assert s.poll(5000)
        raw = s.recv()
        assert len(raw) < 8192 and not P.decode_reply(raw)["ok"]
    finally:
        s.close(linger=0)
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        for text in ("z" * 300, "z" * 5000):  # over the command's limit, or over the protocol's
            with pytest.raises(LFAError) as err:
                lfa.do("sim.inject_fault", text=text)
            assert err.value.error_class in ("RangeError", "ProtocolError")  # refused, not timed out
        lfa.do("sim.inject_fault", text="w" * 200)
        assert lfa.status()["fault"] == "w" * 200  # and every client can still read the status


# -- 11. retry memory per peer -----------------------------------------------------------------------------
def test_a_controllers_retry_survives_a_flood_of_other_requests(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    ctl, obs = dealer(srv.endpoint), dealer(srv.endpoint)
    try:
        tok = ask(ctl, "lease", 1, value="acquire")["value"]["token"]
        first = ask(ctl, "do", 2, name="approach", args={"normal_force": 1e-3}, client=tok)
        assert first["ok"]
        for i in range(300):
            ask(obs, "do", 1000 + i, name="start")  # remembered, refused: NotControlling
        again = ask(ctl, "do", 2, name="approach", args={"normal_force": 1e-3}, client=tok)
        assert again["ok"] and again["value"] == first["value"]  # answered again, not run again
        other = ask(ctl, "do", 2, name="stop", client=tok)  # the same id, another request
        assert not other["ok"] and other["error"]["class"] == "ProtocolError"
    finally:
        ctl.close(linger=0)
        obs.close(linger=0)


# -- 12. a failed scene leaves the old one -------------------------------------------------------------------
def test_a_scene_that_fails_leaves_the_old_one(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        before = lfa.identify()
        with pytest.raises(LFAError):
            lfa.do("sim.load_scene", toml="[piezo]\nrange = 1e-5\n")  # below the surface: refused
        after = lfa.identify()
        assert (after["scene"], after["session"]) == (before["scene"], before["session"])
        assert lfa.acquire(seconds=0.2)["normal_force"].size == 2000


# -- 13. fetches share the instrument fairly --------------------------------------------------------
def test_clients_fetching_the_whole_ring_leave_a_bystander_answered(server_factory):
    srv = server_factory(speed="20").wait_ready()
    time.sleep(3.0)
    stop = threading.Event()
    with LFA(srv.endpoint, timeout=10) as lfa:
        seq = lfa.status()["seq"]

    def fetcher():
        with LFA(srv.endpoint, timeout=30) as f:
            while not stop.is_set():
                try:
                    f.request("fetch", args={"from_seq": seq - 500, "to_seq": seq - 401})
                except LFAError:
                    pass

    threads = [threading.Thread(target=fetcher) for _ in range(8)]
    for t in threads:
        t.start()
    try:
        with LFA(srv.endpoint, timeout=5, retries=0) as by:
            worst = 0.0
            for _ in range(50):
                tick = time.perf_counter()
                by.request("ping")
                worst = max(worst, time.perf_counter() - tick)
    finally:
        stop.set()
        for t in threads:
            t.join()
    assert worst < 5.0  # every ping answered within the driver's deadline (bench abuse times it)


def test_the_bytes_an_observer_fetches_count_against_its_budget(server_factory):
    # fetches of 100 blocks (about 7 MB each), read as they come: charged for the bytes as well
    # as the time, one peer gets at most its burst and then its rate's worth; charged for the
    # time alone (about 1 ms each) it got every one (a loaded machine serves fewer, never more)
    from lfa_sim.device.budgets import BYTE_COST, PEER_BURST, PEER_RATE

    srv = server_factory(speed="20").wait_ready()
    time.sleep(3.0)  # the ring fills
    s = dealer(srv.endpoint)
    seq = ask(s, "status", 0)["value"]["seq"]
    served = busy = 0
    size = 0
    tick = time.monotonic()
    for i in range(1, 41):
        s.send(
            P.encode_request(P.Request(id=i, op="fetch", args={"from_seq": seq - 500, "to_seq": seq - 401}))
        )
        assert s.poll(30000)
        raw = s.recv()
        msg = P.decode_reply(raw)
        if msg["ok"]:
            served += 1
            size = len(raw)
        else:
            assert (msg["error"]["class"], msg["error"]["field"]) == ("IsBusy", "rate")
            busy += 1
    elapsed = time.monotonic() - tick
    s.close(linger=0)
    cost = BYTE_COST * size
    assert size > 5e6 and served >= 1
    assert served <= 1 + (PEER_BURST + elapsed * PEER_RATE) / cost, (served, busy, elapsed)
    assert busy > 0


def test_a_message_of_many_frames_closes_its_connection_and_says_why(server_factory):
    srv = server_factory().wait_ready()
    ctx = zmq.Context.instance()
    watched = zmq.EVENT_CONNECTED | zmq.EVENT_DISCONNECTED

    def watched_dealer():
        d = ctx.socket(zmq.DEALER)
        d.setsockopt(zmq.LINGER, 0)
        return d, d.get_monitor_socket(watched)  # before it connects

    def events_until(mon, event, seconds=10.0):
        seen = []
        deadline = time.monotonic() + seconds
        while event not in seen and mon.poll(max(1, int(1000 * (deadline - time.monotonic())))):
            seen.append(zmq.utils.monitor.recv_monitor_message(mon)["event"])
        return seen

    s, events = watched_dealer()
    s.connect(srv.endpoint)
    try:
        assert events_until(events, zmq.EVENT_CONNECTED)[-1] == zmq.EVENT_CONNECTED
        s.send_multipart([b"\x01" * 1000] * 20)
        assert zmq.EVENT_DISCONNECTED in events_until(events, zmq.EVENT_DISCONNECTED)  # the server ends it
        while s.poll(200):  # the error reply, where it got out before the connection closed
            assert P.decode_reply(s.recv())["error"]["class"] == "ProtocolError"
        # one bad message costs its own connection only: a new one from here is served at once
        # (a flood of them is refused a while: test_abuse_faces)
        with LFA(srv.endpoint, timeout=10, retries=0) as lfa:
            assert lfa.identify()["simulated"]
    finally:
        s.disable_monitor()
        events.close(linger=0)
        s.close(linger=0)
    log = srv.log()
    assert "a message of 20 frames (a request is one frame" in log  # the server's log says why
    assert "new connections refused" not in log


# -- low ------------------------------------------------------------------------------------------
def test_an_ipv6_loopback_bind_keeps_its_brackets(server_factory):
    from lfa_sim.device.zmq.admission import data_endpoint_for

    assert data_endpoint_for("tcp://[::1]:5555") == "tcp://[::1]:5556"
    try:
        ports = free_ports(family=socket.AF_INET6, host="::1")
    except OSError:
        pytest.skip("this machine has no IPv6 loopback")
    srv = ServerProcess(speed="realtime", host="::1", connect_host="::1", ports=ports)
    try:
        srv.wait_ready()
        with LFA(srv.endpoint, timeout=10) as lfa:
            assert lfa.identify()["data_endpoint"] == f"tcp://[::1]:{ports[1]}"
            assert lfa.acquire(seconds=0.1)["normal_force"].size == 1000
    finally:
        srv.stop()


def test_serve_names_the_flag_that_is_wrong(tmp_path):
    def serve(*args):
        return subprocess.run(
            [sys.executable, "-m", "lfa_sim.cli", "serve", *args], capture_output=True, text=True
        )

    r = serve("--data-bind", "nonsense")
    assert r.returncode == 2 and "--data-bind" in r.stderr
    existing = tmp_path / "old.h5"
    existing.write_bytes(b"data")
    r = serve("--record", str(existing))
    assert r.returncode == 2 and "--overwrite" in r.stderr and existing.read_bytes() == b"data"


def test_a_removed_client_key_is_no_longer_admitted(server_factory, tmp_path):
    keys, clients = tmp_path / "keys", tmp_path / "clients"
    for name in ("server", "alice"):
        subprocess.run([sys.executable, "-m", "lfa_sim.cli", "keys", str(keys), "--name", name], check=True)
    clients.mkdir()
    os.link(keys / "alice.key", clients / "alice.key")
    srv = server_factory("--server-key", str(keys / "server.key_secret"), "--client-keys", str(clients),
                         speed="realtime")  # fmt: skip
    creds = dict(server_public_key=str(keys / "server.key"), client_key=str(keys / "alice.key_secret"))
    srv.wait_ready(**creds)
    (clients / "alice.key").unlink()
    time.sleep(3.0)  # the folder is read again every 2 s
    with LFA(srv.endpoint, timeout=2, **creds) as lfa:
        with pytest.raises(LFAError) as err:
            lfa.identify()
        assert err.value.error_class == "Timeout" and "CurveZMQ" in err.value.text


def test_small_protocol_misuses_are_refused(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    s = dealer(srv.endpoint)
    try:
        tok = ask(s, "lease", 1, value="acquire")["value"]["token"]
        args = {"lateral_sensitivity": "5e4", "normal_sensitivity": True, "cross_nl": 0.004}
        bad = ask(s, "do", 2, name="load_calibration", client=tok, args=args)
        assert not bad["ok"] and bad["error"]["class"] == "WrongType"
        stale = ask(s, "lease", 3, value="release", client="not-the-token")
        assert not stale["ok"] and stale["error"]["class"] == "NotControlling"
        assert ask(s, "lease", 4, value="release", client=tok)["ok"]
    finally:
        s.close(linger=0)


def test_serving_is_announced_once_the_instrument_answers(server_factory):
    srv = server_factory(speed="realtime")
    deadline = time.monotonic() + 120
    while "serving" not in srv.log():
        assert time.monotonic() < deadline and srv.proc.poll() is None
        time.sleep(0.05)
    log = srv.log()
    assert log.index("loading" if "loading" in log else "compiling") < log.index("serving")
    with LFA(srv.endpoint, timeout=2.0, retries=0) as lfa:  # answers at once, no compile wait
        assert lfa.identify()["simulated"]


def test_a_scene_too_heavy_for_real_time_is_reported(server_factory):
    srv = server_factory(speed="10000").wait_ready()
    deadline = time.monotonic() + 60
    while "cannot keep" not in srv.log():
        assert time.monotonic() < deadline
        time.sleep(0.5)


def test_the_refused_addresses_stay_bounded(monkeypatch):
    # an attacker rotating its addresses cannot grow the refusal list without bound: past
    # PEERS entries, the expired ones are forgotten before a new one is added
    from types import SimpleNamespace

    from lfa_sim.device.zmq import admission as server

    peer = {"address": None}
    monkeypatch.setattr(server, "connection_of", lambda frame: (3, (peer["address"], 4000)))
    monkeypatch.setattr(server, "drop_connection", lambda conn: True)
    logged = []
    srv = SimpleNamespace(
        zap=object(), _refused={}, _bad={}, _dropped=0, _dropped_logged=-1e9, _log=logged.append
    )
    frames = [b"id", b"a", b"b"]
    for i in range(3 * server.PEERS):
        peer["address"] = f"10.0.{i // 256}.{i % 256}"
        for _ in range(server.FLOOD_MESSAGES):  # a flood from each address: each is refused
            server.Admission._drop_many_frames(srv, frames, now=i * server.REFUSE_AFTER_MANY_FRAMES / 100)
    assert len(srv._refused) <= server.PEERS and len(srv._bad) <= server.PEERS
    assert peer["address"] in srv._refused  # the latest is refused
    assert any("refused for" in line for line in logged)
