#!/usr/bin/env python3
"""The paper's experiments as Bluesky plans over the ophyd-async devices of ``lfa_ophyd``.

* ``friction_curve``: Fig. 7 as a ``list_scan`` over the drive speed: the tip
  lands at the load, each point settles by instrument time (``DriveSpeed.settle``)
  and reads the mean F_l over ``window`` s;
* ``dynamic_map``: a small Fig. 5 as a ``grid_scan`` over drive speed and
  normal force, the regime judged from each point's trace (``lfa_driver.analysis``);
* ``trace``: ``seconds`` of 10 kHz data as a fly scan: the server records them
  into its data folder and the run's documents point at the file.

Run one against a server (``lfa-sim serve fig6 --speed max``)::

    python scripts/bluesky_plans.py friction-curve --endpoint 127.0.0.1:5555
    python scripts/bluesky_plans.py trace --seconds 10

Every document is checked against event-model's schemas as it is emitted.
"""

from __future__ import annotations

import argparse
import sys
import time

import bluesky.plan_stubs as bps
import bluesky.plans as bp
import bluesky.preprocessors as bpp
from bluesky import RunEngine
from event_model import DocumentNames, schema_validators
from lfa_ophyd import LFADevice
from lfa_ophyd import plan_stubs as stubs
from ophyd_async.core import init_devices


def friction_curve(lfa, speeds, normal_force=7.2e-3, settle=5.0, window=1.0, settle_travel=60e-6):
    """Fig. 7: the mean friction force at each drive speed (a list_scan), at one load; each
    point settles ``settle`` s of instrument time (and ``settle_travel`` m of stage travel)."""
    yield from bps.stage(lfa, wait=True)
    yield from bps.mv(
        lfa.window, window, lfa.drive_speed.settle, settle, lfa.drive_speed.settle_travel, settle_travel
    )
    yield from bps.mv(lfa.normal_force, normal_force)
    uid = yield from bp.list_scan([lfa], lfa.drive_speed, list(speeds))
    yield from bps.unstage(lfa, wait=True)
    return uid


def dynamic_map(lfa, speeds, forces, settle=5.0, window=4.0):
    """A small Fig. 5: a grid_scan over drive speed (outer) and normal force (inner); each point's
    trace is what a regime is judged from (``lfa_driver.analysis.regime`` on the trace)."""
    yield from bps.stage(lfa, wait=True)
    yield from bps.mv(lfa.window, window, lfa.drive_speed.settle, settle)
    yield from bps.mv(lfa.normal_force, min(forces))
    uid = yield from bp.grid_scan(
        [lfa], lfa.drive_speed, min(speeds), max(speeds), len(speeds),
        lfa.normal_force, min(forces), max(forces), len(forces),
    )  # fmt: skip
    yield from bps.unstage(lfa, wait=True)
    return uid


def trace(lfa, seconds=1.0):
    """``seconds`` of every channel at the full rate, as a fly scan into the server's file."""
    yield from bps.stage(lfa, wait=True)
    yield from bps.open_run()
    yield from bps.mv(lfa.trace.duration, seconds)
    yield from bps.declare_stream(lfa.trace, name="trace", collect=True)
    yield from bps.kickoff(lfa.trace, wait=True)
    yield from bps.complete(lfa.trace, wait=True)
    yield from bps.collect(lfa.trace, name="trace")
    uid = yield from bps.close_run()
    yield from bps.unstage(lfa, wait=True)
    return uid


def safely(plan, lfa, stay=False):
    """``plan``, and then, however it ends (done, failed, aborted), the stage stopped and the tip
    retracted, unless ``stay`` (the stage is stopped either way)."""

    def after():
        yield from (stubs.stop_stage(lfa) if stay else stubs.retract(lfa))

    return (yield from bpp.finalize_wrapper(plan, after()))


def validated(documents: list):
    """A RunEngine callback: every document schema-checked, and kept in ``documents``."""

    def callback(name, doc):
        schema_validators[DocumentNames[name]].validate(doc)
        documents.append((name, doc))

    return callback


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("plan", choices=("friction-curve", "dynamic-map", "trace"))
    p.add_argument("--endpoint", default="127.0.0.1:5555", help="the instrument (HOST:PORT)")
    p.add_argument("--seconds", type=float, default=10.0, help="trace: seconds recorded (default 10)")
    p.add_argument("--stay", action="store_true", help="leave the tip in contact (default: retract)")
    a = p.parse_args(argv)
    RE = RunEngine({})  # noqa: N806 - Bluesky's name for it
    docs: list = []
    RE.subscribe(validated(docs))
    with init_devices():
        lfa = LFADevice(a.endpoint, name="lfa")
    tick = time.perf_counter()
    if a.plan == "friction-curve":
        RE(safely(friction_curve(lfa, [2e-6, 5e-6, 12e-6, 28e-6], normal_force=1e-3), lfa, a.stay))
        events = [d for n, d in docs if n == "event"]
        for e in events:
            print(f"v_s {e['data']['lfa-drive_speed-setpoint'] * 1e6:6.1f} um/s   "
                  f"F_l {e['data']['lfa-lateral_force_mean'] * 1e3:.4f} mN")  # fmt: skip
    elif a.plan == "dynamic-map":
        RE(safely(dynamic_map(lfa, [5e-6, 28e-6], [0.5e-3, 5e-3]), lfa, a.stay))
        print(f"{sum(n == 'event' for n, _ in docs)} points")
    else:
        RE(safely(trace(lfa, a.seconds), lfa, a.stay))
        res = next(d for n, d in docs if n == "stream_resource")
        datum = next(d for n, d in docs if n == "stream_datum")
        n = datum["indices"]["stop"] - datum["indices"]["start"]
        print(f"{n} samples in {res['uri']} ({a.seconds:g} s at 10 kHz)")
    print(f"{len(docs)} documents, all schema-valid; {time.perf_counter() - tick:.2f} s of wall time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
