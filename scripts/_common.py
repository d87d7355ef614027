"""What the acquisition scripts share: the command line, progress, and the file layout.

The scripts are written as for a real LFA: they import ``lfa_driver`` and
general libraries (numpy, h5py, matplotlib, tqdm), never ``lfa_sim``.  Files
follow the layout of ``protocols/RECORDING.md`` (the one ``lfa-sim serve
--record`` writes).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time

import numpy as np
from lfa_driver.analysis import regime, smooth  # noqa: F401 - smooth: for the scripts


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


class Interrupted(Exception):
    """Ctrl-C during a measurement, after the instrument was made safe (``failed``: what was not)."""

    def __init__(self, failed):
        super().__init__("interrupted")
        self.failed = failed


@contextlib.contextmanager
def measuring(lfa):
    """The control lease for a measurement, as on a real LFA: the forces tared first if the tip
    is out of contact (the heads drift), and on Ctrl-C the stage stopped and the tip retracted
    before the lease is given back."""
    with lfa.control():
        if lfa.read("state") == "idle":
            lfa.tare()
        try:
            yield
        except KeyboardInterrupt:
            raise Interrupted(lfa.safe_stop()) from None


def run(main) -> int:
    """A script's exit status: ``main()``'s, or 130 on Ctrl-C with a line saying what was done."""
    try:
        return main()
    except Interrupted as exc:
        if exc.failed:
            print("interrupted; making the instrument safe failed: " + "; ".join(exc.failed), file=sys.stderr)
        else:
            print("interrupted: the stage stopped and the tip retracted", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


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


def log_axis(axis):
    """A log axis labelled at 1, 2 and 5 of every decade, in plain numbers, minor labels off (the
    default labels every minor tick of a short range, and they overlap)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def classify(data, sample_rate) -> tuple[str, float | None]:
    """Steady sliding, stick-slip or undetermined, from the measured channels alone
    (``lfa_driver.analysis.regime``: the sliding part after its loading transient)."""
    r = regime(data, sample_rate)
    return r["regime"], r["period_s"]


def record(lfa, path, seconds: float, title: str = "") -> dict:
    """Acquire ``seconds`` of data through the driver and write them in the recording layout."""
    info = lfa.identify()
    data = lfa.acquire(seconds=seconds)
    write_nexus(
        path, data, info["channels"], info, title or f"{seconds:g} s from {info.get('scene', 'the LFA')}"
    )
    return data
