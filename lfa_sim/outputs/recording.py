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
import os
import resource
import time
from dataclasses import dataclass

import h5py
import numpy as np


def _attrs(obj, **kw):
    for k, v in kw.items():
        obj.attrs[k] = v


#: the scene's sections that are not the instrument's constants: every other one (each
#: component of the instrument, a new one too) goes into the calibration group
NOT_INSTRUMENT = ("name", "contact", "operating", "calibration", "integration")


@dataclass(frozen=True)
class About:
    """Who writes a recording: the software and protocol versions, and the entries' title."""

    software: str
    protocol: str
    title: str = ""


class Recorder:
    """Streams blocks into one file: an NXentry per session, whole seconds, SWMR, flushed.

    A failure to write (a full disk, a vanished folder, a file-size limit) never raises out of
    :meth:`add`: the recorder keeps what was fully written, trims the datasets back to it,
    closes the file and sets :attr:`error`; the caller carries on without it.
    """

    def __init__(
        self, path, sample_rate, units: dict, scene: dict, about: About, parameter_units=None,
        session: str | None = None,
    ):  # fmt: skip
        """``units``: each channel's unit; ``about``: who writes it; ``parameter_units(path)``: the
        unit of a scene value (``"springs.k_l"`` -> ``"N/m"``), from the schema
        (``lfa_sim.config.schema.units_of``); ``session``: the session the first blocks belong to
        (another one starts a new entry)."""
        self.path = path
        self.rate = float(sample_rate)
        self.chunk = max(1, int(round(self.rate)))  # one second
        self.units = units
        self.software = about.software
        self.protocol = about.protocol
        self.title = about.title
        self.unit_of = parameter_units or (lambda path: "1")
        self.error: str | None = None
        self.entries: list[str] = []
        self.session = session
        self.written = 0  # samples written into the present entry
        self.f = h5py.File(path, "w", libver="latest")
        self.f.attrs["default"] = "entry"  # NeXus: where a viewer finds the default plot
        self.f.attrs["creator"] = self.software
        self._entry(scene)
        self.f.swmr_mode = True
        self._reset_pending()

    # -- layout -------------------------------------------------------------------------------
    def _entry(self, scene: dict):
        """A new NXentry (``entry``, ``entry_2``, ...) with its logs, calibration, sample, data, note."""
        name = "entry" if not self.entries else f"entry_{len(self.entries) + 1}"
        self.entries.append(name)
        f = self.f
        entry = f.create_group(name)
        _attrs(entry, NX_class="NXentry", default="data")
        entry.create_dataset("title", data=self.title or f"lfa-sim {scene.get('name', '')}")
        entry.create_dataset("start_time", data=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        if self.session:
            entry.create_dataset("session", data=self.session)
        inst = entry.create_group("instrument")
        _attrs(inst, NX_class="NXinstrument")
        inst.create_dataset("name", data="lateral force apparatus (simulated)")
        self.logs = {}
        for ch, unit in self.units.items():
            log = inst.create_group(ch)
            _attrs(log, NX_class="NXlog")
            dtype = np.uint16 if ch == "flags" else np.float64
            v = log.create_dataset("value", shape=(0,), maxshape=(None,), chunks=(self.chunk,), dtype=dtype)
            v.attrs["units"] = unit
            t = log.create_dataset(
                "time", shape=(0,), maxshape=(None,), chunks=(self.chunk,), dtype=np.float64
            )
            t.attrs["units"] = "s"
            self.logs[ch] = (v, t)
        cal = inst.create_group("calibration")
        _attrs(cal, NX_class="NXparameters")
        for section in [s for s in scene if s not in NOT_INSTRUMENT and isinstance(scene[s], dict)]:
            for key, value in _flatten(scene[section], section).items():
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    ds = cal.create_dataset(key, data=value)
                    ds.attrs["units"] = self.unit_of(key)
        sample = entry.create_group("sample")
        _attrs(sample, NX_class="NXsample")
        sample.create_dataset("name", data="polyester film (HMMM crosslinked), hard paraboloid tip")
        for key, value in scene.get("contact", {}).items():
            ds = sample.create_dataset(key, data=value)
            ds.attrs["units"] = self.unit_of("contact." + key)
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
        meta = {"scene": scene, "software": self.software, "protocol": self.protocol, "session": self.session}
        note.create_dataset("data", data=json.dumps(meta, default=float))
        self.written = 0

    def _reset_pending(self):
        self.pending = {name: [] for name in self.units}
        self.pending_t = []
        self.t_start = None
        self.n_pending = 0

    def new_session(self, session: str, scene: dict):
        """Blocks of another session follow: write what is pending, and start a new NXentry, whose
        time axis starts at 0 again (a file's time axis never goes back within an entry)."""
        if self.error:
            return
        self.flush()
        if self.error:
            return
        try:
            self.f.close()  # new groups cannot be made in SWMR mode: reopen to add the entry
            self.f = h5py.File(self.path, "a", libver="latest")
            self.session = session
            self._entry(scene)
            self.f.swmr_mode = True
        except (OSError, RuntimeError, ValueError) as exc:
            self._fail(exc)
        self._reset_pending()

    # -- writing ------------------------------------------------------------------------------
    def add(self, t0: float, channels: dict, session: str | None = None, scene: dict | None = None):
        """A block of samples from ``t0`` (s); whole seconds are written and flushed.  A block of
        another ``session`` starts a new entry (its ``scene`` given)."""
        if self.error:
            return
        if session is not None and self.session is not None and session != self.session:
            self.new_session(session, scene or {})
        elif session is not None:
            self.session = session
        n = next(iter(channels.values())).size
        if self.t_start is None:
            self.t_start = t0 - self.written / self.rate
        self.pending_t.append(t0 - self.t_start + np.arange(n) / self.rate)
        for name in self.units:
            self.pending[name].append(np.asarray(channels[name]))
        self.n_pending += n
        if self.n_pending >= self.chunk:
            self.flush()

    def _room(self, nbytes: int) -> str | None:
        """Why ``nbytes`` more (and a margin) would not fit: the disk's free space or the process's
        file-size limit; None if they fit.  Checked before every write, so that a full disk stops
        the recording with the file whole, rather than half way through a second."""
        margin = 4 * nbytes + (1 << 20)
        try:
            size = os.path.getsize(self.path)
            st = os.statvfs(os.path.dirname(os.path.abspath(self.path)))
        except OSError as exc:
            return f"the file cannot be reached ({exc})"
        free = st.f_bavail * st.f_frsize
        if free < margin:
            return f"the disk is nearly full ({free / 2**20:.1f} MiB free)"
        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if limit != resource.RLIM_INFINITY and size + margin > limit:
            return f"the file would pass this process's file-size limit of {limit / 2**20:.1f} MiB"
        return None

    def flush(self):
        """Write the pending samples; on a failure, trim back to what was written before, close."""
        if not self.n_pending or self.error:
            return
        t = np.concatenate(self.pending_t)
        m = self.written
        why = self._room(sum(np.concatenate(self.pending[n]).nbytes for n in self.units) + t.nbytes)
        if why:
            self._fail(OSError(f"{why}; {m / self.rate:g} s recorded in {self.entries[-1]}"))
            self._reset_pending()
            return
        try:
            for _name, (v, tt) in self.logs.items():
                v.resize((m + t.size,))
                tt.resize((m + t.size,))
            for name, (v, tt) in self.logs.items():
                v[m:] = np.concatenate(self.pending[name])
                tt[m:] = t
            self.f.flush()
            self.written = m + t.size
        except (OSError, RuntimeError, ValueError) as exc:
            self._fail(exc, keep=m)
        self._reset_pending()
        if not self.error:
            self.t_start = None

    def _fail(self, exc, keep: int | None = None):
        """Stop recording: the datasets back to ``keep`` samples (the last whole second), closed."""
        self.error = f"recording to {self.path} stopped: {exc}"
        try:
            if keep is not None:
                for v, tt in self.logs.values():
                    v.resize((keep,))
                    tt.resize((keep,))
            self.f.flush()
        except Exception:  # noqa: BLE001 - the file is left as the library can leave it
            pass
        try:
            self.f.close()
        except Exception:  # noqa: BLE001
            pass

    def close(self):
        if self.error:
            return
        self.flush()
        if not self.error:
            try:
                self.f.close()
            except (OSError, RuntimeError) as exc:
                self.error = f"recording to {self.path}: closing failed: {exc}"


def _flatten(d, prefix):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}.{k}"))
        else:
            out[f"{prefix}.{k}"] = v
    return out


def read(path, entry: str = "entry") -> dict:
    """Every channel of one entry of a recording: name -> array, plus "time" (s from its start)."""
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        inst = f[entry]["instrument"]
        out = {name: inst[name]["value"][()] for name in inst if inst[name].attrs.get("NX_class") == "NXlog"}
        out["time"] = inst["lateral_force"]["time"][()]
    return out


__all__ = ["About", "Recorder", "read"]
