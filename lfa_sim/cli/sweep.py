"""The sweep command: ``sweep``, a grid of independent runs on dask.distributed."""

from __future__ import annotations

import sys

from ..errors import ParameterError
from .common import add_json, emit, positive, progress_bar


def cmd_sweep(args) -> int:
    try:
        import distributed  # noqa: F401
        import xarray  # noqa: F401
    except ImportError:
        raise ParameterError(
            "sweep", "dask, distributed, xarray", "installed: pip install 'lfa-sim[sweep]'"
        ) from None
    from ..outputs import sweep as S

    axes = [S.parse_grid(g) for g in args.grid or []]
    duration = positive("--duration", args.duration, "s", high=3600.0, low=1e-3)
    measures = tuple(m.strip() for m in args.measure.split(",") if m.strip())
    workers = None
    if args.workers is not None:
        if not 1 <= args.workers <= 256:
            raise ParameterError("--workers", args.workers, "a whole number from 1 to 256")
        workers = args.workers
    if args.out:
        import os

        if os.path.splitext(args.out)[1].lower() not in (".nc", ".h5", ".hdf5"):
            raise ParameterError("--out", args.out, "a file name ending in .nc or .h5")
    opts = S.SweepOptions(duration=duration, measures=measures, model=args.model, scheduler=args.scheduler,
                          workers=workers, seed=args.seed)  # fmt: skip
    spec = S.scene_spec(args.scene)
    n = 1
    for a in axes:
        n *= len(a.values)
    bar = progress_bar(n, not args.json and sys.stderr.isatty(), unit="points", desc="sweep")
    done = [0]

    def progress(k, total):
        if bar:
            bar.update(k - done[0])
        done[0] = k

    try:
        ds = S.sweep(spec, axes, opts, progress=progress)
    finally:
        if bar:
            bar.close()
    if args.out:
        S.write(ds, args.out)
    payload, lines = _report(ds, n, args, measures, duration)
    emit(args, payload, "\n".join(lines))
    return 0


def _report(ds, n, args, measures, duration):
    import numpy as np

    failed = ds.attrs["failed_points"]
    payload = {"points": n, "failed_points": failed, "dims": list(ds.sizes), "out": args.out,
               "measures": list(measures)}  # fmt: skip
    dims = " x ".join(f"{k} ({v})" for k, v in ds.sizes.items())
    lines = [f"{n} points over {dims}, model {args.model}, {duration:g} s each; {failed} failed"]
    if "regime" in ds:
        vals, counts = np.unique(ds["regime"].values, return_counts=True)
        lines.append("  regimes: " + ", ".join(f"{v or 'failed'} {c}" for v, c in zip(vals, counts)))
    for e in sorted({str(x) for x in ds["error"].values.ravel() if x})[:3]:
        lines.append(f"  failed: {e}")
    if args.out:
        lines.append(f"wrote {args.out}")
    return payload, lines


def register(sub) -> None:
    from ..outputs.sweep import DEFAULT_MEASURES, MEASURES

    s = sub.add_parser(
        "sweep",
        help="a grid of independent runs on dask.distributed, the results as an xarray Dataset",
        description="Run a scene at every point of a grid of scene values, each point a task on "
        "dask.distributed (a LocalCluster, or --scheduler), and write the measures as an xarray "
        "Dataset (netCDF-4/HDF5) with units and the scene in its attributes. A failing point is "
        "reported in the result (variable 'error'); each point has its own seed (--seed + its index), "
        "so a sweep is reproducible whatever the workers. Needs the 'sweep' extra.",
    )
    s.add_argument("scene", nargs="?", default="fig6", help="fig6 (default), table1, or a .toml file")
    s.add_argument(
        "--grid", action="append", metavar="PATH=A..B:N[:log]",
        help="an axis: SECTION.KEY=A..B:N (linear), A..B:N:log, or V1,V2,... (repeatable), e.g. "
        "operating.drive_speed=1e-6..4e-5:8:log",
    )  # fmt: skip
    s.add_argument(
        "--duration", default="20", metavar="S", help="instrument time per point in s (default 20)"
    )
    s.add_argument(
        "--measure", default=",".join(DEFAULT_MEASURES), metavar="M,M,...",
        help="what each point reports: " + ", ".join(MEASURES),
    )  # fmt: skip
    s.add_argument(
        "--model", default="instrument", choices=("instrument", "eq26"),
        help="instrument: the tick loop, as lfa-sim run (default); eq26: the bare contact",
    )  # fmt: skip
    s.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="a running dask scheduler")
    s.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: cores)")
    s.add_argument("--seed", type=int, default=1, help="the first point's seed (default 1)")
    s.add_argument("--out", default=None, metavar="FILE.nc|FILE.h5", help="write the Dataset")
    add_json(s)
    s.set_defaults(func=cmd_sweep)
