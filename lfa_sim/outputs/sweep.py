"""Parameter sweeps on dask.distributed: every point an independent run, the results an xarray
Dataset.

A sweep is a grid over scene values (``--grid operating.drive_speed=1e-6..4e-5:8:log``), each
point an instrument run (the tick loop, as ``lfa-sim run``) or an Eq. (26) trajectory
(``simulate``), submitted as a task to a dask.distributed cluster: a LocalCluster of worker
processes by default, or the user's scheduler.  The tasks carry plain data only (the scene as
TOML-ready values, the assignments as text) and return plain dicts; each point has its own seed
(``calibration.seed`` = the base seed + the point's index), so a sweep gives the same numbers on
any number of workers.  A point that fails is reported in the result (``error``), never stops the
sweep.

dask, distributed and xarray are the ``sweep`` extra; this module imports them only when a sweep
runs.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from ..config import schema
from ..errors import ParameterError

#: what a point can report: name -> (units, description)
MEASURES = {
    "regime": ("", "steady, stick-slip or undetermined, from the measured channels (lfa_driver.analysis)"),
    "period_s": ("s", "the stick-slip period"),
    "lateral_force_mean_N": ("N", "mean measured lateral force over the part judged"),
    "lateral_force_std_N": ("N", "its standard deviation"),
    "normal_force_mean_N": ("N", "mean measured normal force over the part judged"),
    "normal_force_excursion": ("1", "largest |F_n - setpoint| / setpoint over the part judged"),
    "depth_mean_m": ("m", "mean measured depth over the part judged"),
    "compute_s": ("s", "the point's compute time on its worker"),
}
DEFAULT_MEASURES = ("regime", "period_s", "lateral_force_mean_N", "lateral_force_std_N")
MODELS = ("instrument", "eq26")
MAX_POINTS = 100_000


@dataclass(frozen=True)
class Axis:
    path: str  # SECTION.KEY of the scene
    values: tuple

    @property
    def name(self) -> str:
        return self.path.rsplit(".", 1)[-1]


def parse_grid(text: str) -> Axis:
    """``PATH=A..B:N`` (N values, linear), ``PATH=A..B:N:log`` (geometric) or ``PATH=V1,V2,...``."""
    path, sep, spec = text.partition("=")
    path = path.strip()
    if not sep or path not in schema.VALUES:
        raise ParameterError(
            "--grid", text,
            "PATH=A..B:N[:log] or PATH=V1,V2,... with PATH a scene value, "
            "e.g. operating.drive_speed=1e-6..4e-5:8:log",
        )  # fmt: skip
    v = schema.VALUES[path]
    if ".." in spec:
        lo_hi, _, rest = spec.partition(":")
        lo, _, hi = lo_hi.partition("..")
        parts = rest.split(":") if rest else []
        try:
            a, b, n = float(lo), float(hi), int(parts[0]) if parts else 0
        except ValueError:
            raise ParameterError("--grid", text, "A..B:N with numbers A, B and a whole number N") from None
        log = len(parts) > 1 and parts[1] == "log"
        if n < 1 or n > 10_000 or (len(parts) > 1 and not log):
            raise ParameterError("--grid", text, "A..B:N with 1 <= N <= 10000, optionally :log")
        if log and not (a > 0 and b > 0):
            raise ParameterError("--grid", text, "a :log range between numbers > 0")
        values = np.geomspace(a, b, n) if log else np.linspace(a, b, n)
        values = [float(x) for x in values]
    else:
        values = [x.strip() for x in spec.split(",") if x.strip()]
        if not values:
            raise ParameterError("--grid", text, "at least one value")
    checked = tuple(v.check(x, text=isinstance(x, str), name=path) for x in values)
    return Axis(path, checked)


def points(axes: list[Axis]) -> list[tuple]:
    """Every combination, the last axis fastest."""
    return list(itertools.product(*(range(len(a.values)) for a in axes)))


def scene_spec(scene: str) -> str:
    """What a task carries of a scene: a built-in's name, or a file's TOML text."""
    from ..config import scenes

    if scene in scenes.BUILTIN:
        return scene
    scenes.load(scene)  # its errors here, once, not on every worker
    with open(scene) as fh:
        return fh.read()


def run_point(scene: str, assignments: list, duration: float, model: str, measures: tuple) -> dict:
    """One point (runs on a worker): ``scene`` a built-in name or TOML text, ``assignments``
    ``SECTION.KEY=VALUE`` texts.  Returns the measures, or ``{"error": text}``."""
    tick = time.process_time()
    try:
        from ..config import scenes
        from . import measure

        sc = scenes.load(scene) if scene in scenes.BUILTIN else scenes.from_text(scene, "sweep")
        sc = scenes.with_overrides(sc, assignments)
        out = _instrument(sc, duration, measure) if model == "instrument" else _eq26(sc, duration)
    except Exception as exc:  # noqa: BLE001 - a failed point is a result, not the end of the sweep
        return {"error": f"{type(exc).__name__}: {exc}"[:500]}
    out["compute_s"] = time.process_time() - tick
    return {k: out.get(k) for k in measures}


def _instrument(sc, duration, measure) -> dict:
    eng = sc.engine()
    keep = ("lateral_force", "stage_position", "normal_force", "depth", "flags")
    parts = {k: [] for k in keep}
    for block in eng.run(duration):
        for k in keep:
            parts[k].append(block.data[k])
    data = {k: np.concatenate(v) for k, v in parts.items()}
    reg = measure.record_regime(data, eng.sample_rate)
    n = data["lateral_force"].size
    judged = measure.judged_part(reg, n, eng.sample_rate)
    fl, fn = data["lateral_force"][judged], data["normal_force"][judged]
    return {
        "regime": reg["regime"],
        "period_s": reg["period_s"],
        "lateral_force_mean_N": float(np.mean(fl)),
        "lateral_force_std_N": float(np.std(fl)),
        "normal_force_mean_N": float(np.mean(fn)),
        "normal_force_excursion": measure.normal_force_excursion(fn, sc.normal_force, whole=True),
        "depth_mean_m": float(np.mean(data["depth"][judged])),
    }


def _eq26(sc, duration) -> dict:
    from ..trajectory import analyse, simulate

    tr = simulate(sc.contact, sc.normal_force, sc.drive_speed, duration)
    res = analyse(tr)
    half = tr.lateral_force[tr.lateral_force.size // 2 :]
    return {
        "regime": res["regime"],
        "period_s": res["period_s"],
        "lateral_force_mean_N": float(np.mean(half)),
        "lateral_force_std_N": float(np.std(half)),
        "normal_force_mean_N": float(sc.normal_force),
        "normal_force_excursion": 0.0,
        "depth_mean_m": float(np.mean(tr.penetration_depth[tr.penetration_depth.size // 2 :])),
    }


def _assignments(axes, index, seed) -> list:
    out = [f"{a.path}={a.values[i]!r}" if not isinstance(a.values[i], str) else f"{a.path}={a.values[i]}"
           for a, i in zip(axes, index)]  # fmt: skip
    if not any(a.path == "calibration.seed" for a in axes):
        out.append(f"calibration.seed={seed}")
    return out


@dataclass
class SweepOptions:
    duration: float = 20.0  # s of instrument (or model) time per point
    measures: tuple = DEFAULT_MEASURES
    model: str = "instrument"
    scheduler: str | None = None  # a dask scheduler's address; None: a LocalCluster
    workers: int | None = None  # LocalCluster workers (default: the cores)
    seed: int = 1  # the points' seeds are seed + index


def sweep(scene: str, axes: list[Axis], options: SweepOptions | None = None, progress=None, client=None):
    """The sweep as an xarray Dataset (dims: the axes' names; one variable per measure, and
    ``error``), with units and the scene in attributes.  ``client``: a dask Client to use (kept
    open); otherwise one is made for the sweep from ``options`` and closed after it."""
    import xarray as xr
    from distributed import Client, as_completed

    o = options or SweepOptions()
    _check(axes, o)
    index = points(axes)
    args = [(scene, _assignments(axes, ix, o.seed + k), o.duration, o.model, tuple(o.measures))
            for k, ix in enumerate(index)]  # fmt: skip
    results: dict = {}
    cluster = None
    own = client is None
    if own and o.scheduler:
        client = Client(o.scheduler, timeout="30s")
    elif own:
        cluster = local_cluster(o.workers)
        client = Client(cluster)
    try:
        futures = {client.submit(run_point, *a, pure=False): k for k, a in enumerate(args)}
        for fut in as_completed(futures):
            k = futures[fut]
            try:
                results[k] = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: the point fails, the sweep goes on
                results[k] = {"error": f"{type(exc).__name__}: {exc}"[:500]}
            if progress:
                progress(len(results), len(args))
    finally:
        if own:
            client.close()
        if cluster is not None:
            cluster.close()
    return _dataset(xr, scene, axes, index, results, o)


def local_cluster(workers: int | None = None):
    """A LocalCluster of single-threaded worker processes (the compiled kernels hold the GIL)."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        silence_logs=40)  # fmt: skip


def serial(scene: str, axes: list[Axis], options: SweepOptions | None = None):
    """The same sweep in this process, one point after another (the reference for a cluster's)."""
    import xarray as xr

    o = options or SweepOptions()
    _check(axes, o)
    index = points(axes)
    results = {k: run_point(scene, _assignments(axes, ix, o.seed + k), o.duration, o.model, tuple(o.measures))
               for k, ix in enumerate(index)}  # fmt: skip
    return _dataset(xr, scene, axes, index, results, o)


def _check(axes, o):
    if not axes:
        raise ParameterError("--grid", None, "at least one --grid")
    if o.model not in MODELS:
        raise ParameterError("--model", o.model, "one of " + ", ".join(MODELS))
    unknown = [m for m in o.measures if m not in MEASURES]
    if unknown:
        raise ParameterError("--measure", ",".join(unknown), "some of " + ", ".join(MEASURES))
    n = math.prod(len(a.values) for a in axes)
    if n > MAX_POINTS:
        raise ParameterError("--grid", n, f"at most {MAX_POINTS} points")
    seed = schema.VALUES["calibration.seed"].quantity
    if not (isinstance(o.seed, int) and seed.low <= o.seed and o.seed + n - 1 <= seed.high):
        raise ParameterError(
            "--seed", o.seed, f"a whole number from {seed.low:g} (the points' seeds are it + index)"
        )
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise ParameterError("--grid", ",".join(names), "each value once")


def _dataset(xr, scene, axes, index, results, o):
    from .. import __version__

    shape = tuple(len(a.values) for a in axes)
    dims = tuple(a.name for a in axes)
    data = {}
    for m in o.measures:
        units, help_ = MEASURES[m]
        if m == "regime":
            arr = np.full(shape, "", dtype=object)
        else:
            arr = np.full(shape, np.nan)
        for k, ix in enumerate(index):
            v = results[k].get(m)
            if v is not None:
                arr[ix] = v
        if m == "regime":
            arr = arr.astype(str)
        data[m] = (dims, arr, {"units": units, "long_name": help_})
    err = np.full(shape, "", dtype=object)
    for k, ix in enumerate(index):
        err[ix] = results[k].get("error", "")
    data["error"] = (dims, err.astype(str), {"long_name": "why the point failed (empty: it did not)"})
    coords = {a.name: (a.name, np.asarray(a.values), {"units": schema.VALUES[a.path].quantity.units,
                                                      "path": a.path}) for a in axes}  # fmt: skip
    attrs = {
        "scene": scene,
        "model": o.model,
        "duration_s": o.duration,
        "seed": o.seed,
        "software": f"lfa-sim {__version__}",
        "failed_points": int(sum(1 for r in results.values() if r.get("error"))),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write(ds, path: str) -> None:
    """``.nc`` or ``.h5`` (netCDF-4, an HDF5 file; through h5netcdf)."""
    import os

    ext = os.path.splitext(path)[1].lower()
    if ext not in (".nc", ".h5", ".hdf5"):
        raise ParameterError("--out", path, "a file name ending in .nc or .h5 (netCDF-4 / HDF5)")
    ds.to_netcdf(path, engine="h5netcdf")


__all__ = [
    "Axis",
    "parse_grid",
    "points",
    "run_point",
    "sweep",
    "serial",
    "SweepOptions",
    "write",
    "MEASURES",
]
