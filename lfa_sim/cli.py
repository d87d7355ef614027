"""The ``lfa-sim`` command.

Every number on the command line is in SI units (N, m, m/s, Pa, kg); every
number printed carries its unit, in the text and in the JSON keys.
Bad input ends with a one-line error and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from . import __version__, scene
from .errors import LfaSimError, ParameterError, UsageError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad input
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _number_list(text: str, name: str) -> list[float]:
    out = []
    for item in text.split(","):
        item = item.strip()
        if item:
            out.append(scene.validate(name, item))
    if not out:
        raise ParameterError(name, text, "a comma-separated list of numbers")
    return out


def _range(text: str, name: str, default: tuple[float, float]) -> tuple[float, float]:
    if text is None:
        return default
    lo, sep, hi = text.partition(":")
    if not sep:
        raise ParameterError(name, text, "LOW:HIGH, e.g. 1e-7:1e-3")
    lo_v, hi_v = scene.validate(name, lo), scene.validate(name, hi)
    if not lo_v < hi_v:
        raise ParameterError(name, text, "LOW < HIGH")
    return lo_v, hi_v


def _grid(text: str) -> tuple[int, int]:
    a, sep, b = text.lower().partition("x")
    try:
        nv, nf = int(a), int(b) if sep else int(a)
    except ValueError:
        raise ParameterError("--points", text, "NVxNF, e.g. 400x300, each from 2 to 4000") from None
    if not (2 <= nv <= 4000 and 2 <= nf <= 4000):
        raise ParameterError("--points", text, "NVxNF, each from 2 to 4000")
    return nv, nf


def _overrides(assignments) -> dict:
    out = {}
    for text in assignments or []:
        name, value = scene.parse_assignment(text)
        if name not in scene.MODEL_FIELDS:
            raise ParameterError(name, value, "a model parameter for --set: " + ", ".join(scene.MODEL_FIELDS))
        out[name] = value
    return out


def _params(args):
    return scene.make_parameters(_overrides(args.set))


def _emit(args, payload: dict, text: str) -> None:
    if args.json:
        print(json.dumps(payload, indent=2, allow_nan=False, default=_json_default))
    else:
        print(text)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def _add_common(p: argparse.ArgumentParser, *, json_flag: bool = True) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="change a model parameter from Table I, SI units; repeatable "
        "(names: " + ", ".join(scene.MODEL_FIELDS) + ")",
    )
    if json_flag:
        p.add_argument("--json", action="store_true", help="print machine-readable JSON")


# ----------------------------------------------------------------------------
# steady
# ----------------------------------------------------------------------------
def cmd_steady(args) -> int:
    from .physics import stability, steady

    p = _params(args)
    fn = scene.validate("normal_force", args.normal_force)
    vs = scene.validate("drive_speed", args.drive_speed)
    st = steady.steady_state(p, fn, vs)
    lam = stability.eigenvalues(p, fn, vs)
    stable = bool(stability.is_stable(p, fn, vs))
    depth = float(st.penetration_depth)
    warnings = scene.domain_warnings(p, depth)
    payload = {
        "normal_force_N": fn,
        "drive_speed_m_s": vs,
        "penetration_depth_m": depth,
        "minimum_depth_z0_m": float(p.z0),
        "friction_force_N": float(st.friction_force),
        "spring_extension_m": float(st.spring_extension),
        "dF_dv_N_s_per_m": float(st.dF_dv),
        "regime": "velocity-weakening" if st.dF_dv < 0 else "velocity-strengthening",
        "eigenvalues": [[float(z.real), float(z.imag)] for z in lam],
        "eigenvalue_units": "1/s",
        "stable": stable,
        "in_domain": not warnings,
        "warnings": warnings,
        "parameters": p.as_dict(),
    }
    lines = [
        f"steady sliding at F_n = {fn:.4g} N, v_s = {vs:.4g} m/s",
        f"  penetration depth   {depth:.4g} m   (z0 = {float(p.z0):.3g} m)",
        f"  friction force      {float(st.friction_force):.4g} N",
        f"  dF_f/dv_s           {float(st.dF_dv):.4g} N s/m   ({payload['regime']})",
        "  eigenvalues (1/s)   " + ", ".join(f"{z.real:.4g}{z.imag:+.4g}i" for z in lam),
        f"  steady sliding is   {'STABLE' if stable else 'UNSTABLE (stick-slip expected)'}",
    ]
    lines += [f"  warning: {w}" for w in warnings]
    _emit(args, payload, "\n".join(lines))
    return 0


# ----------------------------------------------------------------------------
# stability-boundary
# ----------------------------------------------------------------------------
def cmd_boundary(args) -> int:
    from .physics import stability, steady

    p = _params(args)
    speeds = _number_list(args.drive_speed, "drive_speed")
    frange = _range(args.normal_force_range, "normal_force", stability.NORMAL_FORCE_RANGE)
    force, at_lower = stability.stability_boundary(p, speeds, frange, rtol=args.rtol)
    rows = []
    for v, f, low in zip(speeds, force, at_lower):
        row = {
            "drive_speed_m_s": v,
            "normal_force_N": None if np.isnan(f) else float(f),
            "at_lower_limit": bool(low),
            "warnings": [],
        }
        if not np.isnan(f):
            z = float(steady.steady_depth(p, f, v))
            row["penetration_depth_m"] = z
            row["warnings"] = scene.domain_warnings(p, z)
        rows.append(row)
    lines = [
        f"lowest unstable F_n in {frange[0]:.3g}-{frange[1]:.3g} N (relative precision {args.rtol:g})",
        f"  {'v_s (m/s)':>12}  {'F_n (N)':>12}",
    ]
    for r in rows:
        f = r["normal_force_N"]
        txt = "stable over the whole range" if f is None else f"{f:.7g}"
        if r["at_lower_limit"]:
            txt += "  (unstable already at the lower limit)"
        if r["warnings"]:
            txt += "  (outside the model's domain: depth)"
        lines.append(f"  {r['drive_speed_m_s']:>12.4g}  {txt}")
    _emit(args, rows, "\n".join(lines))
    return 0


# ----------------------------------------------------------------------------
# stability-map
# ----------------------------------------------------------------------------
def _parse_family(text: str | None):
    if not text:
        return None, [None]
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or name not in scene.MODEL_FIELDS:
        raise ParameterError(
            "--family", text, "NAME=V1,V2,... with NAME one of " + ", ".join(scene.MODEL_FIELDS)
        )
    return name, _number_list(values, name)


def cmd_map(args) -> int:
    from .physics import stability

    base = _params(args)
    vrange = _range(args.drive_speed_range, "drive_speed", (1e-8, 1e-3))
    frange = _range(args.normal_force_range, "normal_force", stability.NORMAL_FORCE_RANGE)
    nv, nf = _grid(args.points)
    fam_name, fam_values = _parse_family(args.family)
    out = args.out
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".png", ".csv", ".svg", ".pdf"):
        raise ParameterError("--out", out, "a file name ending in .png, .svg, .pdf or .csv")
    v = np.geomspace(*vrange, nv)
    f = np.geomspace(*frange, nf)
    maps = []
    t0 = time.perf_counter()
    for val in fam_values:
        p = base if val is None else base.with_(**{fam_name: val})
        maps.append((val, stability.stability_map(p, v, f)))
    elapsed = time.perf_counter() - t0
    if ext == ".csv":
        _write_map_csv(out, fam_name, maps)
    else:
        from .plots import plot_stability_map

        plot_stability_map(out, base, maps, fam_name)
    n = nv * nf * len(maps)
    payload = {
        "out": out,
        "points": n,
        "seconds": elapsed,
        "family": fam_name,
        "family_values": [x for x in fam_values if x is not None],
        "unstable_fraction": [float((~m.stable).mean()) for _, m in maps],
    }
    text = f"wrote {out}: {n:,} points evaluated in {elapsed:.3f} s"
    for val, m in maps:
        label = "Table I" if val is None else f"{fam_name} = {val:g}"
        text += f"\n  {label}: unstable on {100 * (~m.stable).mean():.1f}% of the map"
    _emit(args, payload, text)
    return 0


def _write_map_csv(path, fam_name, maps) -> None:
    cols = [
        "drive_speed_m_s",
        "normal_force_N",
        "stable",
        "velocity_strengthening",
        "hurwitz_margin",
        "penetration_depth_m",
        "in_domain",
    ]
    if fam_name:
        cols = [fam_name] + cols
    blocks = []
    for val, m in maps:
        F, V = np.meshgrid(m.normal_force, m.drive_speed, indexing="ij")
        data = [
            V.ravel(),
            F.ravel(),
            m.stable.ravel().astype(int),
            m.velocity_strengthening.ravel().astype(int),
            m.margin.ravel(),
            m.penetration_depth.ravel(),
            m.in_domain.ravel().astype(int),
        ]
        if fam_name:
            data = [np.full(V.size, val)] + data
        blocks.append(np.column_stack(data))
    np.savetxt(path, np.vstack(blocks), delimiter=",", header=",".join(cols), comments="", fmt="%.9g")


# ----------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------
def cmd_figures(args) -> int:
    from .plots import paper_figures

    os.makedirs(args.out, exist_ok=True)
    written = paper_figures(args.out, which=args.only)
    _emit(args, {"written": written}, "\n".join(f"wrote {w}" for w in written))
    return 0


# ----------------------------------------------------------------------------
# simulate / explain
# ----------------------------------------------------------------------------
def _operating_point(args):
    fn = scene.validate("normal_force", args.normal_force)
    vs = scene.validate("drive_speed", args.drive_speed)
    return fn, vs


def _positive(name, text, units):
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise ParameterError(name, text, f"a finite number > 0 {units}") from None
    if not (x > 0 and np.isfinite(x)):
        raise ParameterError(name, text, f"a finite number > 0 {units}")
    return x


def _plan_lines(pl) -> list[str]:
    lines = [f"model: {pl.model} tier, {pl.law} law (error target {pl.error_target:g})"]
    lines += [f"  because {r}" for r in pl.reasons]
    for effect, err in pl.dropped.items():
        est = "not estimated before the run" if err is None else f"estimated relative error {err:.2g}"
        lines.append(f"  dropped {effect:<40s} {est}")
    return lines


def cmd_explain(args) -> int:
    from .trajectory import plan

    if args.scene:
        from . import engine, scenes

        sc = scenes.load(args.scene)
        ip = engine.plan(sc.contact, sc.normal_force, sc.drive_speed, sc.nominal)
        lines = [f"scene {sc.name}: contact model {ip['model']}"]
        lines += [f"  because {r}" for r in ip["reasons"]]
        for effect, err in ip["dropped"].items():
            est = "not estimated before the run" if err is None else f"estimated relative error {err:.2g}"
            lines.append(f"  dropped {effect:<40s} {est}")
        _emit(args, {"scene": sc.name, **ip}, "\n".join(lines))
        return 0

    p = _params(args)
    fn, vs = _operating_point(args)
    duration = _positive("--duration", args.duration, "s")
    target = _positive("--error-target", args.error_target, "")
    pl = plan(p, fn, vs, duration, target, args.model)
    if args.model == "auto" and pl.model != "quasistatic" and not pl.stable:
        # stick-slip: the inertia error is measured on the run itself
        from .trajectory import simulate

        pl = simulate(p, fn, vs, duration, model="auto", error_target=target).plan
    payload = {
        "model": pl.model,
        "law": pl.law,
        "error_target": target,
        "dropped": pl.dropped,
        "reasons": pl.reasons,
    }
    _emit(args, payload, "\n".join(_plan_lines(pl)))
    return 0


def cmd_simulate(args) -> int:
    from .trajectory import analyse, simulate

    p = _params(args)
    fn, vs = _operating_point(args)
    duration = _positive("--duration", args.duration, "s")
    target = _positive("--error-target", args.error_target, "")
    rate = _positive("--sample-rate", args.sample_rate, "Hz")
    rtol = None if args.rtol is None else _positive("--rtol", args.rtol, "")
    if args.out:
        ext = os.path.splitext(args.out)[1].lower()
        if ext not in (".h5", ".hdf5", ".csv", ".png"):
            raise ParameterError("--out", args.out, "a file name ending in .h5, .csv or .png")
    tr = simulate(
        p,
        fn,
        vs,
        duration,
        model=args.model,
        sample_rate=rate,
        rtol=rtol,
        error_target=target,
        start=args.start,
    )
    res = analyse(tr)
    payload = {
        "model": tr.plan.model,
        "law": tr.plan.law,
        **res,
        "energy_residual": tr.energy_residual,
        "solver": tr.stats,
        "solve_seconds": tr.seconds,
        "samples": int(tr.time.size),
        "sample_rate_Hz": rate,
        "warnings": tr.warnings,
    }
    if args.out:
        _write_trace(args.out, tr, p, fn, vs, payload)
        payload["out"] = args.out
    per = "-" if res["period_s"] is None else f"{res['period_s']:.6g} s"
    lines = (
        _plan_lines(tr.plan)
        + [
            f"regime: {res['regime']}   period: {per}",
            f"  lateral force {res['lateral_force_min_N']:.6g} .. {res['lateral_force_max_N']:.6g} N "
            "(second half)",
            f"  depth         {res['depth_min_m']:.6g} .. {res['depth_max_m']:.6g} m",
            f"  energy balance residual {tr.energy_residual:.2e} (relative to the drive's work)",
            f"  {tr.stats['steps']} steps, rtol {tr.stats['rtol']:g}, {tr.seconds:.3f} s",
        ]
        + [f"  warning: {w}" for w in tr.warnings]
    )
    if args.out:
        lines.append(f"wrote {args.out}")
    _emit(args, payload, "\n".join(lines))
    return 0


def _progress(total: float, enabled: bool):
    """A tqdm bar in simulated seconds on stderr, or a no-op."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="s", desc="simulating", file=sys.stderr, leave=False)


def cmd_run(args) -> int:
    from . import measure, scenes
    from .engine import CHANNEL_UNITS, FLAG_NAMES

    sc = scenes.load(args.scene)
    if args.set:
        sc = _scene_overrides(sc, args.set)
    duration = _positive("--duration", args.duration, "s")
    if args.out:
        ext = os.path.splitext(args.out)[1].lower()
        if ext not in (".h5", ".hdf5", ".csv", ".png"):
            raise ParameterError("--out", args.out, "a file name ending in .h5, .csv or .png")
    eng = sc.engine()
    compile_s = eng.warm_up()
    rate = eng.sample_rate
    n_total = int(round(duration * rate))
    keep_from = n_total // 2
    bar = _progress(duration, not args.json and sys.stderr.isatty() and duration >= 5)
    writer = _RunWriter(args.out, sc, CHANNEL_UNITS) if args.out else None
    kept = []
    flags = 0
    done = 0
    t0 = time.perf_counter()
    t_writing = 0.0
    try:
        for block in eng.run(duration):
            if writer:
                tw = time.perf_counter()
                writer.add(block)
                t_writing += time.perf_counter() - tw
            if done + block.n > keep_from:
                start = max(0, keep_from - done)
                kept.append({k: v[start:] for k, v in block.data.items()})
            flags |= int(np.bitwise_or.reduce(block.data["flags"].astype(np.int64)))
            done += block.n
            if bar:
                bar.update(block.n / rate)
    finally:
        if bar:
            bar.close()
        if writer:
            tw = time.perf_counter()
            writer.close()
            t_writing += time.perf_counter() - tw
    wall = time.perf_counter() - t0
    simulating = max(wall - t_writing, 1e-9)  # the speed of the instrument, not of the disk
    half = {k: np.concatenate([b[k] for b in kept]) for k in kept[0]}
    reg = measure.regime(half["lateral_force"], rate, whole=True)
    payload = {
        "scene": sc.name,
        "duration_s": duration,
        "samples": n_total,
        "sample_rate_Hz": rate,
        "regime": reg["regime"],
        "period_s": reg["period_s"],
        "normal_force_setpoint_N": sc.normal_force,
        "normal_force_excursion_rel": measure.normal_force_excursion(
            half["normal_force"], sc.normal_force, whole=True
        ),
        "lateral_force_min_N": float(half["lateral_force"].min()),
        "lateral_force_max_N": float(half["lateral_force"].max()),
        "depth_min_m": float(half["depth"].min()),
        "depth_max_m": float(half["depth"].max()),
        "phase": eng.phase,
        "flags_seen": [name for bit, name in FLAG_NAMES.items() if flags & bit],
        "realtime_factor": duration / simulating,
        "wall_seconds": wall,
        "writing_seconds": t_writing,
        "compile_seconds": compile_s,
        "warnings": eng.warnings,
    }
    if args.out:
        payload["out"] = args.out
    per = "-" if reg["period_s"] is None else f"{reg['period_s']:.4g} s"
    lines = [
        f"scene {sc.name}: {duration:g} s at {rate:g} Hz, {eng.phase} at the end",
        f"regime (second half, measured): {reg['regime']}   period: {per}",
        f"  lateral force {payload['lateral_force_min_N']:.5g} .. {payload['lateral_force_max_N']:.5g} N",
        f"  normal force  setpoint {sc.normal_force:g} N, largest excursion "
        f"{100 * payload['normal_force_excursion_rel']:.2f} %",
        f"  depth         {payload['depth_min_m']:.4g} .. {payload['depth_max_m']:.4g} m",
        f"  {simulating:.2f} s simulating: {payload['realtime_factor']:.0f}x faster than real time"
        + (f" ({t_writing:.2f} s writing {args.out})" if args.out else ""),
    ]
    lines += [f"  flag seen: {f}" for f in payload["flags_seen"]]
    lines += [f"  warning: {w}" for w in eng.warnings]
    if args.out:
        lines.append(f"wrote {args.out}")
    _emit(args, payload, "\n".join(lines))
    return 0


def _scene_overrides(sc, assignments):
    """``--set section.key=value`` on a scene (``contact.R=2e-6``, ``loop.gain=1e-4``)."""
    from . import scenes

    data = sc.as_dict()
    for text in assignments:
        name, sep, value = text.partition("=")
        parts = name.strip().split(".")
        if not sep or len(parts) < 2:
            raise ParameterError(text, text, "SECTION.KEY=VALUE, e.g. loop.gain=1e-4 or contact.R=2e-6")
        node = data
        for part in parts[:-1]:
            if part not in node or not isinstance(node[part], dict):
                raise ParameterError(name, value, "a section of the scene: " + ", ".join(data))
            node = node[part]
        try:
            node[parts[-1]] = json.loads(
                value.strip().lower() if value.strip() in ("True", "False") else value
            )
        except json.JSONDecodeError:
            raise ParameterError(name, value, "a number, true or false") from None
    data.pop("name")
    data["contact"].pop("k_l", None)
    return scenes.from_dict(data, sc.name)


class _RunWriter:
    """Streams blocks to .h5 (the recording layout, :class:`lfa_sim.recording.Recorder`) or .csv."""

    def __init__(self, path, sc, units):
        self.path = path
        self.ext = os.path.splitext(path)[1].lower()
        self.units = units
        self.sc = sc
        self.blocks = []
        if self.ext in (".h5", ".hdf5"):
            from lfa_protocol import VERSION

            from .recording import Recorder

            rate = sc.nominal.daq.sample_rate
            software = f"lfa-sim {__version__}"
            self.rec = Recorder(
                path, rate, units, sc.as_dict(), software, VERSION, title=f"lfa-sim run {sc.name}"
            )
        elif self.ext == ".csv":
            self.fh = open(path, "w")
            self.header = False

    def add(self, block):
        d = block.data
        if self.ext in (".h5", ".hdf5"):
            self.rec.add(block.t0, d)
        elif self.ext == ".csv":
            keys = ["time", *self.units]
            if not self.header:
                units = {"time": "s", **self.units}
                self.fh.write(",".join(f"{k}_{units[k].replace('/', '_')}" for k in keys) + "\n")
                self.header = True
            np.savetxt(self.fh, np.column_stack([d[k] for k in keys]), delimiter=",", fmt="%.10g")
        else:  # .png: keep the last 10 s (the settled cycle)
            self.blocks.append(d)
            rate = block.sample_rate
            while sum(b["time"].size for b in self.blocks) > 10 * rate + block.n:
                self.blocks.pop(0)

    def close(self):
        if self.ext in (".h5", ".hdf5"):
            self.rec.close()
        elif self.ext == ".csv":
            self.fh.close()
        elif self.blocks:
            from .plots import instrument_figure

            data = {k: np.concatenate([b[k] for b in self.blocks]) for k in self.blocks[0]}
            instrument_figure(self.path, data, title=f"scene {self.sc.name}")


def _write_trace(path, tr, p, fn, vs, summary) -> None:
    ext = os.path.splitext(path)[1].lower()
    # (dataset name, data, unit); CSV columns are "name_unit"
    cols = [
        ("time", tr.time, "s"),
        ("lateral_force", tr.lateral_force, "N"),
        ("penetration_depth", tr.penetration_depth, "m"),
        ("sliding_speed", tr.sliding_speed, "m/s"),
        ("spring_extension", tr.spring_extension, "m"),
    ]
    if ext == ".csv":
        header = ",".join(f"{name}_{unit.replace('/', '_')}" for name, _, unit in cols)
        data = np.column_stack([c[1] for c in cols])
        np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.12g")
    elif ext == ".png":
        from .plots import trace_figure

        trace_figure(path, tr, title=f"F_n = {fn:g} N, v_s = {vs:g} m/s, {tr.plan.model} tier")
    else:
        import h5py

        with h5py.File(path, "w") as f:
            g = f.create_group("trajectory")
            for name, data, unit in cols:
                g.create_dataset(name, data=data, compression="gzip").attrs["units"] = unit
            g.attrs["summary"] = json.dumps(summary, default=_json_default)
            g.attrs["parameters"] = json.dumps(p.as_dict())
            g.attrs["normal_force_N"] = fn
            g.attrs["drive_speed_m_s"] = vs


def _speed(text: str) -> float:
    if text == "realtime":
        return 1.0
    if text == "max":
        return float("inf")
    return _positive("--speed", text, "(a factor on real time)")


def cmd_serve(args) -> int:
    from .server import serve

    speed = _speed(args.speed)
    lease = _positive("--lease-time", args.lease_time, "s")
    print(
        f"lfa-sim serving {args.scene} on {args.bind} (data on {args.data_bind or 'port + 1'}), "
        f"speed {args.speed}; Ctrl-C stops",
        file=sys.stderr,
        flush=True,
    )
    serve(
        scene=args.scene, bind=args.bind, data_bind=args.data_bind, speed=speed, lease_time=lease,
        server_key=args.server_key, client_keys=args.client_keys, record=args.record,
    )  # fmt: skip
    return 0


def cmd_keys(args) -> int:
    from .server import make_keys

    public, secret = make_keys(args.folder, args.name)
    _emit(args, {"public": public, "secret": secret}, f"wrote {public} and {secret}")
    return 0


def cmd_bench_realtime(args) -> int:
    from . import bench

    duration = _positive("--duration", args.duration, "s")
    log = (lambda msg: None) if args.json else (lambda msg: print(msg, file=sys.stderr, flush=True))
    res = bench.realtime(args.scene, duration, min(60.0, duration), progress=log)
    lines = [
        f"scene {res['scene']}: {res['simulated_seconds']:.0f} s simulated (noise and the finite loop on)",
        f"  real-time factor: median {res['realtime_factor_median']:.0f}x "
        f"(range {res['realtime_factor_min']:.0f}-{res['realtime_factor_max']:.0f}x over 60 s chunks)",
        f"  Python memory held: {res['python_memory_first_chunk_bytes'] / 1e6:.2f} MB after the first chunk, "
        f"{res['python_memory_last_chunk_bytes'] / 1e6:.2f} MB after the last",
        f"  contact steps per sample: {res['steps_per_sample']:.2f}; compile {res['compile_seconds']:.1f} s",
    ]
    _emit(args, res, "\n".join(lines))
    return 0


def cmd_bench_interface(args) -> int:
    from . import bench

    seconds = _positive("--seconds", args.seconds, "s")
    log = (lambda msg: None) if args.json else (lambda msg: print(msg, file=sys.stderr, flush=True))
    res = bench.interface(seconds, args.scene, progress=log)
    rt = res["round_trip_ms"]
    lines = [
        f"{res['seconds']:.0f} s of 10 kHz streaming at real time, scene {args.scene}",
        f"  command round trip while streaming: p50 {rt['p50']:.2f} ms, p99 {rt['p99']:.2f} ms "
        f"({rt['n']} pings)",
    ]
    for name, v in res["subscribers"].items():
        ok = "consistent" if v["consistent"] else "INCONSISTENT"
        lines.append(f"  {name:<13} received {v['received']:>6} blocks, gaps {v['gaps']:>6} ({ok})")
    lines.append(f"  server CPU: {100 * res['server_cpu_fraction']:.1f}% of one core")
    _emit(args, res, "\n".join(lines))
    return 0


def cmd_bench(args) -> int:
    from . import bench

    log = (lambda msg: None) if args.json else (lambda msg: print(msg, file=sys.stderr, flush=True))
    result = bench.run(quick=args.quick, progress=log)
    if args.plot:
        bench.plot(result, args.plot)
    lines = [
        f"work-precision ({'quick' if args.quick else 'full'}); "
        f"compile time {result['compile_seconds']:.1f} s "
        "(excluded)",
        f"{'scene':<22} {'error':>6} {'lfa-sim (s)':>12} {'scipy (s)':>10} {'speed-up':>9} {'bound':>7}",
    ]
    for scene_name, per in result["per_scene"].items():
        for err, v in per.items():
            fmt = lambda x: "-" if x is None else f"{x:.4f}"  # noqa: E731
            times = lambda x: "-" if x is None else f"{x:.0f}x"  # noqa: E731
            lines.append(
                f"{scene_name:<22} {err:>6} {fmt(v['lfa_sim_s']):>12} {fmt(v['scipy_s']):>10} "
                f"{times(v['speedup']):>9} {times(v['bound']):>7}"
            )
    summary = lambda d: ", ".join(f"{k}: {'-' if v is None else f'{v:.0f}x'}" for k, v in d.items())  # noqa: E731
    floor = max(result["output_floor_s"].values())
    lines += [
        f"bound: scipy's time over {floor * 1e3:.2f} ms, the time to write the output alone",
        "smallest speed-up over the scenes: " + summary(result["speedup_at_error"]),
        f"smallest where the bound leaves room for {result['target']:.0f}x: "
        + summary(result["speedup_at_error_where_reachable"]),
    ]
    if args.plot:
        lines.append(f"wrote {args.plot}")
    payload = {k: v for k, v in result.items() if args.json or k != "runs"}
    _emit(args, payload, "\n".join(lines))
    return 0


# ----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="lfa-sim",
        description="A virtual lateral force apparatus: a hard paraboloid tip ploughing a "
        "viscoplastic polymer film. All inputs and outputs are SI (N, m, m/s, Pa, kg, s).",
    )
    ap.add_argument("--version", action="version", version=f"lfa-sim {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser(
        "steady",
        help="steady sliding and its linear stability at one operating point",
        description="Steady sliding (Eqs. 27-29) and the eigenvalues of the Jacobian of "
        "Eq. (26) at one operating point.",
    )
    s.add_argument(
        "--normal-force",
        default=7.2e-3,
        metavar="N",
        help="normal force F_n in N, 400e-9 to 0.15 (default 7.2e-3)",
    )
    s.add_argument(
        "--drive-speed", default=28e-6, metavar="M_S", help="drive speed v_s in m/s, > 0 (default 28e-6)"
    )
    _add_common(s)
    s.set_defaults(func=cmd_steady)

    b = sub.add_parser(
        "stability-boundary",
        help="lowest unstable normal force per drive speed",
        description="For each drive speed, the lowest F_n in the force range at which "
        "steady sliding is linearly unstable, refined by bisection.",
    )
    b.add_argument(
        "--drive-speed",
        required=True,
        metavar="V1,V2,...",
        help="comma-separated drive speeds in m/s, e.g. 1e-6,1e-5,2.8e-5",
    )
    b.add_argument(
        "--normal-force-range",
        metavar="LOW:HIGH",
        help="force range in N (default 4e-7:0.15, the LFA's range)",
    )
    b.add_argument("--rtol", type=float, default=1e-6, help="relative precision of F_n (default 1e-6)")
    _add_common(b)
    b.set_defaults(func=cmd_boundary)

    m = sub.add_parser(
        "stability-map",
        help="(v_s, F_n) map of linear stability, as in Fig. 8",
        description="Evaluate linear stability on a log grid of drive speeds and normal "
        "forces; mark where dF_f/dv_s > 0; draw boundaries for a parameter family.",
    )
    m.add_argument("--drive-speed-range", metavar="LOW:HIGH", help="m/s (default 1e-8:1e-3)")
    m.add_argument("--normal-force-range", metavar="LOW:HIGH", help="N (default 4e-7:0.15)")
    m.add_argument(
        "--points", default="400x300", metavar="NVxNF", help="grid size, speeds x forces (default 400x300)"
    )
    m.add_argument(
        "--family",
        metavar="NAME=V1,V2,...",
        help="draw one boundary per value of a model parameter, e.g. k_l=8,137,1000",
    )
    m.add_argument("--out", required=True, help="output file: .png/.svg/.pdf picture or .csv table")
    _add_common(m)
    m.set_defaults(func=cmd_map)

    r = sub.add_parser(
        "run",
        help="run the instrument on a scene: landing, dwell, sliding, 10 kHz data",
        description="Run the virtual LFA on a scene (a built-in name or a TOML file): the tip lands under "
        "the feedback loop, dwells for t0, then the stage drives. Prints the regime found in the measured "
        "data, the normal-force excursion over the second half and the speed against real time.",
    )
    r.add_argument("scene", nargs="?", default="table1", help="table1 (default), fig6, or a .toml file")
    r.add_argument("--duration", default="10", metavar="S", help="instrument time in s (default 10)")
    r.add_argument("--out", help="write the data: .h5 (one dataset per channel), .csv, or .png")
    r.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="change one scene value, e.g. loop.gain=1e-4, operating.drive_speed=20e-6 (repeatable)",
    )
    r.add_argument("--json", action="store_true", help="print machine-readable JSON")
    r.set_defaults(func=cmd_run)

    sv = sub.add_parser(
        "serve",
        help="serve the instrument over ZeroMQ (lfa-zmq/1.0) as a device",
        description="Serve a scene as an LFA device: commands on a ROUTER socket (--bind), data blocks "
        "on a PUB socket (--data-bind, default the next port), paced to the wall clock unless --speed "
        "says otherwise. Loopback only, unless CurveZMQ keys are given.",
    )
    sv.add_argument("scene", nargs="?", default="table1", help="table1 (default), fig6, or a .toml file")
    sv.add_argument("--bind", default="tcp://127.0.0.1:5555", help="command endpoint")
    sv.add_argument("--data-bind", default=None, help="data endpoint (default: the command port + 1)")
    sv.add_argument("--speed", default="realtime", help="realtime (default), a factor such as 10, or max")
    sv.add_argument("--lease-time", default="2", metavar="S", help="control lease in s (default 2)")
    sv.add_argument("--record", default=None, metavar="FILE.h5", help="record every block (NeXus HDF5, SWMR)")
    sv.add_argument("--server-key", default=None, help="the server's CurveZMQ NAME.key_secret file")
    sv.add_argument(
        "--client-keys", default=None, help="folder of the admitted clients' public NAME.key files"
    )
    sv.set_defaults(func=cmd_serve)
    ky = sub.add_parser("keys", help="make a CurveZMQ key pair for serve or for a client")
    ky.add_argument("folder", help="where to write NAME.key (public) and NAME.key_secret")
    ky.add_argument("--name", default="lfa", help="file name stem (default lfa)")
    ky.add_argument("--json", action="store_true", help="print machine-readable JSON")
    ky.set_defaults(func=cmd_keys)

    for name, func, helptext in (
        ("simulate", cmd_simulate, "integrate a trajectory: stick-slip or steady, limit cycle, energy check"),
        ("explain", cmd_explain, "show which model tier a scene needs and what dropping each effect costs"),
    ):
        x = sub.add_parser(name, help=helptext, description=helptext)
        x.add_argument("--normal-force", default=7.2e-3, metavar="N", help="F_n in N (default 7.2e-3)")
        x.add_argument("--drive-speed", default=28e-6, metavar="M_S", help="v_s in m/s (default 28e-6)")
        x.add_argument("--duration", default="20", metavar="S", help="simulated time in s (default 20)")
        x.add_argument(
            "--model",
            default="auto",
            choices=["auto", "full", "reduced", "quasistatic"],
            help="model tier (default auto: the cheapest within the error target)",
        )
        x.add_argument(
            "--error-target",
            default="1e-4",
            metavar="REL",
            help="relative error the auto model choice must meet (default 1e-4)",
        )
        if name == "explain":
            x.add_argument(
                "--scene",
                default=None,
                help="explain an instrument scene instead (table1, fig6 or a .toml file)",
            )
        if name == "simulate":
            x.add_argument(
                "--rtol",
                default=None,
                metavar="REL",
                help="integrator tolerance (default: 1e-2 of the error target, at most 1e-6)",
            )
            x.add_argument("--sample-rate", default="10e3", metavar="HZ", help="output rate (default 10e3)")
            x.add_argument(
                "--start",
                default="steady",
                choices=["steady", "rest"],
                help="steady: steady sliding, spring stretched 1%% more; rest: spring "
                "relaxed, tip at rest at the steady depth (default steady)",
            )
            x.add_argument("--out", help="write the trace: .h5, .csv or .png")
        _add_common(x)
        x.set_defaults(func=func)

    bp = sub.add_parser(
        "bench", help="benchmarks", description="Benchmarks, measured side by side in one run."
    )
    bsub = bp.add_subparsers(dest="bench", metavar="BENCH", parser_class=_Parser, required=True)
    wp = bsub.add_parser(
        "work-precision",
        help="time against error, lfa-sim tiers against scipy solve_ivp",
        description="Time against error on the paper's scenes: every lfa-sim tier against "
        "scipy's Radau, BDF and LSODA on Eq. (26) with a numpy right-hand side.",
    )
    wp.add_argument("--quick", action="store_true", help="short runs, fewer scenes (under a minute)")
    wp.add_argument("--plot", metavar="PNG", help="write the work-precision diagram")
    wp.add_argument("--json", action="store_true", help="print machine-readable JSON")
    wp.set_defaults(func=cmd_bench)
    rt = bsub.add_parser(
        "realtime",
        help="the instrument against the wall clock, and its memory over a long run",
        description="Run a scene (default fig6: noise and the finite-bandwidth loop on) for --duration "
        "simulated seconds on one core; print the median real-time factor over 60 s chunks and the "
        "memory held at the start and the end.",
    )
    rt.add_argument("--scene", default="fig6", help="scene name or TOML file (default fig6)")
    rt.add_argument("--duration", default="3600", metavar="S", help="simulated seconds (default 3600)")
    rt.add_argument("--json", action="store_true", help="print machine-readable JSON")
    rt.set_defaults(func=cmd_bench_realtime)
    bi = bsub.add_parser(
        "interface",
        help="the served instrument under load: round trips, subscribers' gaps, server CPU",
        description="Serve a scene at real time; three subscribers keep up and one is throttled; a client "
        "pings meanwhile. Prints the round-trip percentiles, every subscriber's gap count (checked "
        "against the blocks it received) and the server's CPU use.",
    )
    bi.add_argument("--scene", default="fig6", help="scene (default fig6)")
    bi.add_argument("--seconds", default="600", metavar="S", help="streaming time (default 600)")
    bi.add_argument("--json", action="store_true", help="print machine-readable JSON")
    bi.set_defaults(func=cmd_bench_interface)

    f = sub.add_parser(
        "figures",
        help="regenerate the paper's figures into a folder",
        description="Regenerate Figs. 7, 8(a-d), 9 and 10 of the paper as PNG files "
        "(Figs. 9 and 10 integrate Eq. (26): about a second).",
    )
    f.add_argument("--out", default="docs", help="output folder (default docs)")
    f.add_argument(
        "--only",
        nargs="+",
        action="extend",
        help="only these figures: fig7, fig8a-fig8d, fig9, fig10 (space-separated, repeatable)",
    )
    f.add_argument("--json", action="store_true", help="print machine-readable JSON")
    f.set_defaults(func=cmd_figures)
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
    except OSError as exc:
        print(f"lfa-sim: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
