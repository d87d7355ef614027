"""The ``figures`` command: the paper's figures regenerated into a folder."""

from __future__ import annotations

import os

from .common import (
    add_json,
    emit,
)


def cmd_figures(args) -> int:
    from ..outputs.plots import paper_figures

    os.makedirs(args.out, exist_ok=True)
    written = paper_figures(args.out, which=args.only)
    emit(args, {"written": written}, "\n".join(f"wrote {w}" for w in written))
    return 0


def register(sub) -> None:
    """The parser of ``figures``."""
    f = sub.add_parser(
        "figures",
        help="regenerate the paper's figures into a folder",
        description="Regenerate Figs. 7, 8(a-d), 9 and 10 of the paper as PNG files "
        "(Figs. 9 and 10 integrate Eq. (26): about a second).",
    )
    f.add_argument(
        "--out", default="figures", help="output folder (default figures; the README's are in docs/)"
    )
    f.add_argument(
        "--only",
        nargs="+",
        action="extend",
        help="only these figures: fig7, fig8a-fig8d, fig9, fig10 (space-separated, repeatable)",
    )
    add_json(f)
    f.set_defaults(func=cmd_figures)
