"""The device state machine, driven without sockets: states, commands, lease, interlocks, retries."""

import pytest
from lfa_protocol import LFAError, Request

from lfa_sim.device.core import Device


def ask(dev, op, name=None, value=None, client=None, now=0.0, rid=None, **args):
    ask.n = getattr(ask, "n", 0) + 1
    return dev.handle(Request(id=rid if rid is not None else ask.n, op=op, name=name, value=value,
                              args=args, client=client), now)  # fmt: skip


def run_until(dev, state, limit=2000):
    for _ in range(limit):
        if dev.state == state:
            return
        dev.advance()
    raise AssertionError(f"never reached {state}, stuck in {dev.state}")


@pytest.fixture
def dev():
    return Device("fig6", lease_time=2.0)


def test_the_states_of_an_acquisition(dev):
    tok = ask(dev, "lease", value="acquire")["token"]
    assert dev.state == "idle"
    with pytest.raises(LFAError, match="IsBusy"):
        ask(dev, "do", "start", client=tok)  # not in contact yet
    ask(dev, "do", "approach", client=tok, normal_force=7.2e-3)
    assert dev.state == "approaching"
    run_until(dev, "in_contact")
    ask(dev, "change", "drive_speed", 28e-6, client=tok)
    ask(dev, "do", "start", client=tok)
    run_until(dev, "sliding")
    blocks = [dev.advance() for _ in range(5)]
    assert [b["seq"] for b in blocks] == list(range(blocks[0]["seq"], blocks[0]["seq"] + 5))
    assert blocks[-1]["channels"]["stage_position"][-1] > blocks[0]["channels"]["stage_position"][0]
    ask(dev, "do", "stop", client=tok)
    ask(dev, "do", "retract", client=tok)
    run_until(dev, "idle")


def test_writes_need_the_lease_and_a_lapsed_lease_trips_a_fault(dev):
    with pytest.raises(LFAError) as err:
        ask(dev, "change", "drive_speed", 1e-6)
    assert err.value.error_class == "NotControlling"
    tok = ask(dev, "lease", value="acquire", now=0.0)["token"]
    with pytest.raises(LFAError, match="IsBusy"):
        ask(dev, "lease", value="acquire", now=1.0)  # someone else
    ask(dev, "do", "approach", client=tok, now=1.0)
    ask(dev, "lease", value="renew", client=tok, now=1.5)
    dev.check_lease(3.4)
    assert dev.state == "approaching"  # renewed in time
    with pytest.raises(LFAError, match="NotControlling"):
        ask(dev, "lease", value="renew", client="not-the-token", now=3.4)
    dev.check_lease(3.6)
    assert dev.state == "fault" and "lease" in dev.fault
    assert dev.engine.phase == "retracting"
    tok2 = ask(dev, "lease", value="acquire", now=5.0)["token"]
    assert tok2 != tok
    with pytest.raises(LFAError, match="Fault"):
        ask(dev, "change", "drive_speed", 1e-6, client=tok2, now=5.0)
    while not dev.engine.retracted:
        dev.advance()
    ask(dev, "do", "clear_fault", client=tok2, now=5.0)
    assert dev.state == "idle"


def test_a_retry_is_answered_but_not_run_again(dev):
    tok = ask(dev, "lease", value="acquire")["token"]
    first = ask(dev, "do", "approach", client=tok, rid=77)
    again = ask(dev, "do", "approach", client=tok, rid=77)  # the same request, retried
    assert first == again
    with pytest.raises(LFAError, match="IsBusy"):
        ask(dev, "do", "approach", client=tok, rid=78)  # a new one is refused: approaching already


def test_interlocks(dev):
    tok = ask(dev, "lease", value="acquire")["token"]
    # a load beyond what the piezo can reach: it runs into its end stop while approaching
    ask(dev, "do", "approach", client=tok, normal_force=0.14)
    run_until(dev, "fault")
    assert "piezo" in dev.fault
    while not dev.engine.retracted:
        dev.advance()
    ask(dev, "do", "clear_fault", client=tok)
    ask(dev, "do", "sim.inject_fault", client=tok, text="test")
    assert dev.state == "fault" and dev.fault == "test"


def test_bad_values_name_the_field(dev):
    tok = ask(dev, "lease", value="acquire")["token"]
    cases = [
        (("change", "normal_force_setpoint", 1.0), "RangeError"),
        (("change", "normal_force_setpoint", "7 mN"), "WrongType"),
        (("change", "state", 1.0), "ReadOnly"),
        (("change", "nonsense", 1.0), "NoSuchParameter"),
        (("do", "launch", None), "NoSuchCommand"),
        (("read", "nonsense", None), "NoSuchParameter"),
    ]
    for (op, name, value), cls in cases:
        with pytest.raises(LFAError) as err:
            ask(dev, op, name, value, client=tok)
        assert err.value.error_class == cls and err.value.field
    d = ask(dev, "describe")
    assert d["drive_speed"]["units"] == "m/s" and d["drive_speed"]["readonly"] is False


DRIFTING = """
[heads.lateral]
drift = 2e-8
[heads.normal]
drift = 2e-8
"""


def test_tare_zeroes_the_drifted_forces_and_the_pace_is_real_time_with_nobody_in_control():
    """Seeded noise: the same numbers on every run.  Ten times the default drift, 300 s idle."""
    import numpy as np

    dev = Device("fig6", lease_time=1e9)
    tok = ask(dev, "lease", value="acquire")["token"]
    ask(dev, "do", "sim.load_scene", client=tok, toml=DRIFTING)

    def mean_forces(n=10):
        b = [dev.advance()["channels"] for _ in range(n)]
        return np.array([np.mean([np.mean(c[k]) for c in b]) for k in ("normal_force", "lateral_force")])

    for _ in range(3000):
        dev.advance()
    before = mean_forces()
    ask(dev, "do", "tare", client=tok)
    after = mean_forces()
    assert np.max(np.abs(before)) > 1e-5  # hundreds of nm of drift, times the springs
    assert np.all(np.abs(after) < 0.1 * np.abs(before)), (before, after)
    # in contact, no tare
    ask(dev, "do", "approach", client=tok, normal_force=2e-3)
    with pytest.raises(LFAError, match="IsBusy"):
        ask(dev, "do", "tare", client=tok)
    # the pace: at max only while someone controls
    dev.time_scale = float("inf")
    assert dev.pace == float("inf")
    ask(dev, "lease", value="release", client=tok)
    assert dev.pace == 1.0
