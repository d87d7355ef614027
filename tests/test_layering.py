"""The rooms of the package and what each may import: the model (physics, numerics) below the
instrument and its engine, and none of them reaching the wire, the files or the plots."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "lfa_sim/physics": {
        "zmq",
        "h5py",
        "msgpack",
        "matplotlib",
        "lfa_sim.instrument",
        "lfa_sim.server",
        "lfa_sim.engine",
        "lfa_sim.device",
        "lfa_sim.recording",
        "lfa_sim.cli",
    },
    "lfa_sim/numerics": {"zmq", "h5py", "msgpack", "matplotlib", "lfa_sim.instrument", "lfa_sim.server"},
    "lfa_sim/instrument": {
        "zmq",
        "h5py",
        "msgpack",
        "matplotlib",
        "scipy",
        "lfa_sim.server",
        "lfa_sim.engine",
        "lfa_sim.physics",
        "lfa_sim.numerics",
        "lfa_sim.cli",
    },
    "lfa_sim/recording.py": {
        "zmq",
        "matplotlib",
        "lfa_sim.server",
        "lfa_sim.cli",
        "lfa_sim.engine",
        "lfa_sim.schema",
    },
    "lfa_sim/device.py": {"zmq", "h5py", "matplotlib", "lfa_sim.server", "lfa_sim.cli"},
    "lfa_sim/secop.py": {"zmq", "socket", "h5py", "matplotlib", "lfa_sim.server", "lfa_sim.cli"},
    "lfa_sim/engine": {
        "zmq",
        "h5py",
        "msgpack",
        "matplotlib",
        "lfa_sim.server",
        "lfa_sim.cli",
        "lfa_sim.device",
        "lfa_sim.schema",
        "lfa_sim.scenes",
    },
    "lfa_sim/quantity.py": {"numpy", "numba", "zmq", "h5py", "lfa_sim.physics", "lfa_sim.instrument"},
    "lfa_sim/schema.py": {"zmq", "h5py", "numba", "matplotlib", "lfa_sim.engine", "lfa_sim.device"},
    "lfa_sim/scenes": {"zmq", "h5py", "msgpack", "matplotlib", "lfa_sim.server", "lfa_sim.cli"},
    "drivers": {"lfa_sim", "scipy", "numba", "h5py", "matplotlib"},
    "drivers/lfa_driver": {"lfa_sim", "scipy", "numba", "h5py", "matplotlib", "bluesky", "ophyd_async"},
    "protocols": {"lfa_sim", "zmq", "scipy", "numba", "h5py", "matplotlib"},
    "scripts": {"lfa_sim"},
}


def imports_of(path: pathlib.Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                yield ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.module


BUILT = sorted(r for r in FORBIDDEN if (ROOT / r).is_file() or any((ROOT / r).rglob("*.py")))


@pytest.mark.parametrize("room", BUILT)
def test_room_imports(room):
    bad = []
    where = ROOT / room
    paths = [where] if where.is_file() else list(where.rglob("*.py"))
    assert paths, room
    for path in paths:
        for name in imports_of(path):
            for forbidden in FORBIDDEN[room]:
                if name == forbidden or name.startswith(forbidden + "."):
                    bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, bad


def test_physics_has_no_wall_clock():
    for path in (ROOT / "lfa_sim/physics").rglob("*.py"):
        names = set(imports_of(path))
        assert "time" not in names and "datetime" not in names, path
