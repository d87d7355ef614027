"""The compiled-kernel cache is keyed by the kernel sources, so a stale kernel cannot load."""

import os
import shutil

from lfa_sim import _cache


def test_cache_folder_follows_the_sources(tmp_path, monkeypatch):
    # a copy of the package sources: editing one kernel file changes the folder
    src = os.path.dirname(_cache.__file__)
    copy = tmp_path / "lfa_sim"
    for room in ("physics", "numerics"):
        shutil.copytree(os.path.join(src, room), copy / room, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(_cache, "_HERE", str(copy))
    before = _cache.sources_digest()
    assert before == _cache.sources_digest()
    with open(copy / "physics" / "material.py", "a") as fh:
        fh.write("\n# an edit\n")
    assert _cache.sources_digest() != before


def test_numba_uses_the_keyed_folder_unless_told_otherwise(monkeypatch):
    import numba

    assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"]
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/else")
    _cache.configure()
    assert os.environ["NUMBA_CACHE_DIR"] == "/somewhere/else"
