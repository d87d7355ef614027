"""The SECoP node's contracts, sans-I/O: the forms of SECoP 1.0 (V2019-09-16) and frappy's server,
module-wise activation, paced updates, a harmless stop at the target, and error classes."""

import json

import lfa_secop as S
import pytest

from lfa_sim.device.core import Device
from lfa_sim.device.secop.node import UPDATE_RATE, Node

#: the accessibles SECoP predefines; any other must carry the custom prefix "_"
PREDEFINED = {"value", "status", "target", "pollinterval", "stop"}


class Wire:
    """A node and its device, driven block by block; a client's lines in, the lines out."""

    def __init__(self, scene="fig6"):
        self.node = Node(Device(scene))
        self.node.connect("a")
        self.wall = 1000.0

    def ask(self, text: str, conn="a") -> list[str]:
        now = self.node.device.engine.time
        out = self.node.handle(conn, text.encode(), now, self.wall)
        return [line.decode().rstrip("\n") for c, line in out if c == conn]

    def blocks(self, n: int, dt: float = 0.1) -> list[str]:
        """``n`` blocks, ``dt`` s of wall time apart; the lines they sent to "a"."""
        out = []
        for _ in range(n):
            self.wall += dt
            blk = self.node.device.advance()
            sent = self.node.after_block(blk, self.wall)
            out += [line.decode().rstrip("\n") for c, line in sent if c == "a"]
        return out

    def status(self, module: str) -> int:
        return json.loads(self.ask(f"read {module}:status")[0].split(" ", 2)[2])[0][0]

    def until_idle(self, module: str, limit: int = 400):
        for _ in range(limit):
            if self.status(module) != S.BUSY:
                return
            self.blocks(1)
        raise AssertionError(f"{module} stayed BUSY")

    def state(self) -> str:
        return self.node.device.state


@pytest.fixture
def wire():
    return Wire()


def test_an_unknown_action_is_answered_as_error_of_that_action_with_its_specifier(wire):
    # frappy's server and the specification's example (`meas:volt?` -> `error_meas:volt?  [...]`)
    (line,) = wire.ask('logging normal_force "off"')
    assert line.startswith('error_logging normal_force ["ProtocolError",')
    (line,) = wire.ask("meas:volt?")
    assert line.startswith('error_meas:volt?  ["ProtocolError",')
    (line,) = wire.ask("read nothing:value")
    assert line.startswith('error_read nothing:value ["NoSuchModule",')
    # what is echoed is printable and short, whatever came in
    (line,) = wire.ask("bo\x01gus " + "x" * 5000)
    assert line.startswith("error_bogus ") and len(line) < 1500 and "\x01" not in line


def test_ping_with_and_without_an_identifier(wire):
    assert wire.ask("ping 17")[0].startswith("pong 17 [null,")
    assert wire.ask("ping")[0].startswith("pong  [null,")  # two spaces: an empty identifier


def test_activation_is_module_wise(wire):
    lines = wire.ask("activate normal_force")
    assert lines[-1] == "active normal_force"
    assert lines[:-1] and all(x.startswith("update normal_force:") for x in lines[:-1])
    later = wire.blocks(5)
    assert later and all(x.startswith("update normal_force:") for x in later)
    assert wire.ask("activate depth")[-1] == "active depth"
    assert {x.split()[1].split(":")[0] for x in wire.blocks(5)} == {"normal_force", "depth"}
    assert wire.ask("deactivate normal_force") == ["inactive normal_force"]
    assert {x.split()[1].split(":")[0] for x in wire.blocks(5)} == {"depth"}
    assert wire.ask("deactivate") == ["inactive"]
    assert wire.blocks(5) == []
    assert wire.ask("activate nothing")[0].startswith('error_activate nothing ["NoSuchModule"')


def test_custom_accessibles_carry_the_prefix_and_stop_is_only_on_drivables(wire):
    for name, module in wire.node.describe()["modules"].items():
        for acc in module["accessibles"]:
            assert acc in PREDEFINED or acc.startswith("_"), (name, acc)
        drivable = "Drivable" in module["interface_classes"]
        assert ("stop" in module["accessibles"]) == drivable, name


def test_updates_are_paced_by_pollinterval_and_resolution(wire):
    wire.ask("activate")
    # 2 000 blocks at 1 ms of wall time each, as at --speed max: 2 s of wall time
    lines = wire.blocks(2000, dt=0.001)
    assert len(lines) <= 2.0 * UPDATE_RATE + 2 * UPDATE_RATE  # the rate and its burst
    assert len(lines) > 20  # and updates do come
    # an unchanged value is not sent again: the target is sent by activate, and not since
    assert not any(x.startswith("update normal_force:target ") for x in lines)
    # a slower poll interval slows that module's updates
    changed = wire.ask("change lateral_force:pollinterval 1.0")[-1]
    assert changed.startswith("changed lateral_force:pollinterval [1.0,")
    few = [x for x in wire.blocks(2000, dt=0.001) if x.startswith("update lateral_force:value ")]
    assert 1 <= len(few) <= 3
    assert wire.ask("change lateral_force:pollinterval 0.001")[0].startswith(
        'error_change lateral_force:pollinterval ["RangeError"'
    )


def test_a_status_change_is_sent_at_once(wire):
    wire.ask("activate")
    wire.blocks(3)
    lines = wire.ask("change normal_force:target 5e-3")
    assert lines[0].startswith("update normal_force:status [[300,")  # BUSY before the reply
    assert lines[-1].startswith("changed normal_force:target [0.005,")
    seen = []
    for _ in range(400):
        seen += wire.blocks(1, dt=0.001)  # the poll interval has not passed between these blocks
        if any(x.startswith("update normal_force:status [[100,") for x in seen):
            break
    assert any(x.startswith("update normal_force:status [[100,") for x in seen)


def test_commands_in_the_wrong_state_are_impossible_busy_or_error(wire):
    (line,) = wire.ask("do instrument:_start")  # retracted: not in contact
    assert line.startswith('error_do instrument:_start ["Impossible",')
    wire.ask("change normal_force:target 5e-3")
    assert wire.state() == "approaching"
    (line,) = wire.ask("do instrument:_tare")  # the approach runs: busy
    assert line.startswith('error_do instrument:_tare ["IsBusy",')
    wire.ask("do instrument:_retract")
    wire.until_idle("instrument")
    wire.node.device.trip("an interlock")
    (line,) = wire.ask("do instrument:_tare")
    assert line.startswith('error_do instrument:_tare ["IsError",')


def test_stop_at_the_target_is_harmless_and_a_new_target_always_moves_the_stage(wire):
    wire.ask("change normal_force:target 5e-3")
    wire.until_idle("normal_force")
    assert wire.state() == "in_contact"
    wire.ask("change drive_speed:target 10e-6")  # in contact: the stage starts
    assert wire.state() == "sliding"
    wire.until_idle("drive_speed")
    assert wire.ask("do drive_speed:stop")[-1].startswith("done drive_speed:stop ")  # at the target
    assert wire.state() == "sliding"  # nothing changed
    wire.ask("change drive_speed:target 20e-6")
    assert wire.status("drive_speed") == S.BUSY
    wire.ask("do drive_speed:stop")  # while it accelerates: the stage stops
    assert wire.state() == "in_contact" and wire.status("drive_speed") == S.IDLE
    wire.ask("change drive_speed:target 15e-6")  # and a new target moves it again
    assert wire.state() == "sliding"
    wire.until_idle("drive_speed")
    value = json.loads(wire.ask("read drive_speed:value")[0].split(" ", 2)[2])[0]
    assert value == pytest.approx(15e-6, rel=0.03)
    # the normal force's stop during an approach retracts; at its target it changes nothing
    assert wire.ask("do normal_force:stop")[-1].startswith("done normal_force:stop ")
    assert wire.state() == "sliding"
