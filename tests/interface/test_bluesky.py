"""The ophyd-async devices under a RunEngine, against a real server at --speed max; every
document schema-checked; the trace's file read back; the mock device with no server."""

import inspect
import subprocess
import sys
import time
from pathlib import Path

import bluesky.plan_stubs as bps
import bluesky.plans as bp
import h5py
import numpy as np
import pytest
from bluesky import RunEngine
from bluesky.callbacks.best_effort import BestEffortCallback
from bluesky.utils import FailedStatus
from lfa_driver import LFA
from lfa_ophyd import LFADevice
from lfa_ophyd import plan_stubs as stubs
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


# -- Bluesky's contracts: what a RunEngine session does with a movable, a nested plan, a slow
# callback, BestEffortCallback, mock mode and the instrument's commands


def status(srv) -> dict:
    with LFA(srv.endpoint) as drv:
        return drv.status()


def test_mv_outside_a_staged_plan_takes_the_lease_and_retract_gives_it_back(session):
    srv, RE, _docs, lfa, _ = session
    RE(bps.mv(lfa.normal_force, 7.2e-3))  # no stage: the device takes the lease for the move
    st = status(srv)
    assert st["state"] == "in_contact" and st["controlled"]
    RE(bps.mv(lfa.drive_speed, 20e-6))
    # the RunEngine called stop() on both movables at the end of each plan: nothing changed
    assert status(srv)["state"] == "sliding" and status(srv)["controlled"]
    RE(stubs.retract(lfa))
    st = status(srv)
    assert st["state"] == "idle" and not st["controlled"] and not st["fault"]  # out of its hands


def test_a_standard_plan_nested_in_a_staged_session_keeps_its_control(session):
    srv, RE, docs, lfa, _ = session

    def measurement():
        yield from bps.stage(lfa, wait=True)
        yield from bps.mv(lfa.normal_force, 7.2e-3)
        yield from bps.mv(lfa.drive_speed.settle, 1.0, lfa.drive_speed.settle_travel, 0.0)
        yield from bps.mv(lfa.drive_speed, 28e-6)
        yield from bp.count([lfa])  # stages and unstages lfa itself
        yield from bps.mv(lfa.normal_force, 6e-3)  # still in control
        yield from stubs.retract(lfa)
        yield from bps.unstage(lfa, wait=True)

    RE(measurement())
    assert names(docs).count("event") == 1
    st = status(srv)
    assert st["state"] == "idle" and not st["controlled"] and not st["fault"]


def test_a_callback_that_blocks_the_loop_for_3_s_lapses_no_lease(session):
    srv, RE, docs, lfa, _ = session

    def slow_writer(name, doc):
        if name == "event":
            time.sleep(3.0)  # blocks the RunEngine's event loop, as a slow HTTP writer did

    RE.subscribe(slow_writer)
    RE(bps.mv(lfa.normal_force, 7.2e-3))
    RE(bps.mv(lfa.drive_speed.settle, 0.5, lfa.drive_speed.settle_travel, 0.0))
    RE(bps.mv(lfa.drive_speed, 10e-6))
    RE(bp.count([lfa], num=2))  # 6 s of a blocked loop, three lease times
    st = status(srv)
    assert not st["fault"] and st["state"] == "sliding" and st["controlled"], st
    RE(stubs.retract(lfa))


def test_best_effort_callback_tables_the_lateral_force(session, capsys):
    srv, RE, _docs, lfa, _ = session
    bec = BestEffortCallback()
    bec.disable_plots()
    RE.subscribe(bec)
    RE(bps.mv(lfa.normal_force, 7.2e-3, lfa.window, 0.2))
    RE(bps.mv(lfa.drive_speed.settle, 0.5, lfa.drive_speed.settle_travel, 0.0))
    RE(bp.list_scan([lfa], lfa.drive_speed, [10e-6, 20e-6]))
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if "lfa-lateral_force_mean" in line)
    assert "lfa-drive_speed-setpoint" in header and "lfa-depth_mean" in header
    assert "KeyError" not in out
    # the plot's axes: the scan's dimension is the drive speed, the hinted means its columns
    assert bec._start_doc["hints"]["dimensions"] == [(["lfa-drive_speed-setpoint"], "primary")]
    RE(stubs.retract(lfa))


def test_the_commands_through_the_device_home_retract_clear_fault(session):
    srv, RE, _docs, lfa, _ = session
    RE(bps.mv(lfa.normal_force, 7.2e-3, lfa.drive_speed.settle, 1.0, lfa.drive_speed.settle_travel, 0.0))
    RE(bps.mv(lfa.drive_speed, 28e-6))
    RE(stubs.retract(lfa))
    with LFA(srv.endpoint) as drv:
        assert drv.status()["state"] == "idle"
        assert drv.read("stage_position") > 20e-6  # it slid
        with drv.control():
            drv.do("sim.inject_fault", text="a test interlock")
        assert drv.status()["state"] == "fault"
    RE(stubs.clear_fault(lfa))
    RE(stubs.home_stage(lfa))
    with LFA(srv.endpoint) as drv:
        deadline = time.monotonic() + 30
        while abs(drv.read("stage_position")) > 1e-7:
            assert time.monotonic() < deadline, "the stage did not come home"
            time.sleep(0.05)
        st = drv.status()
        assert st["state"] == "idle" and not st["fault"] and not st["controlled"]
    RE(stubs.tare(lfa))


def test_stop_halts_a_move_in_progress(server_factory):
    srv = server_factory(speed="realtime").wait_ready()
    RE = RunEngine({})  # noqa: N806
    with init_devices():
        lfa = LFADevice(srv.endpoint, name="lfa")

    outcome = []

    def interrupted():
        yield from bps.abs_set(lfa.normal_force, 7.2e-3, group="f")
        yield from bps.sleep(0.3)  # the approach runs
        try:
            yield from bps.stop(lfa.normal_force)
            yield from bps.wait(group="f")
        except FailedStatus:  # the move's status failed (the RunEngine raises it at once)
            outcome.append("failed")
            return
        outcome.append("done")

    RE(interrupted())
    assert outcome == ["failed"]
    deadline = time.monotonic() + 30
    while status(srv)["state"] != "idle":
        assert status(srv)["state"] in ("retracting", "idle")
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_mock_mode_runs_every_plan_the_fly_scan_included():
    RE = RunEngine({})  # noqa: N806
    docs: list = []
    RE.subscribe(plans.validated(docs))
    with init_devices(mock=True):
        lfa = LFADevice("127.0.0.1:1", name="lfa")
    runs = 3
    # the standard fly plan, where it can declare the flyer's stream (bluesky >= 1.15; before,
    # a flyer of ophyd-async's kind needs a plan that declares it, as plans.trace does)
    if "stream_name" in inspect.signature(bp.fly).parameters:
        RE(bp.fly([lfa.trace], stream_name="trace", collect=True))
        runs += 1
    RE(plans.trace(lfa, seconds=0.5))
    RE(plans.friction_curve(lfa, [1e-6, 2e-6], settle=0.0, window=0.1))
    RE(plans.dynamic_map(lfa, [1e-6, 2e-6], [1e-3, 2e-3], settle=0.0, window=0.1))
    for stub in (stubs.retract, stubs.home_stage, stubs.clear_fault, stubs.tare):
        RE(stub(lfa))
    assert names(docs).count("start") == runs and names(docs).count("stop") == runs
    assert names(docs).count("event") == 2 + 4
