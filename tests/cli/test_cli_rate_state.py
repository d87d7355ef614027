"""The rate-and-state contact through the commands a user runs (real subprocesses)."""

import json
import math

import numpy as np
import pytest

from tests.cli.test_cli_physics import run


def test_steady_of_a_rate_state_scene_in_closed_form():
    r = run("steady", "--scene", "rate_state", "--drive-speed", "1e-5", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    # the scene: mu0 0.6, a 0.01, b 0.015, D_c 1 um, v_ref 1 um/s, F_n 5 mN, k_l 137 N/m
    assert out["friction_coefficient"] == pytest.approx(0.6 - 0.005 * math.log(10.0), rel=1e-14)
    assert out["critical_stiffness_N_m"] == pytest.approx(5e-3 * 0.005 / 1e-6, rel=1e-14)
    assert out["stable"] is True and out["regime"] == "velocity-weakening"
    assert out["state_s"] == [pytest.approx(0.1, rel=1e-14)]
    # below k_c steady sliding is unstable
    r = run("steady", "--scene", "rate_state", "--set", "springs.k_l=20", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["stable"] is False


def test_stability_boundary_of_a_rate_state_contact():
    r = run(
        "stability-boundary", "--set", "law=slip", "--set", "k_l=137", "--drive-speed", "1e-6,1e-5", "--json"
    )
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    # k_c = F_n (b - a) / D_c = k  ->  F_n = k D_c / (b - a), the table1 defaults' a 0.01, b 0.015
    assert [row["normal_force_N"] for row in rows] == [pytest.approx(137.0 * 1e-6 / 0.005, rel=1e-12)] * 2


def test_velocity_step_command_writes_its_table_and_reports_a_runaway(tmp_path):
    out = tmp_path / "step.csv"
    r = run("velocity-step", "--scene", "rate_state", "--speeds", "1e-6,1e-5", "--times", "0,5",
            "--duration", "10", "--out", str(out), "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["status"] == "ok" and res["friction_last"] == pytest.approx(
        0.6 - 0.005 * math.log(10), abs=1e-4
    )
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.size == 1001 and "theta1_s" in data.dtype.names
    r = run("velocity-step", "--set", "law=slip", "--set", "a=0.005", "--set", "k_l=7",
            "--speeds", "1e-6,1e-4", "--times", "0,1", "--duration", "30", "--json")  # fmt: skip
    assert r.returncode == 3
    res = json.loads(r.stdout)
    assert res["status"] == "runaway" and "runaway at t =" in res["message"] and res["runaway_time_s"] > 1.0


def test_eq26_commands_refuse_a_rate_state_law_with_a_pointer():
    for args in (
        ("simulate", "--set", "law=aging", "--duration", "1"),
        ("stability-map", "--scene", "rate_state", "--out", "x.png"),
    ):
        r = run(*args)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert "contact.law" in r.stderr and "aging" in r.stderr
    r = run("explain", "--scene", "rate_state")
    assert r.returncode == 0, r.stderr
    assert "rate-and-state" in r.stdout and "k_c" in r.stdout
