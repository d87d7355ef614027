"""Failures are states: whatever fails inside the instrument's step latches a fault with its
reason, and the device and its server go on (same session, the clock and the blocks in order)."""

import h5py
import numpy as np
import pytest

from lfa_sim.device.core import Device
from lfa_sim.device.zmq.serving import ServeOptions, Server
from lfa_sim.errors import SolverError

from ..interface.conftest import free_ports


def sliding(device: Device):
    device.lease("acquire", None, 0.0)
    device.engine.approach(5e-3)
    for _ in range(5):
        device.advance()
    device.engine.start()
    device.advance()
    assert device.state == "sliding"


@pytest.mark.parametrize(
    "failure,reason",
    [
        (
            SolverError("the contact integration failed at t = 1 s: step size too small"),
            "step size too small",
        ),
        (ZeroDivisionError("a bug in a component"), "ZeroDivisionError: a bug in a component"),
    ],
)
def test_an_error_inside_the_step_latches_a_fault_and_the_device_goes_on(monkeypatch, failure, reason):
    dev = Device("fig6")
    sliding(dev)
    session, seq, t = dev.session, dev.seq, dev.engine.time
    engine = dev.engine

    def fails(n):
        raise failure

    monkeypatch.setattr(engine, "advance", fails)
    blk = dev.advance()  # no exception
    assert dev.state == "fault" and dev.fault.startswith("hardware error") and reason in dev.fault
    assert dev.session == session and blk["seq"] == seq and blk["t0"] > t  # the same time line
    assert dev.engine is not engine  # a fresh instrument took over, retracted
    for _ in range(3):
        dev.advance()
    assert dev.seq == seq + 4 and dev.state == "fault"


def test_a_state_gone_non_finite_is_a_fault_not_published_nans(monkeypatch):
    dev = Device("fig6")
    sliding(dev)
    engine = dev.engine
    real = engine.advance

    def poisoned(n):
        blk = real(n)
        blk.data["lateral_force"][3:] = np.nan
        return blk

    monkeypatch.setattr(engine, "advance", poisoned)
    blk = dev.advance()
    assert dev.state == "fault" and "non-finite" in dev.fault
    assert np.all(np.isfinite(blk["channels"]["lateral_force"]))


def test_the_server_survives_a_failing_recording_write(monkeypatch, tmp_path):
    p1, p2 = free_ports()
    lines = []
    srv = Server(
        ServeOptions(
            scene="fig6", bind=f"tcp://127.0.0.1:{p1}", data_bind=f"tcp://127.0.0.1:{p2}",
            record=str(tmp_path / "rec.h5"), log=lines.append,
        )
    )  # fmt: skip
    try:
        for _ in range(25):  # two whole seconds written
            srv._step()
        rec = srv.recorder

        def broken(*a, **k):
            raise OSError(28, "No space left on device (injected)")

        monkeypatch.setattr(rec, "flush", broken)
        for _ in range(15):
            srv._step()  # no exception
        assert rec.error and "No space left" in rec.error
        assert any("serving goes on" in line for line in lines)
        seq = srv.device.seq
        srv._step()
        assert srv.device.seq == seq + 1 and not srv.device.fault
        with h5py.File(tmp_path / "rec.h5", "r") as f:  # readable, with what was written
            assert f["entry/instrument/lateral_force/value"].shape[0] >= 20_000
    finally:
        srv.close()


def test_the_server_survives_a_failure_outside_the_device(monkeypatch):
    p1, p2 = free_ports()
    lines = []
    srv = Server(ServeOptions(scene="fig6", bind=f"tcp://127.0.0.1:{p1}", data_bind=f"tcp://127.0.0.1:{p2}",
                              log=lines.append))  # fmt: skip
    try:

        def broken():
            raise KeyError("a bug after the block")

        monkeypatch.setattr(srv, "_reply_due_waits", broken)
        srv._step()
        assert srv.device.state == "fault" and "KeyError" in srv.device.fault
        assert any("serving goes on" in line for line in lines)
        monkeypatch.undo()
        srv._step()
    finally:
        srv.close()
