"""The acquisition scripts leave the instrument safe on every way out, keep what they recorded,
never overwrite an earlier run's files unasked, and the device's busy errors say what to do."""

import json
import signal
import subprocess
import sys
import time

import h5py
import pytest
from lfa_driver import LFA, LFAError

from tests.interface.conftest import ServerProcess
from tests.scripts.test_scripts import SCRIPTS


@pytest.fixture(scope="module")
def server():
    srv = ServerProcess(speed="max").wait_ready()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def realtime():
    """A server at real time: a script's progress can be followed by the instrument's clock."""
    srv = ServerProcess(speed="realtime").wait_ready()
    yield srv
    srv.stop()


def script(server, name, tmp_path, *args, stem="out"):
    cmd = [sys.executable, str(SCRIPTS / name), "--endpoint", server.endpoint, "--out", str(tmp_path / stem)]
    return [*cmd, "--quiet", *args]


def safe(server):
    """The instrument as a script must leave it: retracted, not sliding, nobody in control."""
    with LFA(server.endpoint) as lfa:
        deadline = time.monotonic() + 60
        while (st := lfa.status())["controlled"] and time.monotonic() < deadline:
            time.sleep(0.05)  # the lease is given back as the script's process ends
        assert st["state"] == "idle" and not st["controlled"], st


def sliding_since(server) -> float:
    """Wait until the instrument slides; the instrument time then (s)."""
    with LFA(server.endpoint) as lfa:
        while (st := lfa.status())["state"] != "sliding":
            time.sleep(0.02)
        return float(st["time"])


def until_instrument_time(server, t: float):
    """Wait until the instrument's clock reaches ``t`` (s): the point in a script's run where it
    is interrupted, by instrument time, whatever the machine's speed (at real time)."""
    with LFA(server.endpoint) as lfa:
        while float(lfa.status()["time"]) < t:
            time.sleep(0.02)


def test_an_error_after_the_lease_was_taken_leaves_the_tip_retracted(server, tmp_path):
    # the drive speed is the instrument's to check: refused after the approach, under the lease
    r = subprocess.run(script(server, "record_trace.py", tmp_path, "--drive-speed", "1"),
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "drive_speed" in lines[0], r.stderr
    assert lines[0].endswith("the stage was stopped and the tip retracted")
    safe(server)


@pytest.mark.parametrize(
    "sig,status,why", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_while_recording_keeps_what_was_recorded(realtime, tmp_path, sig, status, why):
    server = realtime
    proc = subprocess.Popen(
        script(server, "record_trace.py", tmp_path, "--settle", "1", "--seconds", "3000"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    until_instrument_time(server, sliding_since(server) + 3.5)  # 1 s settling, seconds of recording
    proc.send_signal(sig)
    out, err = proc.communicate()
    assert proc.returncode == status, err
    assert err.strip().startswith(why) and "samples kept in" in err and "the tip retracted" in err, err
    with h5py.File(tmp_path / "out.h5", "r") as f:  # readable, with its end marked
        n = f["entry/instrument/lateral_force/value"].shape[0]
        note = json.loads(f["entry/note/data"][()])
    assert n >= 10_000 and n % 1000 == 0  # whole blocks
    assert note["complete"] is False and note["end"].startswith(why)
    safe(server)


def test_a_script_interrupted_between_points_keeps_the_points(server, tmp_path):
    proc = subprocess.Popen(
        script(server, "friction_curve.py", tmp_path, "--speeds", "2e-6", "4e-6", "8e-6", "--settle", "40",
               "--seconds", "20"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    with LFA(server.endpoint) as lfa:  # the first point is done once the second speed is set
        while lfa.read("drive_speed") != 4e-6:
            time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate()
    assert proc.returncode == 130 and "speeds kept in" in err, err
    with h5py.File(tmp_path / "out.h5", "r") as f:
        assert f["entry/data/drive_speed"][()].tolist()[:1] == [2e-6]
        assert json.loads(f["entry/note/data"][()])["complete"] is False
    safe(server)


def test_no_output_is_overwritten_unasked(server, tmp_path):
    (tmp_path / "out.h5").write_bytes(b"an earlier run's file")
    r = subprocess.run(script(server, "friction_curve.py", tmp_path), capture_output=True, text=True)
    assert r.returncode == 2 and "out.h5 exists" in r.stderr and "--overwrite" in r.stderr
    assert (tmp_path / "out.h5").read_bytes() == b"an earlier run's file"
    r = subprocess.run(
        script(server, "friction_curve.py", tmp_path, "--overwrite", "--speeds", "5e-6", "--settle", "2",
               "--seconds", "1"),
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "out.h5", "r") as f:
        assert json.loads(f["entry/note/data"][()])["complete"] is True
    safe(server)


def test_stay_leaves_the_tip_in_contact_with_the_stage_stopped(server, tmp_path):
    r = subprocess.run(
        script(server, "friction_curve.py", tmp_path, "--stay", "--speeds", "5e-6", "--settle", "2",
               "--seconds", "1"),
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    with LFA(server.endpoint) as lfa:
        assert lfa.status()["state"] == "in_contact"
        # and the next run is told what to do first
        with lfa.control():
            with pytest.raises(LFAError, match="retract first"):
                lfa.do("approach", normal_force=1e-3)
            lfa.retract()


def test_the_bluesky_plans_end_with_the_tip_retracted(tmp_path):
    srv = ServerProcess("--data-dir", str(tmp_path), speed="max").wait_ready()
    try:
        cmd = [
            sys.executable,
            str(SCRIPTS / "bluesky_plans.py"),
            "friction-curve",
            "--endpoint",
            srv.endpoint,
        ]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        safe(srv)
    finally:
        srv.stop()
