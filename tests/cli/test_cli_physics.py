"""The physics commands as a new user would run them (through a real subprocess)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from lfa_sim.physics import stability, steady
from lfa_sim.physics.parameters import Parameters


def run(*args):
    return subprocess.run([sys.executable, "-m", "lfa_sim.cli", *args], capture_output=True, text=True)


def test_steady_json_reports_the_physics():
    r = run(
        "steady",
        "--normal-force",
        "7.2e-3",
        "--drive-speed",
        "28e-6",
        "--set",
        "k_l=137",
        "--set",
        "R=4e-6",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    st = steady.steady_state(Parameters(), 7.2e-3, 28e-6)
    assert out["penetration_depth_m"] == pytest.approx(float(st.penetration_depth), rel=1e-14)
    assert out["friction_force_N"] == pytest.approx(float(st.friction_force), rel=1e-14)
    assert out["dF_dv_N_s_per_m"] < 0 and out["stable"] is False
    lam = np.array(out["eigenvalues"])
    assert lam.shape == (3, 2) and lam[0, 0] > 0
    assert out["in_domain"] is True and out["warnings"] == []


def test_steady_warns_outside_the_domain():
    r = run("steady", "--normal-force", "0.15", "--drive-speed", "1e-8", "--json")
    out = json.loads(r.stdout)
    assert out["in_domain"] is False
    assert any("film thickness" in w for w in out["warnings"])


def test_steady_text_has_units():
    r = run("steady")
    assert r.returncode == 0
    for unit in (" m ", " N", "N s/m", "1/s", "UNSTABLE"):
        assert unit in r.stdout


@pytest.mark.parametrize(
    "args,needle",
    [
        (["steady", "--set", "k_l=3"], "'k_l'"),
        (["steady", "--set", "R=-1e-6"], "'R'"),
        (["steady", "--set", "foo=1"], "'foo'"),
        (["steady", "--set", "eta=abc"], "'eta'"),
        (["steady", "--normal-force", "1"], "'normal_force'"),
        (["steady", "--drive-speed", "0"], "'drive_speed'"),
        (["steady", "--set", "sigma0=inf"], "'sigma0'"),
        (["stability-boundary", "--drive-speed", "1e-6,x"], "'drive_speed'"),
        (["stability-map", "--out", "m.txt"], "'--out'"),
        (["stability-map", "--out", "m.png", "--points", "3x"], "'--points'"),
        (["stability-map", "--out", "m.png", "--family", "q=1,2"], "'--family'"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    r = run(*args)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert "Traceback" not in r.stderr and len(err.splitlines()) == 1
    assert err.startswith("lfa-sim: error:") and needle in err


def test_stability_boundary_json():
    r = run("stability-boundary", "--drive-speed", "1e-6,1e-5,2.8e-5", "--json")
    rows = json.loads(r.stdout)
    f, _ = stability.stability_boundary(Parameters(), [1e-6, 1e-5, 2.8e-5])
    assert [row["drive_speed_m_s"] for row in rows] == [1e-6, 1e-5, 2.8e-5]
    np.testing.assert_allclose([row["normal_force_N"] for row in rows], f, rtol=1e-12)
    r = run(
        "stability-boundary",
        "--drive-speed",
        "1e-8",
        "--set",
        "k_l=1000",
        "--normal-force-range",
        "4e-7:0.05",
        "--json",
    )
    assert json.loads(r.stdout)[0]["normal_force_N"] is None


def test_stability_map_csv_and_png(tmp_path):
    csv = tmp_path / "map.csv"
    r = run("stability-map", "--points", "30x20", "--family", "k_l=8,137", "--out", str(csv), "--json")
    assert r.returncode == 0, r.stderr
    data = np.genfromtxt(csv, delimiter=",", names=True)
    assert len(data) == 2 * 30 * 20
    sel = data[data["k_l"] == 137]
    expect = stability.is_stable(Parameters(), sel["normal_force_N"], sel["drive_speed_m_s"])
    np.testing.assert_array_equal(sel["stable"].astype(bool), expect)
    png = tmp_path / "map.png"
    r = run("stability-map", "--points", "40x30", "--out", str(png))
    assert r.returncode == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figures_command_writes_every_figure(tmp_path):
    r = run("figures", "--out", str(tmp_path), "--only", "fig7", "--only", "fig8b", "--json")
    assert r.returncode == 0, r.stderr
    written = json.loads(r.stdout)["written"]
    assert len(written) == 2
    for w in written:
        with open(w, "rb") as fh:
            assert fh.read(4) == b"\x89PNG"


def test_quick_bench_reports_speedups_at_the_three_errors():
    """The contract of ``bench work-precision --json``, not its numbers (timings belong to the
    benchmark): every error key, each speed-up and bound the ratio of the times reported, and
    the summaries recomputed from the per-scene rows."""
    r = run("bench", "work-precision", "--quick", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    env = out["environment"]  # what the numbers ran on, printed with them
    import numpy

    assert env["numpy"] == numpy.__version__ and env["numba"] and env["llvmlite"] and env["cores"] >= 1
    keys = {"1e-3", "1e-5", "1e-7"}
    assert set(out["speedup_at_error"]) == keys and set(out["speedup_at_error_where_reachable"]) == keys
    for scene, per in out["per_scene"].items():
        assert set(per) == keys
        for v in per.values():
            if v["speedup"] is not None:
                assert v["speedup"] == pytest.approx(v["scipy_s"] / v["lfa_sim_s"], rel=1e-12)
            if v["scipy_s"] is not None:
                assert v["bound"] == pytest.approx(v["scipy_s"] / out["output_floor_s"][scene], rel=1e-12)
            if v["lfa_sim_s"] is not None:
                assert v["over_floor"] == pytest.approx(
                    v["lfa_sim_s"] / out["output_floor_s"][scene], rel=1e-12
                )
    for k in keys:
        rows = [per[k] for per in out["per_scene"].values() if per[k]["speedup"] is not None]
        assert out["speedup_at_error"][k] == (min(v["speedup"] for v in rows) if rows else None)
        room = [v["speedup"] for v in rows if v["bound"] >= out["target"]]
        assert out["speedup_at_error_where_reachable"][k] == (min(room) if room else None)


def test_scene_prints_a_scene_file_of_every_value():
    import tomllib

    r = run("scene", "fig6", "--set", "loop.gain=1e-4")
    assert r.returncode == 0, r.stderr
    data = tomllib.loads(r.stdout)
    assert data["loop"]["gain"] == 1e-4
    assert data["operating"]["normal_force"] == pytest.approx(7.2e-3)
    assert "# P-gain: piezo extension per N of force error (m/N)" in r.stdout
    bad = run("scene", "--set", "loop.gain=7")
    assert bad.returncode == 2
    assert "loop.gain" in bad.stderr and "m/N" in bad.stderr and "Traceback" not in bad.stderr
