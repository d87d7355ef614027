"""What every command family shares: the parser that fails in one line, output, number parsing."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..config import schema
from ..errors import ParameterError, UsageError
from ..outputs.writers import json_default

EXIT_USAGE = 2


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad input
        raise UsageError(f"{message} (see '{self.prog} --help')")


def emit(args, payload, text: str) -> None:
    """``payload`` as JSON with ``--json``, else the text for a person."""
    if getattr(args, "json", False):
        print(json.dumps(payload, indent=2, allow_nan=False, default=json_default))
    else:
        print(text)


def log_for(args):
    """Progress lines on stderr, or nothing with ``--json``."""
    if getattr(args, "json", False):
        return lambda msg: None
    return lambda msg: print(msg, file=sys.stderr, flush=True)


def number_list(text: str, name: str) -> list[float]:
    out = []
    for item in text.split(","):
        item = item.strip()
        if item:
            out.append(schema.model_value(name, item))
    if not out:
        raise ParameterError(name, text, "a comma-separated list of numbers")
    return out


def value_range(text: str | None, name: str, default: tuple[float, float]) -> tuple[float, float]:
    if text is None:
        return default
    lo, sep, hi = text.partition(":")
    if not sep:
        raise ParameterError(name, text, "LOW:HIGH, e.g. 1e-7:1e-3")
    lo_v, hi_v = schema.model_value(name, lo), schema.model_value(name, hi)
    if not lo_v < hi_v:
        raise ParameterError(name, text, "LOW < HIGH")
    return lo_v, hi_v


def positive(name: str, text, units: str, high: float | None = None, low: float | None = None) -> float:
    """A command-line number ``> 0`` (or ``>= low``, and at most ``high``), in ``units``."""
    if low is not None and high is not None:
        expected = f"a number from {low:g} to {high:g} {units}"
    elif high is not None:
        expected = f"a number > 0 and <= {high:g} {units}"
    else:
        expected = f"a finite number > 0 {units}".rstrip()
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise ParameterError(name, text, expected) from None
    bad_low = x < low if low is not None else not x > 0
    if bad_low or not np.isfinite(x) or (high is not None and x > high):
        raise ParameterError(name, text, expected)
    return x


def model_overrides(assignments) -> dict:
    """``--set NAME=VALUE`` of the physics commands: Table I's parameters only."""
    out = {}
    for text in assignments or []:
        name, value = schema.parse_assignment(text, schema.MODEL)
        out[name] = value
    return out


def model_params(args):
    return schema.model_parameters(model_overrides(args.set))


def operating_help(name: str) -> str:
    """``--normal-force``'s help, from the schema: what it is, its range, its default."""
    v = schema.OPERATING[name]
    q = v.quantity
    return f"{q.help}; {q.expected()} (default {v.default:g})"


def add_model_set(p: argparse.ArgumentParser, *, json_flag: bool = True) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="change a model parameter from Table I, SI units; repeatable (names: "
        + ", ".join(f"{k} ({v.quantity.units})" for k, v in schema.MODEL.items())
        + ")",
    )
    if json_flag:
        add_json(p)


def scene_help(default: str | None = "table1") -> str:
    """The built-in scenes (from the registry, so that a new one is listed), or a TOML file."""
    from ..config.scenes import BUILTIN

    names = [f"{n} (default)" if n == default else n for n in BUILTIN]
    return ", ".join(names) + ", or a .toml file"


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")


#: what each command compiles on its first run, and about how long that takes (s, the CI machine)
COMPILES = {
    "tick loop": (("engine/ticks.py", "ticks"),),
    # (numba's index per function: a tier compiled later, its Radau among the others in one
    # index, is reported after its run, not announced before it)
    "integrators": (
        ("numerics/radau.py", "radau_integrate"),
        ("numerics/dopri.py", "dopri_integrate"),
        ("numerics/hybrid.py", "reduced_hybrid"),
    ),
}
COMPILE_TIME = {"tick loop": "10-40 s", "integrators": "10-40 s"}  # 27 s and 26 s on a 2-core VM


def is_cached(module: str, function: str) -> bool:
    """Whether the kernel cache holds ``function`` of ``module`` (a path in the package, as in
    :data:`COMPILES`)."""
    import os

    from .. import cache

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return cache.is_compiled(os.path.join(root, module), function)


def compile_notice(what: str) -> str | None:
    """The notice to print before ``what`` (a key of :data:`COMPILES`) compiles, or None when the
    cache holds it already."""
    if all(is_cached(f, fn) for f, fn in COMPILES[what]):
        return None
    return (
        f"lfa-sim: compiling the {what} (the first run on this machine and version only, "
        f"about {COMPILE_TIME[what]}; later runs load it in under a second)"
    )


def announce_compile(what: str, args=None) -> bool:
    """Print the compile notice on stderr (not in --json output); True if compiling."""
    text = compile_notice(what)
    if text:
        print(text, file=sys.stderr, flush=True)
    return text is not None


def progress_bar(total: float, enabled: bool, unit: str = "s", desc: str = "simulating"):
    """A tqdm bar on stderr, or None (tqdm missing, or not wanted)."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, leave=False)


def scene_of(args, extra=()):
    """The scene of ``--scene``, with ``--set SECTION.KEY=VALUE`` and the operating point given."""
    from ..config import scenes

    sc = scenes.load(args.scene)
    sets = list(args.set or [])
    for name in ("normal_force", "drive_speed"):
        v = getattr(args, name, None)
        if v is not None:
            sets.append(f"operating.{name}={v}")
    return scenes.with_overrides(sc, sets + list(extra))


def add_scene(p):
    p.add_argument(
        "--scene", default=None, metavar="NAME",
        help=f"the instrument of a scene ({scene_help(None)}): its steady sliding and its "
        "stability as a sampled-data system (the tick loop's one-period map: springs, piezo, heads, "
        "filters, the digital PI); --set then takes the scene's SECTION.KEY=VALUE. Without it: Eq. (26)",
    )  # fmt: skip


__all__ = [
    "scene_of",
    "add_scene",
    "announce_compile",
    "compile_notice",
    "is_cached",
    "EXIT_USAGE",
    "Parser",
    "emit",
    "json_default",
    "log_for",
    "number_list",
    "value_range",
    "positive",
    "model_overrides",
    "model_params",
    "operating_help",
    "add_model_set",
    "add_json",
    "progress_bar",
]
