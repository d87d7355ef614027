"""The modules that moved when the package took the folders of its architecture: their old
import paths still work for one release, as the new modules themselves, with a
DeprecationWarning naming where each went."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: old path -> new path
MOVED = {
    "lfa_sim.schema": "lfa_sim.config.schema",
    "lfa_sim.scenes": "lfa_sim.config.scenes",
    "lfa_sim.server": "lfa_sim.device.zmq.serving",
    "lfa_sim.budgets": "lfa_sim.device.budgets",
    "lfa_sim.secop": "lfa_sim.device.secop.node",
    "lfa_sim.secop_server": "lfa_sim.device.secop.shell",
    "lfa_sim.recording": "lfa_sim.outputs.recording",
    "lfa_sim.writers": "lfa_sim.outputs.writers",
    "lfa_sim.plots": "lfa_sim.outputs.plots",
    "lfa_sim.measure": "lfa_sim.outputs.measure",
    "lfa_sim.sweep": "lfa_sim.outputs.sweep",
    "lfa_sim.calibration": "lfa_sim.engine.calibration",
}
#: the release that drops the old paths
UNTIL = "0.3"


class _OldPath(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(
            f"{spec.name} moved to {new}; the old path is kept until lfa-sim {UNTIL}",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(new)  # the module itself: one set of globals

    def exec_module(self, module):
        pass


def install() -> None:
    if not any(isinstance(f, _OldPath) for f in sys.meta_path):
        sys.meta_path.append(_OldPath())
