"""The rooms of the package and what each may import. The layering itself is import-linter's
contracts in pyproject.toml (``lint-imports``, run by .ci/run); here: that those contracts cover
every room, that no room reaches into another's private names, and what is not a package
(the scripts) or not an import (the wall clock)."""

import ast
import pathlib
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "lfa_sim"


def imports_of(path: pathlib.Path):
    """``(module, names)`` of each import of ``path``, relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(ROOT).with_suffix("").parts
    pkg = rel[:-1] if rel[-1] != "__init__" else rel[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(pkg[: len(pkg) - node.level + 1])
                yield (
                    ".".join(base + ([node.module] if node.module else [])),
                    tuple(a.name for a in node.names),
                )
            else:
                yield node.module, tuple(a.name for a in node.names)


def contracts():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def test_the_layers_contract_names_every_room():
    layers = contracts()[0]["layers"]
    named = {m.strip() for layer in layers for m in layer.split("|")}
    rooms = {
        f"lfa_sim.{p.stem if p.is_file() else p.name}"
        for p in PACKAGE.iterdir()
        if (p.suffix == ".py" or (p / "__init__.py").exists()) and p.name not in ("__init__.py", "_moved.py")
    }
    assert rooms - named == set(), "a room the layers contract does not place"
    assert named - rooms == set(), "the contract names a room that is not there"


def test_the_device_contract_names_every_part_of_the_device():
    device = [c for c in contracts() if c["type"] == "layers" and "device" in c["name"]][0]
    named = {m.strip() for layer in device["layers"] for m in layer.split("|")}
    parts = {
        f"lfa_sim.device.{p.stem if p.is_file() else p.name}"
        for p in (PACKAGE / "device").iterdir()
        if (p.suffix == ".py" or (p / "__init__.py").exists()) and p.name != "__init__.py"
    }
    assert parts == named


def _room(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "lfa_sim" else parts[0]


def test_no_room_imports_another_rooms_private_names():
    bad = []
    for path in PACKAGE.rglob("*.py"):
        if path == PACKAGE / "__init__.py":
            continue  # the package itself: it sets up its leaves (the cache, the moved paths)
        mine = _room(".".join(path.relative_to(ROOT).with_suffix("").parts))
        for module, names in imports_of(path):
            if not module or not module.startswith("lfa_sim") or _room(module) == mine:
                continue
            hidden = [n for n in names if n.startswith("_") and not n.startswith("__")]
            hidden += [p for p in module.split(".")[1:] if p.startswith("_")]
            if hidden:
                bad.append(f"{path.relative_to(ROOT)}: {module} {hidden}")
    assert not bad, bad


def test_scripts_import_the_drivers_only():
    bad = []
    for path in (ROOT / "scripts").rglob("*.py"):
        for module, _ in imports_of(path):
            if module and module.split(".")[0] == "lfa_sim":
                bad.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not bad, bad


def test_physics_has_no_wall_clock():
    for path in (PACKAGE / "physics").rglob("*.py"):
        names = {m for m, _ in imports_of(path)}
        assert "time" not in names and "datetime" not in names, path
