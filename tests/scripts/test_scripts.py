"""Every acquisition script end to end, against a real server at --speed max."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.interface.conftest import ServerProcess

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture(scope="module")
def server():
    srv = ServerProcess(speed="max").wait_ready()
    yield srv
    srv.stop()


def run(server, script, tmp_path, *args):
    stem = tmp_path / script.removesuffix(".py")
    cmd = [
        sys.executable,
        str(SCRIPTS / script),
        "--endpoint",
        server.endpoint,
        "--out",
        str(stem),
        "--quiet",
    ]
    r = subprocess.run([*cmd, *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (stem.with_suffix(".png")).stat().st_size > 10_000
    f = h5py.File(stem.with_suffix(".h5"))
    assert nexus_default_plot(f) is not None  # a NeXus viewer finds what to plot
    return r.stdout, f


def nexus_default_plot(f):
    """The default plot as a NeXus viewer finds it: @default to the NXentry, @default to its
    NXdata, @signal and @axes to datasets of one length, the signal with units."""
    entry = f[f.attrs["default"]]
    assert entry.attrs["NX_class"] == "NXentry"
    data = entry[entry.attrs["default"]]
    assert data.attrs["NX_class"] == "NXdata"
    signal = data[data.attrs["signal"]]
    axes = data.attrs["axes"]
    axis = data[axes if isinstance(axes, str) else axes[0]]
    assert signal.shape[0] == axis.shape[0] and signal.attrs["units"]
    return signal


@pytest.mark.parametrize(
    "script", ["record_trace.py", "friction_curve.py", "dynamic_map.py", "tune_feedback.py", "calibrate.py"]
)
def test_every_script_has_help(script):
    r = subprocess.run([sys.executable, str(SCRIPTS / script), "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--endpoint" in r.stdout and "--out" in r.stdout


def test_record_trace_is_fig6(server, tmp_path):
    out, f = run(server, "record_trace.py", tmp_path, "--settle", "6", "--seconds", "4")
    with f:
        assert "stick-slip" in out
        fl = f["entry/instrument/lateral_force/value"]
        assert fl.shape == (40_000,) and fl.attrs["units"] == "N"
        assert f["entry/instrument/depth/value"].attrs["units"] == "m"
        assert json.loads(f["entry/note/data"][()])["regime"] == "stick-slip"


def test_friction_curve_follows_eq28(server, tmp_path):
    _, f = run(server, "friction_curve.py", tmp_path, "--settle", "4", "--seconds", "2")
    with f:
        ff = f["entry/data/friction_force"][()]
        eq28 = f["entry/data/eq28"][()]
        assert f["entry/data/drive_speed"].attrs["units"] == "m/s"
        assert np.all(np.abs(ff / eq28 - 1) < 0.05)  # steady sliding carries Eq. (28)'s force


def test_dynamic_map_agrees_with_linear_stability_away_from_the_boundary(server, tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("model", SCRIPTS / "model.py")
    model = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(model)
    # loads a factor 3 or more either side of Eq. (26)'s boundary: the map's resolution (a factor
    # 2) and the shift of the default loop's boundary at the higher speeds (up to about 2.5x at
    # 28 um/s, test_engine.test_a_slow_loop_moves_the_stability_boundary_up)
    forces = ["0.3e-3", "0.4e-3", "5e-3", "8e-3"]
    speeds = ["3e-6", "6e-6", "12e-6", "28e-6"]
    _, f = run(server, "dynamic_map.py", tmp_path, "--speeds", *speeds, "--forces", *forces)
    with f:
        vs = f["entry/data/drive_speed"][()]
        fn = f["entry/data/normal_force"][()]
        slip = f["entry/data/stick_slip"][()].astype(bool)
    bound = np.array([model.boundary(model.TABLE1, v) for v in vs])
    away = (fn > 3 * bound) | (fn < bound / 2)
    predicted = fn > bound
    assert away.sum() == 16 and predicted.sum() == 8
    assert np.mean(slip[away] == predicted[away]) >= 0.9


def test_tune_feedback_orders_and_suggests(server, tmp_path):
    out, f = run(
        server, "tune_feedback.py", tmp_path, "--gains", "2.5e-5", "1e-4", "--integral-times", "1e-3",
        "--settle", "5", "--seconds", "4",
    )  # fmt: skip
    with f:
        rise = f["entry/data/rise_time"][()]
        gain = f["entry/data/gain"][()]
        assert rise[np.argmax(gain)] < rise[np.argmin(gain)]  # a higher gain rises faster
        assert f["entry/data/gain"].attrs["units"] == "m/N"
    assert "suggested" in out


def test_tune_feedback_puts_the_models_predictions_beside_the_measurements(server, tmp_path):
    out, _f = run(
        server, "tune_feedback.py", tmp_path, "--gains", "2.5e-5", "2e-4", "--integral-times", "2e-3",
        "--settle", "5", "--seconds", "4", "--model", "fig6",
    )  # fmt: skip
    _f.close()
    lines = [x for x in out.splitlines() if x.startswith("gain ")]
    assert len(lines) == 2 and all("| model at" in x and "stick-slip above" in x for x in lines)
    # the model's boundary falls with the gain (the faster loop holds F_n, as Eq. 26 does)
    b = [float(x.split("stick-slip above ")[1].split(" mN")[0]) for x in lines]
    assert b[1] < b[0]
    assert "the model suggests" in out or "the model finds no pair" in out


def test_calibrate_recovers_the_true_constants(server, tmp_path):
    from lfa_sim.config import scenes

    out, f = run(server, "calibrate.py", tmp_path, "--apply")
    f.close()
    cal = json.loads((tmp_path / "calibrate.json").read_text())
    true = scenes.load("fig6").true  # the server's instrument, as it really is
    assert cal["lateral_sensitivity"] == pytest.approx(true.lateral_head.sensitivity, rel=0.1)
    assert cal["normal_sensitivity"] == pytest.approx(true.normal_head.sensitivity, rel=0.1)
    assert cal["cross_nl"] == pytest.approx(true.springs.cross_nl, rel=0.1)
    assert "(loaded)" in out


def test_client_side_recording(server, tmp_path):
    sys.path.insert(0, str(SCRIPTS))
    try:
        from _common import record
    finally:
        sys.path.remove(str(SCRIPTS))
    from lfa_driver import LFA

    with LFA(server.endpoint, timeout=10) as lfa:
        data = record(lfa, tmp_path / "client.h5", 0.5)
    with h5py.File(tmp_path / "client.h5") as f:
        assert nexus_default_plot(f).shape == (5000,)
        np.testing.assert_array_equal(f["entry/instrument/normal_force/value"][()], data["normal_force"])


def test_dynamic_map_offline_through_the_sweep(tmp_path):
    stem = tmp_path / "dm"
    r = subprocess.run(
        [sys.executable, str(SCRIPTS / "dynamic_map.py"), "--offline", "fig6", "--speeds", "5e-6",
         "28e-6", "--forces", "1e-3", "7.2e-3", "--settle", "15", "--seconds", "10", "--workers", "1",
         "--out", str(stem)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("4 points") and (stem.with_suffix(".png")).stat().st_size > 10_000
    with h5py.File(stem.with_suffix(".h5")) as f:
        assert f["entry/data/stick_slip"].shape == (4,)


def test_the_offline_map_lengthens_slow_points_as_the_instrument_does(tmp_path):
    sys.path.insert(0, str(SCRIPTS))
    try:
        from dynamic_map import durations
    finally:
        sys.path.remove(str(SCRIPTS))
    assert durations(2e-6, 15.0, 10.0) == pytest.approx((30.0, 60.0))  # 60 and 120 um at 2 um/s
    assert durations(28e-6, 15.0, 10.0) == (15.0, 10.0)
    stem = tmp_path / "slow"
    r = subprocess.run(
        [sys.executable, str(SCRIPTS / "dynamic_map.py"), "--offline", "fig6", "--speeds", "2e-6",
         "--forces", "0.4e-3", "5e-3", "--settle", "15", "--seconds", "10", "--workers", "1",
         "--out", str(stem)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("2 points") and "undetermined" not in r.stdout, r.stdout
