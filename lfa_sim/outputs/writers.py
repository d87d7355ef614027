"""The files the commands write: stability maps as CSV, trajectories and instrument runs.

Instrument runs go to ``.h5`` through :class:`lfa_sim.outputs.recording.Recorder`
(the recording layout of ``protocols/RECORDING.md``), to ``.csv``, or to a
``.png`` of the last 10 s; trajectories to ``.h5``, ``.csv`` or ``.png``.
"""

from __future__ import annotations

import json
import os

import numpy as np

from .. import __version__
from ..config import schema


def json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def write_map_csv(path, fam_name, maps) -> None:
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


class RunWriter:
    """Streams blocks to .h5 (the recording layout, :class:`lfa_sim.outputs.recording.Recorder`) or .csv."""

    def __init__(self, path, sc, units):
        self.path = path
        self.ext = os.path.splitext(path)[1].lower()
        self.units = units
        self.sc = sc
        self.blocks = []
        if self.ext in (".h5", ".hdf5"):
            from lfa_protocol import VERSION

            from .recording import About, Recorder

            rate = sc.nominal.daq.sample_rate
            software = f"lfa-sim {__version__}"
            about = About(software, VERSION, title=f"lfa-sim run {sc.name}")
            self.rec = Recorder(path, rate, units, sc.as_dict(), about, parameter_units=schema.units_of)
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
            if self.rec.error:
                raise OSError(self.rec.error)
        elif self.ext == ".csv":
            self.fh.close()
        elif self.blocks:
            from .plots import instrument_figure

            data = {k: np.concatenate([b[k] for b in self.blocks]) for k in self.blocks[0]}
            instrument_figure(self.path, data, title=f"scene {self.sc.name}")


def write_trace(path, tr, p, fn, vs, summary) -> None:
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
            g.attrs["summary"] = json.dumps(summary, default=json_default)
            g.attrs["parameters"] = json.dumps(p.as_dict())
            g.attrs["normal_force_N"] = fn
            g.attrs["drive_speed_m_s"] = vs


__all__ = ["write_map_csv", "RunWriter", "write_trace"]
