"""The SECoP node, the lfa-zmq/1.1 features, the driver and the limits against hostile and faulty
clients, each attack against a real server; each test fails on the server and driver before the
fix (an earlier round's attacks are in test_abuse.py)."""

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
import pytest
from lfa_driver import LFA, LFAError, NoServer, SessionChanged

from tests.interface.conftest import ServerProcess, free_ports
from tests.interface.test_abuse import dealer


def secop_server(server_factory, *extra, speed="realtime", **kw):
    port = free_ports(1)[0]
    srv = server_factory("--secop", f"127.0.0.1:{port}", *extra, speed=speed, **kw).wait_ready()
    return srv, port


def line_client(port, timeout=10):
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    return s, s.makefile("rwb")


def ask(f, text: str) -> str:
    f.write(text.encode() + b"\n")
    f.flush()
    while (x := f.readline().decode().rstrip("\n")).startswith("update "):
        pass
    return x


def open_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


# -- 1. out of file descriptors
def test_a_secop_connection_out_of_descriptors_is_refused_and_the_server_lives(server_factory):
    state = {}

    def few_descriptors():
        resource.setrlimit(resource.RLIMIT_NOFILE, (state["limit"], state["limit"]))

    probe, port = secop_server(server_factory)
    state["limit"] = open_fds(probe.proc.pid) + 12  # what it needs, and a few connections more
    probe.stop()
    srv, port = secop_server(server_factory, preexec_fn=few_descriptors)
    dealers = []
    try:
        for _ in range(40):  # every descriptor the server has left, taken by ZeroMQ connections
            d = dealer(srv.endpoint)
            d.send(P.encode_request(P.Request(id=1, op="ping")))
            dealers.append(d)
        time.sleep(1.0)
        s = socket.create_connection(("127.0.0.1", port), timeout=10)  # the kernel's backlog takes it
        time.sleep(1.0)
        assert srv.proc.poll() is None, srv.log()
        assert "out of file descriptors" in srv.log()
    finally:
        for d in dealers:
            d.close(linger=0)
    # descriptors free again: the waiting connection was either told why it was refused, or is
    # served now; and the server serves as before
    s.settimeout(20)
    f = s.makefile("rwb")
    f.write(b"*IDN?\n")
    f.flush()
    answer = f.readline()
    assert answer.startswith(b"ISSE&SINE2020") or b"error_closed" in answer
    s.close()
    with LFA(srv.endpoint, timeout=10) as lfa:
        assert lfa.identify()["simulated"]
    s, f = line_client(port)
    assert ask(f, "*IDN?").startswith("ISSE&SINE2020")
    s.close()


# -- 2. one budget for every face
def _flood(port, stop, counts, line):
    s = socket.create_connection(("127.0.0.1", port))
    s.setblocking(False)
    chunk = line * (65536 // len(line))
    got = 0
    while not stop.is_set():
        try:
            s.send(chunk)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            break
        try:
            data = s.recv(1 << 20)
            if not data:
                break
            got += data.count(b"\n")
        except (BlockingIOError, InterruptedError):
            time.sleep(0.001)
        except OSError:
            break
    counts.append(got)
    s.close()


def test_secop_floods_cannot_starve_the_clock_or_the_controller(server_factory):
    srv, port = secop_server(server_factory)
    stop, counts = threading.Event(), []
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        lfa.approach(normal_force=5e-3)
        lfa.set_drive_speed(10e-6)
        lfa.start()
        floods = [threading.Thread(target=_flood, args=(port, stop, counts, line))
                  for line in (b"activate\n", b"ping x\n", b"activate\n", b"ping y\n")]  # fmt: skip
        w0 = time.monotonic()
        for th in floods:
            th.start()
        time.sleep(4.0)
        st = lfa.status()  # the controller is answered, its lease held: no fault
        stop.set()
        for th in floods:
            th.join()
        assert not st["fault"] and st["state"] == "sliding", st
        lfa.stop()
    # each flooding connection got at most its share: its lines wait for its budget
    # (0.05 s of handling a second: thousands of lines, not the tens of thousands it sent)
    seconds = time.monotonic() - w0
    assert max(counts) < 20_000 * seconds, counts
    assert srv.proc.poll() is None


# -- 3. a lease needs a live client, not an open socket
FROZEN = textwrap.dedent(
    """
    import socket, sys, time
    s = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
    f = s.makefile("rwb")
    for text in ("change normal_force:target 5e-3", "change drive_speed:target 10e-6"):
        f.write(text.encode() + b"\\n"); f.flush(); f.readline()
    print("wrote", flush=True)
    time.sleep(3600)
    """
)


def test_a_frozen_secop_writer_lets_the_lease_lapse(server_factory):
    srv, port = secop_server(server_factory)
    writer = subprocess.Popen([sys.executable, "-c", FROZEN, str(port)], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "wrote"
        with LFA(srv.endpoint, timeout=10) as lfa:
            deadline = time.monotonic() + 60
            while lfa.status()["state"] not in ("sliding", "in_contact"):
                assert time.monotonic() < deadline
                time.sleep(0.05)
            writer.send_signal(signal.SIGSTOP)  # frozen, its socket open
            while not lfa.status()["fault"]:  # its lease lapses: the instrument goes safe
                assert time.monotonic() < deadline + 60, "the frozen writer kept the lease"
                time.sleep(0.1)
            assert "lease lapsed" in lfa.status()["fault"]
            with lfa.control():  # and another client can take the instrument
                assert lfa.status()["controlled"]
    finally:
        writer.send_signal(signal.SIGCONT)
        writer.kill()
        writer.wait()
        writer.stdout.close()


def test_idle_secop_connections_are_closed_and_one_address_cannot_take_every_place(server_factory):
    from lfa_sim.device.secop.shell import MAX_CLIENTS, PER_ADDRESS

    srv, port = secop_server(server_factory, "--secop-idle", "2")
    idle = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in range(PER_ADDRESS)]
    extra = socket.create_connection(("127.0.0.1", port), timeout=10)
    assert b"error_closed" in extra.recv(4096)  # over the address's share: told why
    extra.close()
    assert PER_ADDRESS < MAX_CLIENTS
    for s in idle:  # closed once idle, each told why
        s.settimeout(30)
        assert b"no request and no updates read" in s.recv(4096)
        s.close()
    s, f = line_client(port)
    assert ask(f, "*IDN?").startswith("ISSE&SINE2020")  # a place again
    s.close()


# -- 4. shared tables bounded per peer and freed when the peer goes
def test_no_observer_can_fill_the_wait_table_for_everyone(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa:
        far = lfa.status()["time"] + 1e5
    attackers = [dealer(srv.endpoint) for _ in range(80)]
    try:
        for i, d in enumerate(attackers):
            for j in range(16):
                d.send(P.encode_request(P.Request(id=j, op="wait_until", value=far + i)))
        time.sleep(1.0)
        with LFA(srv.endpoint, timeout=10) as lfa:  # a bystander's wait is taken, and returns
            t = lfa.status()["time"]
            assert lfa.wait_until(t + 0.3) >= t + 0.3
            with lfa.control():  # the controller's too
                assert lfa.wait_until(t + 0.6) >= t + 0.6
        # a client over its own share is told that it is its own
        d = attackers[0]
        d.send(P.encode_request(P.Request(id=99, op="wait_until", value=far)))
        deadline = time.monotonic() + 10
        while True:
            assert d.poll(10_000) and time.monotonic() < deadline
            msg = P.decode_reply(d.recv())
            if msg["id"] == 99:
                break
        assert (
            msg["error"]["class"] == "IsBusy" and "this client has 16 waits pending" in msg["error"]["text"]
        )
    finally:
        for d in attackers:
            d.close(linger=0)


# -- 5. a bad message costs its own connection, never its neighbours'
def test_one_message_of_many_frames_refuses_no_neighbour(server_factory):
    srv = server_factory().wait_ready()
    for _ in range(3):  # one every so often, as a buggy client would
        d = dealer(srv.endpoint)
        d.send_multipart([b"\x01" * 100] * 3)
        time.sleep(0.3)
        d.close(linger=0)
        with LFA(srv.endpoint, timeout=5, retries=0) as lfa:  # a fresh client is served at once
            assert lfa.identify()["simulated"]


def test_a_driver_made_during_a_refusal_works_once_it_ends(server_factory):
    from lfa_sim.device.zmq.admission import FLOOD_MESSAGES, REFUSE_AFTER_MANY_FRAMES

    srv = server_factory().wait_ready()
    for _ in range(FLOOD_MESSAGES + 2):  # a flood of bad messages: the address is refused a while
        d = dealer(srv.endpoint)
        d.send_multipart([b"\x01" * 100] * 3)
        time.sleep(0.05)
        d.close(linger=0)
    lfa = LFA(srv.endpoint, timeout=REFUSE_AFTER_MANY_FRAMES + 8.0)  # made while refused
    try:
        assert lfa.identify()["simulated"]  # its socket is made anew and gets through
    finally:
        lfa.close()
    assert "its new connections refused" in srv.log()


# -- 6. the threaded driver
def test_a_long_wait_in_one_thread_does_not_block_another(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=2) as lfa:
        t = lfa.status()["time"]
        waited = []
        th = threading.Thread(target=lambda: waited.append(lfa.wait_until(t + 6.0)))
        th.start()
        time.sleep(0.5)
        for _ in range(5):
            assert lfa.status()["state"]  # answered, not NoServer
        th.join()
        assert waited and waited[0] >= t + 6.0


# -- 7. a legal rate the ring and fetch can hold
def test_the_fastest_legal_rate_is_held_in_bytes_and_fetched_in_pieces(server_factory, tmp_path):
    scene = tmp_path / "fast.toml"
    scene.write_text("[daq]\nsample_rate = 1e6\n")
    r = subprocess.run(
        [sys.executable, "-m", "lfa_sim.cli", "serve", str(scene)], capture_output=True, text=True
    )
    assert r.returncode == 2 and "daq.sample_rate" in r.stderr and "Traceback" not in r.stderr
    scene.write_text("[daq]\nsample_rate = 1e5\n")
    srv = server_factory(scene=str(scene), speed="max").wait_ready()
    with LFA(srv.endpoint, timeout=30) as lfa, lfa.control():
        t0 = lfa.status()["time"]
        lfa.wait_until(t0 + 40.0)  # at max: the ring fills with blocks of 0.72 MB
        start = lfa.status()["time"] - 25.0
        d = lfa.acquire(2.0, start=start)  # 250 blocks back: fetched in pieces under 48 MiB
        assert d["normal_force"].size == 200_000 and d["time"][0] >= start
    assert srv.rss < 900 << 20, srv.rss  # the ring bounded in bytes


# -- 8. the low items
def test_waits_follow_instrument_time_and_the_session(server_factory):
    ports = free_ports()
    srv = server_factory(speed="realtime", ports=ports).wait_ready()
    with LFA(srv.endpoint, timeout=2) as lfa:
        with lfa.control():
            lfa.do("sim.time_scale", factor=0.5)
            t = lfa.status()["time"]
            assert lfa.wait_until(t + 4.0) >= t + 4.0  # 8 s of wall time at half speed
        # a restart on the same ports is another session, not another clock to wait on
        t = lfa.status()["time"]
        out = []

        def wait():
            try:
                out.append(lfa.wait_until(t + 120.0))
            except LFAError as exc:
                out.append(exc)

        th = threading.Thread(target=wait)
        th.start()
        time.sleep(1.0)
        srv.stop()
        srv2 = ServerProcess(speed="realtime", ports=ports).wait_ready()
        try:
            th.join()
            assert isinstance(out[0], SessionChanged), out
        finally:
            srv2.stop()


def test_a_dead_server_is_noticed_during_a_wait_by_what_it_stops_answering(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint, timeout=2) as lfa:
        t = lfa.status()["time"]
        out = []
        th = threading.Thread(target=lambda: out.append(pytest.raises(NoServer, lfa.wait_until, t + 600.0)))
        th.start()
        time.sleep(1.0)
        srv.proc.kill()
        th.join()
        assert "within 2 s to identify" in str(out[0].value)  # the check that it lives, as said


def test_the_small_items(server_factory, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scenes / "escape.toml").symlink_to("/etc/hostname")
    (scenes / "huge.toml").write_text("# " + "x" * (70 << 10) + "\n")
    record = tmp_path / "operator.h5"
    srv = server_factory("--data-dir", str(data), "--scenes", str(scenes), "--record", str(record),
                         speed="realtime").wait_ready()  # fmt: skip
    with LFA(srv.endpoint, timeout=10) as lfa:
        with pytest.raises(LFAError) as err:  # an acquisition's start is bounded
            lfa.acquire(0.1, start=1e9)
        assert err.value.error_class == "RangeError"
        with lfa.control():
            # the operator's recording is not a client's to end
            with pytest.raises(LFAError, match="--record"):
                lfa.stop_recording()
            assert lfa.status()["recording"]["file"] == str(record)
            # a scene folder's links and oversized files are refused, their content not echoed
            for name in ("escape", "huge"):
                with pytest.raises(LFAError) as err:
                    lfa.do("sim.load_scene", scene=name)
                assert err.value.error_class == "RangeError" and "xxxx" not in err.value.text
            # a scene as TOML text up to the 12 000 characters described
            text = "[operating]\nnormal_force = 5e-3\n" + "# a comment\n" * 900
            assert 4096 < len(text) < 12_000
            lfa.do("sim.load_scene", toml=text)
            # fault texts keep no control characters
            lfa.do("sim.inject_fault", text="broken\x1b[2J\x00 here")
            fault = lfa.status()["fault"]
            assert fault.isprintable() and "broken" in fault
    lfa.close()
    with pytest.raises(LFAError, match="closed"):  # a closed driver says so
        lfa.status()
    time.sleep(1.5)  # a whole second more is written
    with h5py.File(record, "r", libver="latest", swmr=True) as f:  # still written after all that
        entries = [k for k in f if k.startswith("entry")]
        assert len(entries) >= 2  # the scene loaded began an entry of its own
        assert any(f[e]["instrument/lateral_force/value"].shape[0] > 0 for e in entries)


def test_a_failed_record_leaves_no_file_to_take_its_name(server_factory, tmp_path):
    def tiny_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (1024, 1024))  # no HDF5 file fits

    data = tmp_path / "data"
    data.mkdir()
    srv = server_factory("--data-dir", str(data), speed="realtime", preexec_fn=tiny_files).wait_ready()
    with LFA(srv.endpoint, timeout=10) as lfa, lfa.control():
        with pytest.raises(LFAError):
            lfa.record("attempt")
        assert not (data / "attempt.h5").exists()
