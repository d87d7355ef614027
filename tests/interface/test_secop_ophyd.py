"""Bluesky over SECoP: secop-ophyd (in a venv of its own, ``clients/secop-ophyd.txt`` says why)
runs list_scans over the drive speed against a real node, as a lab user would."""

import json
import subprocess

import pytest

from .conftest import CLIENTS, free_ports

SPEEDS = [5e-6, 12e-6, 28e-6]


def scans(python: str, port: int, cwd, n: int) -> dict:
    cmd = [python, str(CLIENTS / "secop_ophyd_scans.py"), "--port", str(port), "--scans", str(n)]
    r = subprocess.run([*cmd, "--speeds", *map(str, SPEEDS)], capture_output=True, text=True, cwd=cwd)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def check_moving(scan: list):
    """Each point of a scan recorded the stage at its target speed."""
    assert [e["drive_speed-target"] for e in scan] == pytest.approx(SPEEDS)
    for e in scan:
        assert e["drive_speed"] == pytest.approx(e["drive_speed-target"], rel=0.05), scan


@pytest.mark.parametrize("speed", ["realtime", "max"])
def test_consecutive_list_scans_over_the_drive_speed_record_the_stage_moving(
    server_factory, secop_ophyd_python, tmp_path, speed
):
    port = free_ports(1)[0]
    srv = server_factory("--secop", f"127.0.0.1:{port}", speed=speed).wait_ready()
    out = scans(secop_ophyd_python, port, tmp_path, n=2 if speed == "realtime" else 1)
    print("secop-ophyd ran with", out["versions"])
    # the RunEngine sent drive_speed:stop at the end of the first scan: the second still moves
    for scan in out["scans"]:
        check_moving(scan)
    assert "reads too slowly" not in srv.log()  # no client dropped, at max neither
