"""The one schema: every value declared once, with finite limits, and everything derived from it."""

import math
import pathlib
import re
import tomllib
from dataclasses import fields

import pytest

from lfa_sim.config import scenes, schema
from lfa_sim.device.core import Device
from lfa_sim.device.tables import COMMANDS, PARAMETERS
from lfa_sim.errors import ParameterError

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_every_field_of_every_section_is_a_declared_quantity():
    for section in schema.SECTIONS:
        for cls in section.classes:
            for f in fields(cls):
                assert "quantity" in f.metadata, f"{cls.__name__}.{f.name} has no quantity()"
    assert len(schema.VALUES) > 50


@pytest.mark.parametrize("path", [p for p, v in schema.VALUES.items() if v.quantity.kind in ("float", "int")])
def test_every_number_has_finite_limits_at_both_ends(path):
    q = schema.VALUES[path].quantity
    assert q.low is not None and q.high is not None, path
    assert math.isfinite(q.low) and math.isfinite(q.high) and q.low < q.high, path
    assert q.units, f"{path} has no unit"


def test_table1_gives_defaults_and_covers_the_papers_table():
    text = (ROOT / "lfa_sim/config/scenes/table1.toml").read_text()
    data = tomllib.loads(text)
    listed = {}
    for section, table in data.items():
        for key, value in table.items():
            if isinstance(value, dict):
                for k, v in value.items():
                    listed[f"{section}.{key}.{k}"] = v
            else:
                listed[f"{section}.{key}"] = value
    assert set(listed) <= set(schema.VALUES)
    # the paper's Table I and the operating point whole
    assert {p for p in schema.VALUES if p.split(".")[0] in ("contact", "operating")} <= set(listed)
    for path, value in listed.items():
        assert value == schema.VALUES[path].default, path
    # the unit is written beside each value whose section does not repeat another
    for line in text.splitlines():
        m = re.match(r"(\w+)\s*=\s*[^#]+#(.*)$", line)
        if m and m.group(1) in ("k_l", "sensitivity", "gain", "range", "acceleration", "surface_at"):
            assert "(" in m.group(2), line


def test_the_generated_listing_has_every_value_and_loads_back(tmp_path):
    """``lfa-sim scene`` (schema.scene_toml): every value of the schema with its unit, a scene
    file that loads back to the scene it came from (a new component is listed with nothing
    written by hand)."""
    from lfa_sim.config import scenes

    sc = scenes.with_overrides(scenes.load("fig6"), ["loop.gain=1e-4", "heads.normal.white_noise=3e-9"])
    text = schema.scene_toml(sc.as_dict())
    data = tomllib.loads(text)
    listed = set()
    for section, table in data.items():
        for key, value in table.items():
            if isinstance(value, dict):
                listed |= {f"{section}.{key}.{k}" for k in value}
            else:
                listed.add(f"{section}.{key}")
    assert listed == set(schema.VALUES)
    for line in text.splitlines():
        m = re.match(r"(\w+)\s*=\s*[^#]+#(.*)$", line)
        if m and m.group(1) in ("k_l", "sensitivity", "gain", "range", "acceleration", "surface_at"):
            assert "(" in m.group(2), line
    path = tmp_path / "mine.toml"
    path.write_text(text)
    back = scenes.load(str(path)).as_dict()
    mine = sc.as_dict()
    back.pop("name"), mine.pop("name")
    assert back == mine


def limits():
    for path, v in schema.VALUES.items():
        q = v.quantity
        if q.kind in ("float", "int"):
            for lim, open_ in ((q.low, q.low_open), (q.high, q.high_open)):
                if not open_:
                    yield path, lim


@pytest.mark.parametrize("path, value", list(limits()))
def test_every_accepted_value_at_its_limit_runs_or_is_refused_with_a_reason(path, value):
    """A scene value at either end of its range either builds an instrument that lands and
    runs for 1.5 s, or is refused by a cross-check that names it (e.g. a piezo range below
    the surface) -- never a crash."""
    v = schema.VALUES[path]
    data = {}
    node = data
    for part in v.section.split("."):
        node = node.setdefault(part, {})
    node[v.key] = value
    try:
        sc = scenes.from_dict(data)
    except ParameterError as exc:
        assert "expected" in str(exc)
        return
    eng = sc.engine()
    for _ in eng.run(1.5, 0.5):
        pass
    assert eng.time == pytest.approx(1.5, rel=1e-9)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("contact.k_l=20", "springs.k_l"),
        ("springs.k_l=3", "springs.k_l"),
        ("loop.ideal=maybe", "true or false"),
        ("daq.oversampling=2.5", "whole number"),
        ("nosuch.key=1", "SECTION.KEY"),
        ("contact.law=coulomb", "bingham"),
    ],
)
def test_set_refuses_what_it_cannot_apply(text, needle):
    with pytest.raises(ParameterError) as err:
        scenes.with_overrides(scenes.load("fig6"), [text])
    assert needle in str(err.value)


def test_set_changes_what_it_names():
    sc = scenes.with_overrides(scenes.load("fig6"), ["springs.k_l=20", "loop.ideal=true", "contact.R=2e-6"])
    assert sc.nominal.springs.k_l == 20.0 and sc.contact.k_l == 20.0
    assert sc.nominal.loop.ideal is True and sc.contact.R == 2e-6


def test_describe_gives_dtype_units_and_limits_for_every_parameter_and_channel():
    d = Device("fig6").describe()
    for name in PARAMETERS:
        assert {"units", "limits", "dtype", "shape", "description", "readonly"} <= set(d[name]), name
    assert d["drive_speed"]["limits"] == [0.0, schema.VALUES["operating.drive_speed"].quantity.high]
    assert d["loop_gain"]["units"] == "m/N" and d["state"]["choices"][0] == "idle"
    for name, ch in d["channels"].items():
        assert ch["units"] and ch["dtype"] in ("<f8", "<u2") and ch["description"], name
    assert "true_depth" not in d["channels"] and "flags" in d["channels"]
    assert d["flags"]["128"] == "tip out of contact"


def test_the_spec_lists_every_command_and_parameter_of_the_device():
    spec = (ROOT / "protocols/SPEC.md").read_text()
    named = set(re.findall(r"`([a-z_.]+)`", spec))
    missing = [n for n in [*COMMANDS, *PARAMETERS] if n not in named]
    assert not missing, f"protocols/SPEC.md does not list {missing}"
