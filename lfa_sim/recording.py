"""HDF5 recordings in NeXus form, written as the data arrive.

Layout (one file per run; ``protocols/RECORDING.md`` is the reference)::

    /                           @default = "entry"
    /entry                      NXentry, @default = "data"
      title, start_time
      /instrument               NXinstrument
        /<channel>              NXlog per channel: value (@units), time (s, from the run's start)
        /calibration            NXparameters: the nominal constants the data were computed with
      /sample                   NXsample: the film and tip (Table I), @units on each
      /data                     NXdata, @signal = "lateral_force", @axes = "time" (links into the logs)
      /note                     NXnote, application/json: scene, software and protocol versions

Whole chunks of one second are appended (resizable datasets, chunked by one
second), the file is in SWMR mode so that a viewer can read while it grows,
and it is flushed after every chunk: a killed process loses at most the
last second.
"""

from __future__ import annotations

import json
import time

import h5py
import numpy as np


def _attrs(obj, **kw):
    for k, v in kw.items():
        obj.attrs[k] = v


class Recorder:
    def __init__(
        self, path, sample_rate, units: dict, scene: dict, software: str, protocol: str, title="",
        parameter_units=None,
    ):  # fmt: skip
        """``units``: each channel's unit; ``parameter_units(path)``: the unit of a scene value
        (``"springs.k_l"`` -> ``"N/m"``), from the schema (``lfa_sim.schema.units_of``)."""
        unit_of = parameter_units or (lambda path: "1")
        self.path = path
        self.rate = float(sample_rate)
        self.chunk = max(1, int(round(self.rate)))  # one second
        self.units = units
        self.f = h5py.File(path, "w", libver="latest")
        f = self.f
        f.attrs["default"] = "entry"  # NeXus: where a viewer finds the default plot
        f.attrs["creator"] = software
        entry = f.create_group("entry")
        _attrs(entry, NX_class="NXentry", default="data")
        entry.create_dataset("title", data=title or f"lfa-sim {scene.get('name', '')}")
        entry.create_dataset("start_time", data=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        inst = entry.create_group("instrument")
        _attrs(inst, NX_class="NXinstrument")
        inst.create_dataset("name", data="lateral force apparatus (simulated)")
        self.logs = {}
        for name, unit in units.items():
            log = inst.create_group(name)
            _attrs(log, NX_class="NXlog")
            dtype = np.uint16 if name == "flags" else np.float64
            v = log.create_dataset("value", shape=(0,), maxshape=(None,), chunks=(self.chunk,), dtype=dtype)
            v.attrs["units"] = unit
            t = log.create_dataset(
                "time", shape=(0,), maxshape=(None,), chunks=(self.chunk,), dtype=np.float64
            )
            t.attrs["units"] = "s"
            self.logs[name] = (v, t)
        cal = inst.create_group("calibration")
        _attrs(cal, NX_class="NXparameters")
        for section in ("springs", "heads", "piezo", "loop", "daq"):
            for key, value in _flatten(scene.get(section, {}), section).items():
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    ds = cal.create_dataset(key, data=value)
                    ds.attrs["units"] = unit_of(key)
        sample = entry.create_group("sample")
        _attrs(sample, NX_class="NXsample")
        sample.create_dataset("name", data="polyester film (HMMM crosslinked), hard paraboloid tip")
        for key, value in scene.get("contact", {}).items():
            ds = sample.create_dataset(key, data=value)
            ds.attrs["units"] = unit_of("contact." + key)
        data = entry.create_group("data")
        _attrs(data, NX_class="NXdata", signal="lateral_force", axes="time")
        data["lateral_force"] = self.logs["lateral_force"][0]
        data["time"] = self.logs["lateral_force"][1]
        for extra in ("normal_force", "depth"):
            if extra in self.logs:
                data[extra] = self.logs[extra][0]
        data.attrs["auxiliary_signals"] = [n for n in ("normal_force", "depth") if n in self.logs]
        note = entry.create_group("note")
        _attrs(note, NX_class="NXnote")
        note.create_dataset("type", data="application/json")
        note.create_dataset(
            "data",
            data=json.dumps({"scene": scene, "software": software, "protocol": protocol}, default=float),
        )
        f.swmr_mode = True
        self.pending = {name: [] for name in units}
        self.pending_t = []
        self.t_start = None
        self.n_pending = 0

    def add(self, t0: float, channels: dict):
        """A block of samples from ``t0`` (s); whole seconds are written and flushed."""
        n = next(iter(channels.values())).size
        if self.t_start is None:
            self.t_start = t0
        self.pending_t.append(t0 - self.t_start + np.arange(n) / self.rate)
        for name in self.units:
            self.pending[name].append(np.asarray(channels[name]))
        self.n_pending += n
        if self.n_pending >= self.chunk:
            self.flush()

    def flush(self):
        if not self.n_pending:
            return
        t = np.concatenate(self.pending_t)
        for name, (v, tt) in self.logs.items():
            x = np.concatenate(self.pending[name])
            m = v.shape[0]
            v.resize((m + x.size,))
            v[m:] = x
            tt.resize((m + x.size,))
            tt[m:] = t
            self.pending[name] = []
        self.pending_t = []
        self.n_pending = 0
        self.f.flush()

    def close(self):
        self.flush()
        self.f.close()


def _flatten(d, prefix):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}.{k}"))
        else:
            out[f"{prefix}.{k}"] = v
    return out


def read(path) -> dict:
    """Every channel of a recording: name -> array, plus "time" (s from the start)."""
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        inst = f["entry/instrument"]
        out = {name: inst[name]["value"][()] for name in inst if inst[name].attrs.get("NX_class") == "NXlog"}
        out["time"] = inst["lateral_force"]["time"][()]
    return out


__all__ = ["Recorder", "read"]
