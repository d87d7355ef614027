"""The compiled-kernel cache is keyed by every compiled source, so a stale kernel cannot load."""

import ast
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from lfa_sim import cache

PACKAGE = pathlib.Path(cache.__file__).resolve().parent


def compiled_modules():
    """The modules of lfa_sim that compile code: they import numba or a room's ``_jit`` hook."""
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [a.name for a in node.names]
            if any(n == "numba" or n.startswith("numba.") or n.endswith("_jit") for n in names):
                yield path
                break


def test_every_compiled_module_lives_in_a_keyed_room():
    rooms = {PACKAGE / room for room in cache.ROOMS}
    found = list(compiled_modules())
    assert len(found) > 10
    outside = [p for p in found if not any(r in p.parents for r in rooms)]
    assert not outside, f"compiled code outside the cache key's rooms: {outside}"


@pytest.mark.parametrize("room", cache.ROOMS)
def test_cache_folder_follows_the_sources_of_every_room(tmp_path, monkeypatch, room):
    copy = tmp_path / "lfa_sim"
    for r in cache.ROOMS:
        shutil.copytree(PACKAGE / r, copy / r, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache, "_HERE", str(copy))
    before = cache.sources_digest()
    assert before == cache.sources_digest()
    target = sorted((copy / room).glob("*.py"))[-1]
    with open(target, "a") as fh:
        fh.write("\n# an edit\n")
    assert cache.sources_digest() != before


def test_numba_uses_the_keyed_folder_unless_told_otherwise(monkeypatch):
    import numba

    assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"]
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/else")
    cache.configure()
    assert os.environ["NUMBA_CACHE_DIR"] == "/somewhere/else"


PROBE = """
import sys
sys.path.insert(0, sys.argv[1])
import lfa_sim
assert lfa_sim.__file__.startswith(sys.argv[1]), lfa_sim.__file__
from lfa_sim.config import scenes
eng = scenes.load("table1").engine()
print(repr(float(eng.advance(200).data["piezo_extension"][-1])))
"""


def test_an_edited_component_is_compiled_anew_into_the_tick_loop(tmp_path):
    """The bug this key fixes: an edit of instrument/piezo.py left the cached tick loop (which
    has the piezo compiled into it) giving the old output until the cache was cleared."""
    pkg = tmp_path / "src"
    shutil.copytree(PACKAGE, pkg / "lfa_sim", ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}

    def probe(cache="cache"):
        env["LFA_SIM_CACHE"] = str(tmp_path / cache)
        r = subprocess.run(
            [sys.executable, "-c", PROBE, str(pkg)], capture_output=True, text=True, env=env, cwd=tmp_path
        )
        assert r.returncode == 0, r.stderr
        return float(r.stdout)

    original = probe()
    piezo = pkg / "lfa_sim" / "instrument" / "piezo.py"
    src = piezo.read_text()
    assert src.count("    state[P_U] = un\n") == 1
    piezo.write_text(src.replace("    state[P_U] = un\n", "    state[P_U] = un + 1e-7\n"))
    edited = probe()
    assert edited != original  # the edit is compiled in: the loop was compiled anew
    assert probe("fresh") == edited  # what the edited source gives when compiled from scratch
    assert probe() == edited  # and from the cache the second time
