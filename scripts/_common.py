"""What the acquisition scripts share: the command line, progress, and the file layout.

The scripts are written as for a real LFA: they import ``lfa_driver`` and
general libraries (numpy, h5py, matplotlib, tqdm), never ``lfa_sim``.  Files
follow the layout of ``protocols/RECORDING.md`` (the one ``lfa-sim serve
--record`` writes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--endpoint", default="tcp://127.0.0.1:5555", help="the instrument's command socket")
    p.add_argument("--out", default=None, help="output stem: writes STEM.h5 and STEM.png")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each reply (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


class Progress:
    """A tqdm bar on stderr if available and wanted, else nothing."""

    def __init__(self, total, desc, quiet=False):
        self.bar = None
        if not quiet and sys.stderr.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False)
            except ImportError:
                self.bar = None

    def update(self, n=1):
        if self.bar:
            self.bar.update(n)

    def close(self):
        if self.bar:
            self.bar.close()


def fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _entry(f, title: str):
    """The file's one NXentry, the default, with its title and start time; its NXdata is "data"."""
    f.attrs["default"] = "entry"
    entry = f.create_group("entry")
    entry.attrs["NX_class"] = "NXentry"
    entry.attrs["default"] = "data"
    entry.create_dataset("title", data=title)
    entry.create_dataset("start_time", data=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    return entry


def write_nexus(
    path, data: dict, units: dict, info: dict, title: str, extra: dict | None = None, signal="lateral_force"
):
    """One acquisition as NeXus (see protocols/RECORDING.md): NXlog per channel, NXdata, NXnote."""
    import h5py

    with h5py.File(path, "w") as f:
        entry = _entry(f, title)
        inst = entry.create_group("instrument")
        inst.attrs["NX_class"] = "NXinstrument"
        t = np.asarray(data["time"])
        for name, unit in units.items():
            if name not in data:
                continue
            log = inst.create_group(name)
            log.attrs["NX_class"] = "NXlog"
            v = log.create_dataset("value", data=np.asarray(data[name]))
            v.attrs["units"] = unit
            tt = log.create_dataset("time", data=t - t[0])
            tt.attrs["units"] = "s"
        sample = entry.create_group("sample")
        sample.attrs["NX_class"] = "NXsample"
        sample.create_dataset("name", data=str(info.get("scene", "sample")))
        nxdata = entry.create_group("data")
        nxdata.attrs["NX_class"] = "NXdata"
        nxdata.attrs["signal"] = signal
        nxdata.attrs["axes"] = "time"
        nxdata[signal] = inst[signal]["value"]
        nxdata["time"] = inst[signal]["time"]
        note = entry.create_group("note")
        note.attrs["NX_class"] = "NXnote"
        note.create_dataset("type", data="application/json")
        note.create_dataset("data", data=json.dumps({"instrument": info, **(extra or {})}, default=float))


def write_table(path, columns: dict, units: dict, info: dict, title: str, signal: str, axis: str, extra=None):
    """A table of results (one row per measurement point) as an NXentry with an NXdata."""
    import h5py

    with h5py.File(path, "w") as f:
        entry = _entry(f, title)
        nxdata = entry.create_group("data")
        nxdata.attrs["NX_class"] = "NXdata"
        nxdata.attrs["signal"] = signal
        nxdata.attrs["axes"] = axis
        for name, values in columns.items():
            ds = nxdata.create_dataset(name, data=np.asarray(values))
            ds.attrs["units"] = units.get(name, "1")
        note = entry.create_group("note")
        note.attrs["NX_class"] = "NXnote"
        note.create_dataset("type", data="application/json")
        note.create_dataset("data", data=json.dumps({"instrument": info, **(extra or {})}, default=float))


def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def smooth(x, n):
    if n <= 1 or x.size < n:
        return x.copy()
    c = np.cumsum(np.insert(x, 0, 0.0))
    mid = (c[n:] - c[:-n]) / n
    left = (n - 1) // 2
    return np.concatenate([np.full(left, mid[0]), mid, np.full(x.size - mid.size - left, mid[-1])])


def classify(lateral_force, sample_rate) -> tuple[str, float | None]:
    """Steady sliding or stick-slip, from the measured F_l alone.

    Over the last half of the record: smooth over 10 ms and take out the fitted straight
    line (the heads' drift); stick-slip when the peak-to-peak left exceeds 8% of the mean
    force and thirty times the noise (the rms about the smoothed signal), and is sustained
    (the last quarter at least 70% of the third).
    """
    x = np.asarray(lateral_force, dtype=float)
    x = x[x.size // 2 :]
    n = max(1, int(round(10e-3 * sample_rate)))
    s = smooth(x, n)
    noise = float(np.std(x - s))
    mean = float(np.mean(np.abs(s)))
    t = np.arange(s.size, dtype=float)
    s = s - np.polyval(np.polyfit(t, s, 1), t)
    q = s.size // 2
    a3, a4 = float(np.ptp(s[:q])), float(np.ptp(s[q:]))
    slip = a4 > max(0.08 * mean, 30 * noise) and a4 >= 0.7 * a3
    period = None
    if slip:
        m = 0.5 * (s.max() + s.min())
        up = np.nonzero((s[:-1] < m) & (s[1:] >= m))[0]
        if up.size >= 2:
            period = float(np.median(np.diff(up))) / sample_rate
    return ("stick-slip" if slip else "steady"), period


def record(lfa, path, seconds: float, title: str = "") -> dict:
    """Acquire ``seconds`` of data through the driver and write them in the recording layout."""
    info = lfa.identify()
    data = lfa.acquire(seconds=seconds)
    write_nexus(
        path, data, info["channels"], info, title or f"{seconds:g} s from {info.get('scene', 'the LFA')}"
    )
    return data
