"""The ophyd-async devices under a RunEngine, against a real server at --speed max; every
document schema-checked; the trace's file read back; the mock device with no server."""

import subprocess
import sys
import time
from pathlib import Path

import bluesky.plans as bp
import h5py
import numpy as np
import pytest
from bluesky import RunEngine
from lfa_driver import LFA
from lfa_ophyd import LFADevice
from ophyd_async.core import init_devices

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import bluesky_plans as plans  # noqa: E402


@pytest.fixture
def session(server_factory, tmp_path):
    srv = server_factory("--data-dir", str(tmp_path), speed="max").wait_ready()
    RE = RunEngine({})  # noqa: N806
    docs: list = []
    RE.subscribe(plans.validated(docs))  # raises on any document event-model's schemas refuse
    with init_devices():
        lfa = LFADevice(srv.endpoint, name="lfa")
    yield srv, RE, docs, lfa, tmp_path


def names(docs):
    return [n for n, _ in docs]


def test_count_reads_the_device_with_units_limits_and_sources(session):
    srv, RE, docs, lfa, _ = session
    RE(bp.count([lfa], num=2))
    assert names(docs).count("event") == 2 and names(docs)[-1] == "stop"
    desc = next(d for n, d in docs if n == "descriptor")["data_keys"]
    sp = desc["lfa-normal_force-setpoint"]
    assert (
        sp["units"] == "N"
        and sp["source"].startswith("lfa-zmq://127.0.0.1:")
        and sp["source"].endswith("/normal_force_setpoint")
    )
    assert sp["limits"]["control"]["high"] > sp["limits"]["control"]["low"] > 0 and sp["precision"] >= 5
    assert desc["lfa-lateral_force_mean"]["units"] == "N"


#: a blunt tip: steady sliding at 8 mN down to 2 um/s (Eq. 26's boundary there is 38 mN), where
#: the load's wander under the loop (tens of uN from the heads' 1/f noise and the tare) is a
#: small part of it; at 1 mN on fig6 two runs' means differ by 1-2% from that alone
BLUNT = "[contact]\nR = 50e-6\n"


def test_the_friction_curve_through_bluesky_matches_the_script(server_factory, tmp_path):
    scene = tmp_path / "blunt.toml"
    scene.write_text(BLUNT)
    srv = server_factory(scene=str(scene), speed="max").wait_ready()
    speeds = [2e-6, 5e-6, 12e-6, 28e-6]
    stem = tmp_path / "fc"
    script = [sys.executable, str(ROOT / "scripts/friction_curve.py"), "--endpoint", srv.endpoint]
    args = ["--out", str(stem), "--quiet", "--normal-force", "8e-3", "--speeds", *map(str, speeds)]
    r = subprocess.run([*script, *args, "--settle", "40", "--seconds", "10"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with h5py.File(stem.with_suffix(".h5")) as f:
        by_script = f["entry/data/friction_force"][()]
    RE = RunEngine({})  # noqa: N806
    docs: list = []
    RE.subscribe(plans.validated(docs))
    with init_devices():
        lfa = LFADevice(srv.endpoint, name="lfa")
    RE(plans.friction_curve(lfa, speeds, normal_force=8e-3, settle=40.0, window=10.0, settle_travel=0.0))
    events = [d for n, d in docs if n == "event"]
    ours = np.array([e["data"]["lfa-lateral_force_mean"] for e in events])
    assert [e["data"]["lfa-drive_speed-setpoint"] for e in events] == pytest.approx(speeds)
    worst = float(np.max(np.abs(ours / by_script - 1)))
    print(f"friction curve, Bluesky against the script: largest difference {worst:.2%}")
    assert worst < 0.01, (ours, by_script)


def test_a_small_dynamic_map_as_a_grid_scan(session):
    srv, RE, docs, lfa, _ = session
    RE(plans.dynamic_map(lfa, [5e-6, 28e-6], [0.5e-3, 5e-3], settle=2.0, window=1.0))
    events = [d for n, d in docs if n == "event"]
    assert len(events) == 4
    loads = sorted({round(e["data"]["lfa-normal_force-setpoint"], 6) for e in events})
    assert loads == [0.5e-3, 5e-3]
    for e in events:  # each point held its load
        fn = e["data"]["lfa-normal_force-setpoint"]
        assert abs(e["data"]["lfa-normal_force_mean"] - fn) < 0.1 * fn


def test_a_trace_is_a_file_the_documents_point_at_equal_to_what_acquire_returns(session):
    srv, RE, docs, lfa, tmp_path = session
    tick = time.perf_counter()
    RE(plans.trace(lfa, seconds=2.0))
    wall = time.perf_counter() - tick
    resources = {d["data_key"]: d for n, d in docs if n == "stream_resource"}
    datums = [d for n, d in docs if n == "stream_datum"]
    assert set(resources) == {f"lfa-trace-{c}" for c in ("lateral_force", "normal_force", "depth",
                                                         "piezo_extension", "stage_position")}  # fmt: skip
    assert "event" not in names(docs)  # no 10 kHz events through the RunEngine
    res = resources["lfa-trace-lateral_force"]
    n = datums[0]["indices"]["stop"]
    assert n >= 20_000
    path = res["uri"].removeprefix("file://localhost")
    with h5py.File(path, "r") as f:
        fl = f[res["parameters"]["dataset"]][()]
    assert fl.size == n
    with LFA(srv.endpoint) as drv:
        same = drv.acquire(n / 1e4, start=res["parameters"]["t_start"])
    assert np.array_equal(same["lateral_force"], fl)
    print(f"2 s trace through the RunEngine: {wall:.2f} s of wall time")


def test_the_mock_device_runs_plans_without_a_server():
    RE = RunEngine({})  # noqa: N806
    docs: list = []
    RE.subscribe(plans.validated(docs))
    with init_devices(mock=True):
        lfa = LFADevice("127.0.0.1:1", name="lfa")
    RE(bp.list_scan([lfa], lfa.drive_speed, [1e-6, 2e-6, 3e-6]))
    events = [d for n, d in docs if n == "event"]
    assert [e["data"]["lfa-drive_speed-setpoint"] for e in events] == [1e-6, 2e-6, 3e-6]
