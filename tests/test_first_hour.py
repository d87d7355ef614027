"""A new user's first hour, offline: the regime judged on the sliding part, --set keys that all
work, bounded durations with one-line errors, the first compile announced, the project's files."""

import json
import os
import pathlib
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from lfa_driver import analysis

from lfa_sim.cli.common import compile_notice
from lfa_sim.config import scenes, schema
from lfa_sim.engine import FLAG_NAMES
from lfa_sim.engine.layout import FLAG_ADC_LATERAL, FLAG_NO_CONTACT, FLAG_PEAK_LATERAL

ROOT = pathlib.Path(__file__).resolve().parents[1]
RATE = 1e4


def cli(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "lfa_sim.cli", *args], capture_output=True, text=True, env=env
    )


def record(seconds, slide_from, force):
    """A synthetic record: the stage still until ``slide_from`` s, then at 10 um/s; F_l(t)."""
    t = np.arange(int(seconds * RATE)) / RATE
    x = np.where(t > slide_from, (t - slide_from) * 10e-6, 0.0)
    return {"time": t, "stage_position": x, "lateral_force": force(t), "flags": np.zeros(t.size, np.uint16)}


def test_a_record_without_sliding_is_undetermined():
    r = analysis.regime(record(1.0, 5.0, lambda t: 1e-3 * np.sin(40 * t)), RATE)
    assert r["regime"] == "undetermined" and "does not slide" in r["why"]


def test_a_loading_ramp_is_undetermined_not_steady():
    r = analysis.regime(record(10.0, 1.0, lambda t: 1e-3 * np.clip(t - 1.0, 0, None)), RATE)
    assert r["regime"] == "undetermined" and "transient" in r["why"]


def saw(t, start=1.0, period=0.5):
    """Loading to a static peak of 3 mN at 2 s, then stick-slip between 1 and 2 mN."""
    load = np.clip(t - start, 0, None) * 3e-3
    phase = ((t - 2.0) % period) / period
    # a slip takes a tenth of the period (as the instrument's do, over tens of ms)
    cycle = np.where(phase < 0.9, phase / 0.9, (1.0 - phase) / 0.1)
    first = np.clip(3e-3 - (t - 2.0) / (0.1 * period) * 2e-3, 1e-3, None)
    return np.where(t < 2.0, load, np.where(t < 2.0 + 0.1 * period, first, 1e-3 + 1e-3 * cycle))


def test_stick_slip_after_a_static_peak_is_found_and_steady_is_steady():
    r = analysis.regime(record(8.0, 1.0, saw), RATE)
    assert r["regime"] == "stick-slip" and abs(r["period_s"] - 0.5) < 0.01
    ramp_then_flat = lambda t: np.minimum(np.clip(t - 1, 0, None), 1.0) * 2e-3  # noqa: E731
    steady = analysis.regime(record(8.0, 1.0, ramp_then_flat), RATE)
    assert steady["regime"] == "steady" and steady["judged_s"] > 2.0


def test_a_head_past_its_peak_makes_the_record_undetermined():
    d = record(8.0, 1.0, saw)
    d["flags"][40_000:] = FLAG_PEAK_LATERAL
    r = analysis.regime(d, RATE)
    assert r["regime"] == "undetermined" and "peak" in r["why"]


def test_the_analysis_flag_bits_are_the_instruments():
    for bit in (FLAG_ADC_LATERAL, FLAG_PEAK_LATERAL, FLAG_NO_CONTACT):
        assert bit in analysis.UNRELIABLE and bit in FLAG_NAMES


def test_the_lateral_head_is_flagged_past_its_peak_not_only_near_it():
    # a spring so soft that the lateral deflection passes the head's peak (120 um) and stays past it
    sc = scenes.with_overrides(scenes.load("fig6"), ["springs.k_l=20"])
    eng = sc.engine()
    flags = np.concatenate([b.data["flags"] for b in eng.run(16.0)]).astype(int)
    true_fl = np.concatenate([b.data["true_lateral_force"] for b in eng.run(0.1)])
    assert true_fl[-1] / 20.0 > 120e-6  # past the peak at the end
    assert np.all(flags[-1000:] & FLAG_PEAK_LATERAL)


@pytest.mark.parametrize(
    "scene,seconds,expected", [("fig6", 1.0, "undetermined"), ("fig6", 20.0, "stick-slip")]
)
def test_run_judges_the_sliding_part(scene, seconds, expected):
    r = cli("run", scene, "--duration", str(seconds), "--json")
    assert r.returncode == 0, r.stderr
    import json

    out = json.loads(r.stdout)
    assert out["regime"] == expected, out
    if expected == "undetermined":
        assert out["regime_why"]


def test_every_set_key_the_help_lists_changes_the_scene():
    from lfa_sim.errors import ParameterError

    base = scenes.load("fig6").as_dict()
    for path, v in schema.VALUES.items():
        q = v.quantity
        if q.kind not in ("float", "int") or q.high is None or q.low is None:
            continue
        changed = False
        # a little or a quarter of the way to either limit (one may clash with another value)
        for end, step in ((q.high, 0.25), (q.low, 0.25), (q.high, 0.01)):
            new = v.default + step * (end - v.default)
            if q.kind == "int":
                new = int(round(new))
            if new == v.default:
                continue
            try:
                sc = scenes.with_overrides(scenes.load("fig6"), [f"{path}={new}"]).as_dict()
            except ParameterError:
                continue
            changed = changed or sc != base
        assert changed, path
    with pytest.raises(Exception, match="springs.k_l"):
        scenes.with_overrides(scenes.load("fig6"), ["contact.k_l=20"])


def test_steady_set_lists_only_the_keys_it_takes():
    r = cli("steady", "--help")
    listed = r.stdout.split("  --set")[1]
    for name in schema.MODEL:
        assert name in listed
    for absent in ("drive_speed=", "k_n"):
        assert absent not in listed
    assert cli("steady", "--set", "k_l=200").returncode == 0
    bad = cli("steady", "--set", "drive_speed=1e-5")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


@pytest.mark.parametrize(
    "args,field",
    [
        (("simulate", "--duration", "1e6"), "--duration"),
        (("simulate", "--duration", "1e-9"), "--duration"),
        (("run", "--duration", "1e-5"), "--duration"),
        (("run", "--duration", "1e6"), "--duration"),
    ],
)
def test_durations_out_of_bounds_are_one_line_errors(args, field):
    r = cli(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr and field in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_first_compile_is_announced_and_a_warm_cache_is_not(tmp_path, monkeypatch):
    from lfa_sim.config import scenes as sc

    sc.load("fig6").engine().warm_up()  # the tick loop in this process's cache
    assert compile_notice("tick loop") is None
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    text = compile_notice("tick loop")
    assert text and "compiling" in text and "s" in text


_COMPILED_HERE = """
import json, sys
from numba.core import event
from lfa_sim.cli import main
with event.install_recorder("numba:compile") as rec:
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
print(json.dumps(sorted({ev.data["dispatcher"].py_func.__name__ for _, ev in rec.buffer})), file=sys.stderr)
"""


def test_a_cold_simulate_compiles_the_reduced_tier_in_a_second_process(tmp_path):
    # the default scene's simulate runs the quasistatic candidate and a reduced run: on an empty
    # cache this process compiles DOPRI5 while a second one compiles the hybrid and its Radau,
    # which this process then loads; the numbers are those of a warm run
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "kernels")}
    args = [sys.executable, "-c", _COMPILED_HERE, "simulate", "--duration", "0.5", "--json"]
    cold = subprocess.run(args, capture_output=True, text=True, env=env)
    assert cold.returncode == 0, cold.stderr
    assert "compiling the integrators" in cold.stderr and "second process" in cold.stderr
    compiled = set(json.loads(cold.stderr.strip().splitlines()[-1]))
    assert "dopri_integrate" in compiled
    assert not compiled & {"reduced_hybrid", "radau_integrate"}
    warm = subprocess.run(args, capture_output=True, text=True, env=env)
    assert warm.returncode == 0 and "compiling" not in warm.stderr
    assert json.loads(warm.stderr.strip().splitlines()[-1]) == []  # all loaded
    a, b = json.loads(cold.stdout), json.loads(warm.stdout)
    assert a["model"] == b["model"]
    assert a["solver"] == b["solver"] and a["lateral_force_max_N"] == b["lateral_force_max_N"]


def test_no_second_process_where_it_would_not_help(tmp_path, monkeypatch):
    from lfa_sim.cli.trajectory import _compile_aside
    from lfa_sim.physics.parameters import Parameters

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # an empty cache
    opts = dict(model="auto", error_target=1e-4, sample_rate=1e4)
    p = Parameters()
    assert _compile_aside(p, 7.2e-3, 28e-6, 20.0, {**opts, "model": "reduced"}) is None  # one tier
    assert _compile_aside(p, 7.2e-3, 200e-6, 20.0, opts) is None  # stable sliding: one tier
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert _compile_aside(p, 7.2e-3, 28e-6, 20.0, opts) is None  # one core: no overlap


def test_the_project_is_whole_in_itself():
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    changelog = (ROOT / "CHANGELOG.md").read_text()
    # Keep a Changelog: an Unreleased section, then each version with its date, newest first
    assert "## [Unreleased]" in changelog
    versions = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d{2}-\d{2}$", changelog, re.M)
    assert versions and versions == sorted(
        versions, key=lambda v: tuple(map(int, v.split("."))), reverse=True
    )
    sections = set(re.findall(r"^### (.+)$", changelog, re.M))
    assert sections <= {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}, sections
    for doc in [ROOT / "README.md", *ROOT.glob("docs/**/*.md"), *ROOT.glob("protocols/*.md")]:
        assert "../shared" not in doc.read_text(), doc
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert not any(d.startswith("silx") for d in extras["test"])


def test_figures_write_into_a_folder_of_their_own(tmp_path):
    r = cli("figures", "--help")
    assert "default figures" in r.stdout
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "lfa_sim.cli", "figures", "--only", "fig7"], cwd=tmp_path,
                       capture_output=True, text=True, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "figures" / "fig7.png").stat().st_size > 10_000


def test_work_precision_keeps_each_methods_colour_when_one_fails(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from lfa_sim.bench import workprecision

    runs = [{"scene": "a", "method": m, "error": 1e-3, "seconds": 1.0} for m in ("LSODA", "Radau", "lfa-sim")]
    runs += [{"scene": "b", "method": m, "error": 1e-3, "seconds": 1.0} for m in ("Radau", "lfa-sim")]
    seen = {}
    real_close = plt.close
    try:
        plt.close = lambda fig=None: seen.setdefault("fig", fig)
        workprecision.plot({"runs": runs}, str(tmp_path / "wp.png"))
    finally:
        plt.close = real_close
    fig = seen["fig"]
    colours = [{ln.get_label(): ln.get_color() for ln in ax.get_lines()} for ax in fig.axes]
    plt.close(fig)
    assert colours[0]["Radau"] == colours[1]["Radau"]
    assert colours[0]["lfa-sim"] == colours[1]["lfa-sim"]
