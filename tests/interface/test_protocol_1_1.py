"""lfa-zmq/1.1 beside 1.0 on one server: time stamps, events, wait_until, acquire from a time,
recording over the protocol; the drivers under concurrency (threads, asyncio)."""

import asyncio
import threading
import time

import h5py
import msgpack
import numpy as np
import pytest
import zmq
from lfa_driver import LFA, LFAError
from lfa_driver.aio import AsyncLFA


def raw(endpoint, msg):
    s = zmq.Context.instance().socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(endpoint)
    try:
        s.send(msgpack.packb(msg))
        assert s.poll(10_000)
        return msgpack.unpackb(s.recv())
    finally:
        s.close()


def test_a_1_0_client_and_a_1_1_client_on_one_server(server_factory):
    srv = server_factory(speed="max").wait_ready()
    # a 1.0 client's reply has exactly the 1.0 keys and version
    r = raw(srv.endpoint, {"v": "lfa-zmq/1.0", "id": 1, "op": "status"})
    assert r["v"] == "lfa-zmq/1.0" and set(r) == {"v", "id", "ok", "value"}
    r = raw(srv.endpoint, {"v": "lfa-zmq/1.0", "id": 2, "op": "wait_until", "value": 1.0})
    assert r["v"] == "lfa-zmq/1.0" and not r["ok"] and r["error"]["class"] == "NoSuchCommand"
    with LFA(srv.endpoint, protocol="lfa-zmq/1.0") as old, LFA(srv.endpoint) as new:
        assert old.identify()["protocol"] == "lfa-zmq/1.0" and "versions" not in old.identify()
        assert new.identify()["protocol"] == "lfa-zmq/1.2"
        assert set(new.identify()["versions"]) == {"lfa-zmq/1.0", "lfa-zmq/1.1", "lfa-zmq/1.2"}
        assert old.describe()["commands"]["approach"] == ["idle"]
        approach = new.describe()["commands"]["approach"]
        assert approach["states"] == ["idle"] and approach["args"]["normal_force"]["units"] == "N"
        assert new.describe()["normal_force_setpoint"]["precision"] >= 5
        with pytest.raises(LFAError):
            old.wait_until(1.0)
        # both read the same blocks
        a, b = old.acquire(0.3), new.acquire(0.3)
        assert a["normal_force"].size == b["normal_force"].size == 3000


def test_reads_carry_times_waits_and_acquires_from_an_instrument_time(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint) as lfa:
        value, t, wall = lfa.read_timed("drive_speed")
        assert value == pytest.approx(28e-6) and t > 0 and abs(wall - time.time()) < 5
        target = t + 0.5
        reached = lfa.wait_until(target)
        assert reached >= target
        assert lfa.status()["time"] >= target
        # from a moment in the past (the ring) and one ahead (waited for): the samples at those times
        past = lfa.acquire(0.25, start=target - 0.3)
        assert past["time"][0] == pytest.approx(target - 0.3, abs=1e-4) and past["time"].size == 2500
        again = lfa.acquire(0.1, start=target - 0.2)
        i = int(round((target - 0.2 - past["time"][0]) * 1e4))
        assert np.array_equal(again["normal_force"], past["normal_force"][i : i + 1000])
        now = lfa.status()["time"]
        ahead = lfa.acquire(0.1, start=now + 0.35)
        assert ahead["time"][0] == pytest.approx(now + 0.35, abs=1e-4)


def test_changes_are_published_as_events(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    with LFA(srv.endpoint) as lfa:
        seen = []
        ev = lfa.events(timeout=10)

        def listen():
            for e in ev:
                seen.append(e)
                if e["name"] == "drive_speed":
                    return

        th = threading.Thread(target=listen)
        th.start()
        time.sleep(0.5)  # the subscription reaches the server
        with lfa.control():
            lfa.set_drive_speed(12e-6)
        th.join(20)
        names = [e["name"] for e in seen]
        assert "controlled" in names and "drive_speed" in names
        e = next(e for e in seen if e["name"] == "drive_speed")
        assert e["value"] == 12e-6 and e["t"] > 0 and e["wall"] > 0


def test_recording_over_the_protocol_into_the_data_folder(server_factory, tmp_path):
    srv = server_factory("--data-dir", str(tmp_path), speed="realtime").wait_ready()
    with LFA(srv.endpoint) as lfa, lfa.control():
        with pytest.raises(LFAError) as err:
            lfa.record("../escape")
        assert err.value.error_class == "WrongType"
        rec = lfa.record("run1")
        assert rec["file"] == "run1.h5" and rec["entry"] == "entry"
        assert lfa.status()["recording"]["file"].endswith("run1.h5")
        with pytest.raises(LFAError):
            lfa.record("run2")  # one at a time
        time.sleep(1.5)
        done = lfa.stop_recording()
        assert done["entries"] == ["entry"] and not done["error"]
        with pytest.raises(LFAError):
            lfa.record("run1")  # the name is taken
    with h5py.File(tmp_path / "run1.h5", "r") as f:
        assert f["entry/instrument/normal_force/value"].shape[0] >= 10_000


def test_one_driver_shared_by_eight_threads(server_factory):
    srv = server_factory(speed="max").wait_ready()
    lfa = LFA(srv.endpoint, timeout=10)
    wrong, tokens = [], set()

    def work(k):
        for j in range(10):
            with lfa.control():  # nested and concurrent: one lease
                tokens.add(lfa._token)
                lfa.change("drive_speed", (k * 10 + j + 1) * 1e-7)  # a write: needs the lease
                if lfa.read("sample_rate") != 1e4 or lfa.status()["state"] != "idle":
                    wrong.append((k, j))

    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    with lfa.control():  # held across: the threads share it
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
    assert not wrong and len(tokens) == 1
    assert not lfa.status()["controlled"]  # released by the last one out
    lfa.close()


def test_fifty_coroutines_on_one_async_driver(server_factory):
    srv = server_factory(speed="max").wait_ready()

    async def main():
        async with AsyncLFA(srv.endpoint, timeout=10) as lfa:
            names = ["sample_rate", "drive_speed", "normal_force_setpoint", "state", "piezo_range"]
            expected = {n: await lfa.read(n) for n in names}

            async def one(i):
                n = names[i % len(names)]
                async with lfa.control():
                    got = await lfa.read(n)
                    token = lfa._token
                return n, got, token

            results = await asyncio.gather(*(one(i) for i in range(50)))
            wrong = [(n, g) for n, g, _ in results if g != expected[n]]
            tokens = {t for _, _, t in results}
            data = await lfa.acquire(0.2)
            status = await lfa.status()
            return wrong, tokens, data, status

    wrong, tokens, data, status = asyncio.run(main())
    assert not wrong and len(tokens) == 1
    assert data["normal_force"].size == 2000
    assert not status["controlled"]
