"""Where numba keeps the compiled kernels: a folder per version of their sources.

numba's on-disk cache checks only the file that defines a function, not the
files it calls into: edit ``material.py`` and a cached integrator in
``numerics/`` would keep the old stress law compiled in.  So every compiled
module shares one cache folder named by a digest of all the kernel sources
(``physics/`` and ``numerics/``); a changed source gets a fresh folder and
a stale kernel can never be loaded.  An explicit ``NUMBA_CACHE_DIR`` wins.
"""

from __future__ import annotations

import hashlib
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
_ROOMS = ("physics", "numerics")


def sources_digest() -> str:
    h = hashlib.sha256()
    for room in _ROOMS:
        folder = os.path.join(_HERE, room)
        for name in sorted(os.listdir(folder)):
            if name.endswith(".py"):
                with open(os.path.join(folder, name), "rb") as fh:
                    h.update(name.encode() + b"\0" + fh.read())
    return h.hexdigest()[:16]


def cache_dir() -> str:
    base = os.environ.get("LFA_SIM_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "lfa-sim"))
    return os.path.join(base, "numba", sources_digest())


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` unless the user chose one."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    path = cache_dir()
    os.environ["NUMBA_CACHE_DIR"] = path
    numba = sys.modules.get("numba")
    if numba is not None:  # numba already imported: its config was read; set it too
        numba.config.CACHE_DIR = path
