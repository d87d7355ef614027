"""Where numba keeps the compiled kernels: a folder per version of their sources.

numba's on-disk cache checks only the file that defines a function, not the
files it calls into: edit ``material.py`` and a cached integrator in
``numerics/`` would keep the old stress law compiled in; edit
``instrument/piezo.py`` and the engine's tick loop would keep the old piezo.
So every compiled module shares one cache folder named by a digest of all
the compiled sources (:data:`ROOMS`: ``physics/``, ``numerics/``,
``instrument/`` and ``engine/``; a test holds that no compiled code lives
elsewhere); a changed source gets a fresh folder and a stale kernel can never
be loaded.  An explicit ``NUMBA_CACHE_DIR`` wins.
"""

from __future__ import annotations

import hashlib
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
#: the folders holding compiled code: their sources key the cache
ROOMS = ("physics", "numerics", "instrument", "engine")


def sources_digest() -> str:
    h = hashlib.sha256()
    for room in ROOMS:
        folder = os.path.join(_HERE, room)
        for name in sorted(os.listdir(folder)):
            if name.endswith(".py"):
                with open(os.path.join(folder, name), "rb") as fh:
                    h.update(f"{room}/{name}".encode() + b"\0" + fh.read())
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


def is_compiled(module_file: str, function: str) -> bool:
    """Whether numba's cache holds ``function`` of ``module_file`` compiled (for this version of
    the sources), so that the next call loads it rather than compiling it.

    numba keeps a module's kernels in a subfolder of the cache named after the module's folder
    and a SHA-1 of its absolute path; the index file is ``MODULE.FUNCTION-LINE.pyXY.nbi``."""
    import glob

    base = os.environ.get("NUMBA_CACHE_DIR") or cache_dir()
    parent = os.path.dirname(os.path.abspath(module_file))
    sub = os.path.basename(parent) + "_" + hashlib.sha1(parent.encode()).hexdigest()
    stem = os.path.splitext(os.path.basename(module_file))[0]
    return bool(glob.glob(os.path.join(glob.escape(os.path.join(base, sub)), f"{stem}.{function}-*.nbi")))
