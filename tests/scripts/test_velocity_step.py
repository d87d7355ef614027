"""scripts/velocity_step.py through the driver: a rate-and-state scene's (a, b, D_c) recovered,
and a ploughing contact fitted with its residual reported."""

import json
import pathlib
import subprocess
import sys

import h5py
import pytest

from lfa_sim.config import scenes
from tests.interface.conftest import ServerProcess
from tests.scripts.test_scripts import SCRIPTS, run

LOW_DRIFT = """
[heads.lateral]
pink_noise = 0.0
drift = 0.0

[heads.normal]
pink_noise = 0.0
drift = 0.0
"""


def summary(f):
    note = json.loads(f["entry/note/data"][()])
    return note["summary"], f["entry/data"]


@pytest.fixture(scope="module")
def rate_state_server(tmp_path_factory):
    # the built-in rate_state scene with heads of white noise only: their 1/f noise and drift
    # look like slow friction transients and spread single fits by several percent
    path = tmp_path_factory.mktemp("scene") / "rate_state_low_drift.toml"
    path.write_text((pathlib.Path(scenes.HERE) / "rate_state.toml").read_text() + LOW_DRIFT)
    srv = ServerProcess(scene=str(path), speed="max").wait_ready()
    yield srv, scenes.load(str(path)).contact
    srv.stop()


def test_a_rate_state_scene_is_recovered_within_two_percent(rate_state_server, tmp_path):
    server, contact = rate_state_server
    out, f = run(server, "velocity_step.py", tmp_path, "--repeats", "2")
    s, data = summary(f)
    assert contact.law == "aging"
    assert s["a"]["mean"] == pytest.approx(contact.a, rel=0.02)
    assert s["b"]["mean"] == pytest.approx(contact.b, rel=0.02)
    assert s["d_c"]["mean"] == pytest.approx(contact.d_c, rel=0.02)
    # every single step too, and the law fits to well under the direct effect
    for name, true in (("a", contact.a), ("b", contact.b), ("d_c", contact.d_c)):
        assert all(abs(x / true - 1) < 0.03 for x in data[name][()])
    assert s["residual_relative"]["mean"] < 0.03
    assert "over the 4 steps kept (the spread over the steps): a = " in out and "+-" in out
    assert data["a"].attrs["units"] == "1" and data["d_c"].attrs["units"] == "m"


def test_a_ploughing_contact_is_fitted_and_its_residual_reported(tmp_path):
    # the fig6 contact at 1 mN slides steadily. A rate-and-state law follows each of its velocity
    # steps to a few percent of the direct effect, but with other (a, D_c) up than down: they
    # describe the step, not the contact (the ploughing's state is the depth, Eq. 26)
    srv = ServerProcess(scene="fig6", speed="max").wait_ready()
    try:
        out, f = run(
            srv, "velocity_step.py", tmp_path, "--normal-force", "1e-3", "--speeds", "2e-6", "2e-5",
            "--settle", "20", "--repeats", "1",
        )  # fmt: skip
    finally:
        srv.stop()
    s, data = summary(f)
    assert list(data["v_2"][()] > data["v_1"][()]) == [True, False]
    assert 0.0 < s["residual_relative"]["mean"] < 0.1
    a_up, a_down = data["a"][()]
    assert a_down / a_up > 1.3
    assert "residual" in out


def test_a_step_from_a_short_slide_is_not_kept(rate_state_server, tmp_path):
    # 1 s at 1 um/s before the first step: 1 um of slide, a tenth of 10 D_c; the state has not
    # reached steady sliding and the fit of that step is no property of the contact
    server, contact = rate_state_server
    stem = tmp_path / "short"
    cmd = [
        sys.executable,
        str(SCRIPTS / "velocity_step.py"),
        "--endpoint",
        server.endpoint,
        "--out",
        str(stem),
    ]
    r = subprocess.run([*cmd, "--quiet", "--settle", "1", "--repeats", "1"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "not kept: the slide before the step" in r.stdout and "--settle" in r.stdout
    assert "over the 1 steps kept (one step" in r.stdout
    with h5py.File(stem.with_suffix(".h5")) as f:
        s, data = summary(f)
        assert data["kept"][()].tolist() == [0, 1]
        assert data["a_error"].attrs["units"] == "1"
    assert s["a"]["mean"] == pytest.approx(contact.a, rel=0.05)  # the step kept says the law


def test_no_step_kept_is_an_error_not_a_result(rate_state_server, tmp_path):
    server, _ = rate_state_server
    stem = tmp_path / "tooshort"
    cmd = [
        sys.executable,
        str(SCRIPTS / "velocity_step.py"),
        "--endpoint",
        server.endpoint,
        "--out",
        str(stem),
    ]
    args = ["--quiet", "--settle", "1", "--dwell", "0.2", "--after", "0.3", "--repeats", "1"]
    r = subprocess.run([*cmd, *args], capture_output=True, text=True)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "no step gave values that describe the contact" in r.stderr
