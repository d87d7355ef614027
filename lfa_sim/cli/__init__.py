"""The ``lfa-sim`` command, one module per family of subcommands.

Every number on the command line is in SI units (N, m, m/s, Pa, kg); every
number printed carries its unit, in the text and in the JSON keys.
Bad input ends with a one-line error and exit status 2, never a traceback.

A new command goes into the module of its family (:mod:`.steady`,
:mod:`.stability`, :mod:`.loop`, :mod:`.velocity_step`, :mod:`.figures`,
:mod:`.instrument`, :mod:`.device`, :mod:`.trajectory`, :mod:`.sweep`,
:mod:`.bench`), or a module of its own listed in ``FAMILIES``: a
``cmd_NAME(args) -> int`` and its parser in that module's ``register``.
"""

from __future__ import annotations

import sys

from .. import __version__
from ..errors import LfaSimError
from . import bench, device, figures, instrument, loop, stability, steady, sweep, trajectory, velocity_step
from .common import EXIT_USAGE, Parser

FAMILIES = (steady, stability, loop, velocity_step, figures, instrument, device, trajectory, sweep, bench)


def build_parser() -> Parser:
    ap = Parser(
        prog="lfa-sim",
        description="A virtual lateral force apparatus: a hard paraboloid tip ploughing a "
        "viscoplastic polymer film. All inputs and outputs are SI (N, m, m/s, Pa, kg, s).",
    )
    ap.add_argument("--version", action="version", version=f"lfa-sim {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for family in FAMILIES:
        family.register(sub)
    return ap


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return EXIT_USAGE
        return args.func(args)
    except LfaSimError as exc:
        print(f"lfa-sim: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("lfa-sim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _pipe_closed()
    except OSError as exc:
        print(f"lfa-sim: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1


def _pipe_closed() -> int:
    """The reader of the output went away (``lfa-sim ... | head``): end quietly.  What is still
    buffered for the closed pipe goes to /dev/null, so that the interpreter's own flush at exit
    does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 0


__all__ = ["main", "build_parser"]
