"""The SECoP node against frappy-core's SecopClient, the reference client, over TCP."""

import socket
import time

import pytest
from frappy.client import SecopClient
from lfa_driver import LFA

from .conftest import free_ports

MODULES = {"normal_force", "drive_speed", "lateral_force", "depth", "piezo_extension", "instrument"}


@pytest.fixture
def node(server_factory):
    port = free_ports(1)[0]
    srv = server_factory("--secop", f"127.0.0.1:{port}", speed="max").wait_ready()
    client = SecopClient(f"127.0.0.1:{port}")
    client.connect(try_period=30)
    yield srv, client
    client.disconnect()


def code(client, module) -> int:
    return int(client.getParameter(module, "status").value[0])


def wait_idle(client, module, limit=60.0):
    deadline = time.monotonic() + limit
    while code(client, module) == 300:
        assert time.monotonic() < deadline, f"{module} stayed BUSY"
        time.sleep(0.05)


def test_frappy_describes_reads_moves_and_commands(node):
    srv, c = node
    assert set(c.modules) == MODULES
    # every parameter of every module reads, with datainfo's units and limits from the schema
    for m in c.modules:
        for p in c.modules[m]["parameters"]:
            assert c.getParameter(m, p) is not None
    target = c.modules["normal_force"]["parameters"]["target"]["datainfo"]
    assert target["unit"] == "N" and target["min"] > 0 and target["max"] <= 0.2
    assert c.modules["drive_speed"]["properties"]["interface_classes"] == ["Drivable"]
    # normal_force: a new target approaches; BUSY at once (the update comes before the changed
    # reply, so the client knows the move began), IDLE at the target
    seen = []

    def updateItem(module, parameter, item):  # noqa: N802 - frappy's callback name
        seen.append(int(item.value[0]))

    c.register_callback(("normal_force", "status"), updateItem=updateItem, callimmediately=False)
    seen.clear()
    c.setParameter("normal_force", "target", 5e-3)
    assert 300 in seen, seen  # (an update of before the change may come first)
    wait_idle(c, "normal_force")
    assert c.getParameter("instrument", "value").value.name == "in_contact"
    assert abs(c.getParameter("normal_force", "value").value - 5e-3) < 0.05 * 5e-3
    # in contact, a new target moves the setpoint
    c.setParameter("normal_force", "target", 6e-3)
    wait_idle(c, "normal_force")
    assert abs(c.getParameter("normal_force", "value").value - 6e-3) < 0.05 * 6e-3
    # drive_speed: start, then a new target while sliding: BUSY, then IDLE at the target
    c.setParameter("drive_speed", "target", 10e-6)
    c.execCommand("instrument", "start")
    wait_idle(c, "drive_speed")
    seen_speed = []

    def speed_status(module, parameter, item):
        seen_speed.append(int(item.value[0]))

    c.register_callback(("drive_speed", "status"), updateItem=speed_status, callimmediately=False)
    seen_speed.clear()
    c.setParameter("drive_speed", "target", 20e-6)
    assert 300 in seen_speed, seen_speed
    wait_idle(c, "drive_speed")
    assert abs(c.getParameter("drive_speed", "value").value - 20e-6) < 0.05 * 20e-6
    assert c.getParameter("instrument", "value").value.name == "sliding"
    c.execCommand("instrument", "stop")
    assert c.getParameter("instrument", "value").value.name == "in_contact"
    c.execCommand("instrument", "retract")
    wait_idle(c, "instrument")
    assert c.getParameter("instrument", "value").value.name == "idle"
    c.execCommand("instrument", "tare")
    # the approach as a command, to normal_force:target
    c.execCommand("instrument", "approach")
    wait_idle(c, "normal_force")
    assert c.getParameter("instrument", "value").value.name == "in_contact"
    c.execCommand("instrument", "retract")


def test_an_lfa_zmq_controller_keeps_secop_out_and_a_disconnect_gives_the_lease_back(node):
    srv, c = node
    with LFA(srv.endpoint) as lfa:
        with lfa.control():
            with pytest.raises(Exception, match="another client controls"):
                c.setParameter("drive_speed", "target", 12e-6)
            assert c.getParameter("drive_speed", "target").value != 12e-6
        c.setParameter("drive_speed", "target", 12e-6)  # the lease is free now: the node takes it
        assert lfa.status()["controlled"]
        c.disconnect()
        deadline = time.monotonic() + 30
        while lfa.status()["controlled"]:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert lfa.read("drive_speed") == 12e-6


def test_raw_lines_idn_errors_and_updates(server_factory):
    port = free_ports(1)[0]
    server_factory("--secop", f"127.0.0.1:{port}", speed="realtime").wait_ready()
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    f = s.makefile("rwb")

    def ask(text):
        f.write(text.encode() + b"\n")
        f.flush()
        return f.readline().decode().rstrip("\n")

    assert ask("*IDN?").startswith("ISSE&SINE2020,SECoP,")
    assert ask("read nothing:value").startswith('error_read nothing:value ["NoSuchModule"')
    assert ask("change depth:value 1").startswith('error_change depth:value ["ReadOnly"')
    assert ask("change normal_force:target [1,").startswith('error_change normal_force:target ["BadJSON"')
    assert ask("change normal_force:target 1.0").startswith('error_change normal_force:target ["RangeError"')
    assert ask("bogus").startswith('error_protocol . ["ProtocolError"')
    assert ask("ping 17").startswith("pong 17 [null,")
    f.write(b"activate\n")
    f.flush()
    lines = []
    while not lines or lines[-1] != "active":
        lines.append(f.readline().decode().rstrip("\n"))
    assert any(x.startswith("update normal_force:value [") for x in lines)
    assert f.readline().decode().startswith("update ")  # and then one per block
    f.close()
    s.close()
