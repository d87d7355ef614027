"""Scene files: defaults documented in table1.toml, strict validation, the built-in scenes."""

import json
import subprocess
import sys

import pytest

from lfa_sim.config import scenes
from lfa_sim.errors import ParameterError


def test_table1_documents_exactly_the_defaults():
    assert scenes.load("table1") == scenes.from_dict({}, "table1")


def test_fig6_is_the_paper_measurement():
    sc = scenes.load("fig6")
    assert sc.normal_force == 7.2e-3 and sc.drive_speed == 28e-6
    assert sc.nominal.springs.k_l == 137.0 and sc.contact.k_l == 137.0 and sc.contact.R == 4e-6
    assert sc.nominal.springs.cross_nl == 0.004 and sc.nominal.springs.cross_ln == 0.0025


def test_true_instrument_is_drawn_within_tolerances_and_reproducible():
    sc = scenes.load("fig6")
    a, b = sc.true, sc.true
    assert a == b
    tol = sc.tolerances
    assert abs(a.springs.k_l / sc.nominal.springs.k_l - 1) <= tol.spring_constants
    assert abs(a.lateral_head.sensitivity / sc.nominal.lateral_head.sensitivity - 1) <= tol.head_sensitivity
    assert a != sc.nominal


@pytest.mark.parametrize(
    "data, needle",
    [
        ({"springs": {"k_l": 3}}, "springs.k_l"),
        ({"springs": {"kl": 3}}, "springs.kl"),
        ({"daq": {"adc_bits": 16.5}}, "whole number"),
        ({"loop": {"ideal": 1}}, "true or false"),
        ({"operating": {"normal_force": 0.2}}, "normal_force"),
        ({"heads": {"left": {}}}, "heads.left"),
        ({"piezo": {"range": 10e-6}}, "approach.surface_at"),
        ({"nonsense": {}}, "[nonsense]"),
        ({"contact": {"k_l": 100}}, "springs"),
        ({"calibration": {"seed": -1}}, "calibration.seed"),
    ],
)
def test_bad_scene_values_are_named(data, needle):
    with pytest.raises(ParameterError) as err:
        scenes.from_dict(data)
    assert needle in str(err.value)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args], capture_output=True, text=True)


def test_run_command_reports_regime_excursion_and_speed(tmp_path):
    out = tmp_path / "run.h5"
    r = run_cli("run", "fig6", "--duration", "16", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["regime"] == "stick-slip"
    assert 0.0 < res["normal_force_excursion_rel"] < 0.2
    assert res["realtime_factor"] > 1.0
    import h5py

    with h5py.File(out) as f:
        fn = f["entry/instrument/normal_force/value"]
        assert fn.shape == (160_000,) and fn.attrs["units"] == "N"
        assert f["entry/instrument/normal_force/time"].shape == (160_000,)
        assert json.loads(f["entry/note/data"][()])["scene"]["name"] == "fig6"


def test_run_command_set_and_errors(tmp_path):
    r = run_cli("run", "table1", "--duration", "2", "--set", "operating.drive_speed=5e-6", "--json")
    assert r.returncode == 0, r.stderr
    r = run_cli("run", "nosuch", "--duration", "1")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "scene" in r.stderr
    r = run_cli("run", "table1", "--set", "loop.gain=-1")
    assert r.returncode == 2 and "loop.gain" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[springs]\nk_n = 1e9\n")
    r = run_cli("run", str(bad))
    assert r.returncode == 2 and "springs.k_n" in r.stderr


def test_explain_shows_the_instrument_plan():
    r = run_cli("explain", "--scene", "fig6", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["tier"] == "sprung" and res["inertia_time_shallowest_s"] < res["sample_period_s"]
    bad = run_cli("explain", "--scene", "nosuch")
    assert bad.returncode == 2
