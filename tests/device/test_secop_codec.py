"""The SECoP codec, sans-I/O: lines in and out, limits before JSON, errors by class."""

import math

import lfa_secop as S
import pytest

from lfa_sim.device.core import Device
from lfa_sim.device.secop.node import Node


@pytest.mark.parametrize(
    "raw,cls",
    [
        (b"", "ProtocolError"),
        (b"\xff\xfe", "ProtocolError"),
        (b"read x:y " + b"1" * (S.MAX_LINE + 1), "ProtocolError"),
        (b"launch x", "ProtocolError"),
        (b"change m:p NaN", "BadJSON"),
        (b"change m:p [[[", "BadJSON"),
    ],
)
def test_bad_lines_are_refused_before_they_reach_a_module(raw, cls):
    with pytest.raises(S.SecopError) as err:
        S.parse(raw)
    assert err.value.error_class == cls


def test_a_line_round_trips_and_never_carries_nan():
    m = S.parse(S.line("change", "normal_force:target", 5e-3).rstrip(b"\n"))
    assert (m.action, m.specifier, m.data) == ("change", "normal_force:target", 5e-3)
    assert S.value(math.nan, 1.0) == [None, {"t": 1.0}]
    with pytest.raises(ValueError):
        S.line("update", "m:p", [math.inf, {}])


def test_lfa_error_classes_map_to_secop_ones():
    assert S.SecopError("NotControlling", "x").error_class == "Impossible"
    assert S.SecopError("Fault", "x").error_class == "IsError"
    assert S.SecopError("RangeError", "x").error_class == "RangeError"


def test_the_node_describes_every_module_with_units_and_answers_without_sockets():
    node = Node(Device("fig6"))
    node.connect("a")
    desc = node.describe()["modules"]
    for name, mod in desc.items():
        for acc, a in mod["accessibles"].items():
            info = a["datainfo"]
            if info["type"] == "double":
                assert info["unit"], (name, acc)
    out = node.handle("a", b"read normal_force:target", 0.0, 1.0)
    assert out == [("a", S.line("reply", "normal_force:target", [7.2e-3, {"t": 1.0}]))]
    err = node.handle("a", b"do instrument:_start", 0.0, 1.0)[0][1]
    assert err.startswith(b'error_do instrument:_start ["Impossible"')  # not in contact yet


def test_a_fault_inside_the_node_is_an_error_reply_not_a_dead_server(monkeypatch):
    node = Node(Device("fig6"))
    node.connect("a")

    def broken(module, param):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(node, "_get", broken)
    out = node.handle("a", b"read normal_force:value", 0.0, 1.0)[0][1]
    assert out.startswith(b'error_read normal_force:value ["InternalError"')
