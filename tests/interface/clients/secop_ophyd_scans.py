"""Bluesky over SECoP with secop-ophyd, as a lab user runs it: run in a venv of its own (secop-ophyd
0.19.3 needs ophyd-async <= 0.19.3 and bluesky < 1.16), against a node at 127.0.0.1:PORT.

The tip lands at ``--normal-force``, then ``--scans`` list_scans over the drive speed read the
lateral force and the drive speed at each point.  Prints one JSON line: each scan's events
(target and measured speed, mean lateral force) and the versions it ran with.
"""

import argparse
import json
import sys
from importlib.metadata import version

import bluesky.plan_stubs as bps
import bluesky.plans as bp
from bluesky import RunEngine
from ophyd_async.core import init_devices
from secop_ophyd.SECoPDevices import SECoPNodeDevice


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--normal-force", type=float, default=5e-3)
    p.add_argument("--speeds", type=float, nargs="+", default=[5e-6, 12e-6, 28e-6])
    p.add_argument("--scans", type=int, default=2)
    a = p.parse_args()
    RE = RunEngine({})  # noqa: N806 - Bluesky's name for it
    docs = []
    RE.subscribe(lambda name, doc: docs.append((name, doc)))
    with init_devices():
        node = SECoPNodeDevice(f"127.0.0.1:{a.port}", name="lfa")
    RE(bps.mv(node.normal_force, a.normal_force))
    scans = []
    for _ in range(a.scans):
        docs.clear()
        RE(bp.list_scan([node.lateral_force, node.drive_speed], node.drive_speed, a.speeds))
        events = [d["data"] for n, d in docs if n == "event"]
        # the node device names its signals after the node's equipment id: "<id>-drive_speed" is
        # the module's value (hinted), "<id>-drive_speed-target" its target
        scans.append([{_short(k): v for k, v in e.items()} for e in events])
    versions = {m: version(m) for m in ("secop-ophyd", "ophyd-async", "bluesky", "frappy-core")}
    print(json.dumps({"scans": scans, "versions": versions}))
    return 0


def _short(key: str) -> str:
    """``lfa-sim-drive_speed-target`` -> ``drive_speed-target``; ``lfa-sim-drive_speed`` ->
    ``drive_speed`` (the module's value)."""
    for module in ("drive_speed", "lateral_force", "normal_force"):
        if module in key:
            return module + key.split(module, 1)[1]
    return key


if __name__ == "__main__":
    sys.exit(main())
