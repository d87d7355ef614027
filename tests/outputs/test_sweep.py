"""Sweeps on dask.distributed: the same numbers as a serial run on any number of workers, against
a LocalCluster and against a scheduler and a worker started as separate processes; a failing point
reported, never fatal; the grid syntax."""

import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from distributed import Client

from lfa_sim.errors import ParameterError
from lfa_sim.outputs import sweep as S

MEASURES = ("regime", "period_s", "lateral_force_mean_N", "lateral_force_std_N", "normal_force_mean_N")


def same(a, b):
    for m in MEASURES:
        if m == "regime":
            assert (a[m].values == b[m].values).all(), m
        else:
            assert np.array_equal(a[m].values, b[m].values, equal_nan=True), m


def test_the_grid_syntax():
    a = S.parse_grid("operating.drive_speed=1e-6..4e-5:8:log")
    assert a.name == "drive_speed" and len(a.values) == 8
    assert a.values[0] == pytest.approx(1e-6) and a.values[-1] == pytest.approx(4e-5)
    assert np.allclose(np.diff(np.log(a.values)), np.log(40) / 7)
    b = S.parse_grid("operating.normal_force=1e-3,2e-3")
    assert b.values == (1e-3, 2e-3)
    for bad in ("nothing=1..2:3", "operating.drive_speed=1..", "operating.drive_speed=0..1e-5:3:log",
                "operating.drive_speed=1e-6..1e-5:0", "operating.drive_speed=1e3,2e3"):  # fmt: skip
        with pytest.raises(ParameterError):
            S.parse_grid(bad)


def test_64_points_on_two_workers_are_the_serial_numbers():
    axes = [
        S.parse_grid("operating.drive_speed=2e-6..40e-6:8:log"),
        S.parse_grid("operating.normal_force=0.5e-3..8e-3:8:log"),
    ]
    opts = S.SweepOptions(duration=0.5, measures=MEASURES, workers=2)
    ds = S.sweep("fig6", axes, opts)
    ref = S.serial("fig6", axes, opts)
    assert ds.sizes == {"drive_speed": 8, "normal_force": 8} and ds.attrs["failed_points"] == 0
    same(ds, ref)
    assert ds["lateral_force_mean_N"].attrs["units"] == "N" and ds["drive_speed"].attrs["units"] == "m/s"


def test_a_failing_point_is_reported_and_the_others_run():
    # an output_low above the loop's output_high (the piezo range) cannot be built
    axes = [S.parse_grid("loop.output_low=0,5e-4")]
    ds = S.sweep("fig6", axes, S.SweepOptions(duration=0.2, measures=MEASURES, workers=1))
    err = ds["error"].values
    assert err[0] == "" and "output_high" in err[1] and ds.attrs["failed_points"] == 1
    assert np.isfinite(ds["lateral_force_mean_N"].values[0]) and np.isnan(
        ds["lateral_force_mean_N"].values[1]
    )


def _port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def test_a_sweep_on_a_scheduler_and_a_worker_of_their_own(tmp_path):
    dask = shutil.which("dask", path=str(__import__("pathlib").Path(sys.executable).parent))
    assert dask, "the dask command comes with distributed"
    port = _port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sched = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet
    )
    worker = None
    try:
        deadline = time.monotonic() + 120
        while True:  # the scheduler listening
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and sched.poll() is None
                time.sleep(0.2)
        args = ["--nworkers", "1", "--nthreads", "1", "--no-dashboard"]
        worker = subprocess.Popen([dask, "worker", address, *args], **quiet)
        with Client(address, timeout="60s") as c:
            c.wait_for_workers(1, timeout=120)
        axes = [
            S.parse_grid("operating.drive_speed=5e-6,28e-6"),
            S.parse_grid("operating.normal_force=1e-3,7.2e-3"),
        ]
        opts = S.SweepOptions(duration=0.5, measures=MEASURES, scheduler=address)
        ds = S.sweep("fig6", axes, opts)
        same(ds, S.serial("fig6", axes, opts))
    finally:
        for p in (worker, sched):
            if p is not None:
                p.terminate()
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()


def test_the_command_writes_a_dataset(tmp_path):
    out = tmp_path / "sweep.nc"
    r = subprocess.run(
        [sys.executable, "-m", "lfa_sim.cli", "sweep", "fig6", "--grid", "operating.drive_speed=5e-6,28e-6",
         "--duration", "0.5", "--workers", "1", "--out", str(out), "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.sizes["drive_speed"] == 2 and ds.attrs["scene"] == "fig6" and "regime" in ds
    ds.close()
    bad = subprocess.run(
        [sys.executable, "-m", "lfa_sim.cli", "sweep", "--grid", "x=1,2"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--grid" in bad.stderr and "Traceback" not in bad.stderr


def test_a_seed_outside_the_schema_is_refused_before_any_point_runs():
    axes = [S.parse_grid("operating.drive_speed=5e-6,28e-6")]
    with pytest.raises(ParameterError, match="--seed"):
        S.serial("fig6", axes, S.SweepOptions(duration=0.1, seed=-1))
