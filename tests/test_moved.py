"""The modules that moved into the architecture's folders keep their old import paths for one
release: the old path gives the new module itself (one set of globals), with a
DeprecationWarning that names where it went."""

import json
import subprocess
import sys

from lfa_sim._moved import MOVED, UNTIL

PROBE = r"""
import importlib, json, warnings
import lfa_sim
from lfa_sim._moved import MOVED
out = {}
for old, new in MOVED.items():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        mod = importlib.import_module(old)
    out[old] = {"same": mod is importlib.import_module(new),
                "warnings": [(c.category.__name__, str(c.message)) for c in w]}
from lfa_sim.server import make_keys, Server, ServeOptions  # what the old server module held
from lfa_sim.device import Device, COMMANDS, PARAMETERS, STATES  # a module then, a package now
print(json.dumps(out))
"""


def test_every_old_path_is_the_new_module_with_a_warning():
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == set(MOVED)
    for old, new in MOVED.items():
        assert out[old]["same"], old
        assert out[old]["warnings"] == [
            ["DeprecationWarning", f"{old} moved to {new}; the old path is kept until lfa-sim {UNTIL}"]
        ], old


def test_the_package_itself_imports_no_old_path():
    # nothing of the package warns: every import inside it is a new path
    r = subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c",
         "import lfa_sim.cli, lfa_sim.device.zmq.serving, lfa_sim.outputs.sweep, lfa_sim.bench"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
