"""The SECoP node against frappy-core's SecopClient, the reference client, over TCP."""

import json
import socket
import time

import pytest
from frappy.client import SecopClient
from lfa_driver import LFA

from lfa_sim.device.tables import STATES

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

    c.register_callback(("normal_force", "status"), updateItem=updateItem)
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
    c.execCommand("instrument", "start")  # frappy strips the custom prefix
    wait_idle(c, "drive_speed")
    seen_speed = []

    def speed_status(module, parameter, item):
        seen_speed.append(int(item.value[0]))

    c.register_callback(("drive_speed", "status"), updateItem=speed_status)
    seen_speed.clear()
    c.setParameter("drive_speed", "target", 20e-6)
    assert 300 in seen_speed, seen_speed
    wait_idle(c, "drive_speed")
    assert abs(c.getParameter("drive_speed", "value").value - 20e-6) < 0.05 * 20e-6
    assert c.getParameter("instrument", "value").value.name == "sliding"
    c.execCommand("instrument", "_stop")  # "stop" is predefined: the prefix stays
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


class Raw:
    """A SECoP client of a few lines: a socket, lines out, lines in."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=20)
        self.f = self.sock.makefile("rwb")

    def send(self, text: str | bytes):
        self.f.write((text.encode() if isinstance(text, str) else text) + b"\n")
        self.f.flush()

    def line(self) -> str:
        return self.f.readline().decode().rstrip("\n")

    def ask(self, text: str) -> str:
        """The reply to ``text`` (updates that come first are passed over)."""
        self.send(text)
        while (x := self.line()).startswith("update "):
            pass
        return x

    def close(self):
        self.f.close()
        self.sock.close()


def test_raw_lines_in_every_form_the_specification_gives(server_factory):
    port = free_ports(1)[0]
    server_factory("--secop", f"127.0.0.1:{port}", speed="realtime").wait_ready()
    c = Raw(port)
    assert c.ask("*IDN?").startswith("ISSE&SINE2020,SECoP,")
    assert c.ask("read nothing:value").startswith('error_read nothing:value ["NoSuchModule"')
    assert c.ask("change depth:value 1").startswith('error_change depth:value ["ReadOnly"')
    assert c.ask("change normal_force:target [1,").startswith('error_change normal_force:target ["BadJSON"')
    out_of_range = c.ask("change normal_force:target 1.0")
    assert out_of_range.startswith('error_change normal_force:target ["RangeError"')
    # unknown actions: error_<action> <specifier> (frappy's server; the specification's example)
    assert c.ask("bogus").startswith('error_bogus  ["ProtocolError"')
    assert c.ask("meas:volt?").startswith('error_meas:volt?  ["ProtocolError"')
    assert c.ask('logging normal_force "off"').startswith('error_logging normal_force ["ProtocolError"')
    # ping with and without an identifier
    assert c.ask("ping 17").startswith("pong 17 [null,")
    assert c.ask("ping").startswith("pong  [null,")
    # a command in the wrong state: Impossible (the instrument is not moving on its own)
    assert c.ask("do instrument:_start").startswith('error_do instrument:_start ["Impossible"')
    # module-wise activation: that module's updates only, until it is deactivated
    c.send("activate normal_force")
    lines = []
    while not lines or lines[-1] != "active normal_force":
        lines.append(c.line())
    assert all(x.startswith("update normal_force:") for x in lines[:-1]) and len(lines) > 2
    later = [c.line() for _ in range(5)]
    assert all(x.startswith("update normal_force:") for x in later), later
    c.send("deactivate normal_force")
    while (x := c.line()) != "inactive normal_force":
        assert x.startswith("update normal_force:")
    c.send("activate")
    lines = []
    while not lines or lines[-1] != "active":
        lines.append(c.line())
    assert {x.split()[1].split(":")[0] for x in lines[:-1]} == MODULES
    assert c.line().startswith("update ")  # and then as the poll intervals pass
    c.close()
    # a line over 64 KiB: an error reply, then the connection is closed
    c = Raw(port)
    c.send(b"read normal_force:value " + b"x" * (70 << 10))
    assert c.line().startswith('error_read normal_force:value ["ProtocolError"')
    assert c.f.readline() == b""  # closed
    c.close()


def test_stop_at_the_target_is_harmless_and_a_new_target_moves_the_stage(server_factory):
    port = free_ports(1)[0]
    server_factory("--secop", f"127.0.0.1:{port}", speed="realtime").wait_ready()
    c = Raw(port)

    def value(spec):
        return json.loads(c.ask(f"read {spec}").split(" ", 2)[2])[0]

    def idle(module):
        deadline = time.monotonic() + 60
        while value(f"{module}:status")[0] == 300:
            assert time.monotonic() < deadline, f"{module} stayed BUSY"
            time.sleep(0.05)

    assert c.ask("change normal_force:target 5e-3").startswith("changed normal_force:target [0.005,")
    idle("normal_force")
    assert c.ask("change drive_speed:target 10e-6").startswith("changed ")  # in contact: it moves
    idle("drive_speed")
    assert value("instrument:value") == STATES.index("sliding")
    assert c.ask("do drive_speed:stop").startswith("done drive_speed:stop ")
    time.sleep(0.3)
    assert value("instrument:value") == STATES.index("sliding")  # at the target: nothing changed
    assert value("drive_speed:value") == pytest.approx(10e-6, rel=0.03)
    c.ask("do instrument:_stop")  # the stage stops; a new target drives it again
    assert value("instrument:value") == STATES.index("in_contact")
    c.ask("change drive_speed:target 20e-6")
    idle("drive_speed")
    assert value("drive_speed:value") == pytest.approx(20e-6, rel=0.03)
    c.close()
