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
import os
import signal
import sys
import threading
import time

import numpy as np
from lfa_driver.analysis import regime, smooth  # noqa: F401 - smooth: for the scripts


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--endpoint", default="tcp://127.0.0.1:5555", help="the instrument's command socket")
    p.add_argument("--out", default=None, help="output stem: writes STEM.h5 and STEM.png")
    p.add_argument("--overwrite", action="store_true", help="replace the outputs if they exist")
    p.add_argument(
        "--stay", action="store_true",
        help="leave the tip in contact at the end and on an error (default: the tip is retracted; "
        "the stage is stopped either way)",
    )  # fmt: skip
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each reply (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def outputs(stem: str, overwrite: bool, suffixes=(".h5", ".png")) -> str:
    """``stem``, after checking that none of its outputs exists (unless ``overwrite``): a run
    never replaces an earlier one's files without being asked to."""
    for suffix in suffixes:
        path = stem + suffix
        if os.path.exists(path) and not overwrite:
            raise Refused(f"{path} exists: choose another --out, or pass --overwrite to replace it")
    return stem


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


class Refused(Exception):
    """A script's own check failed before anything was measured (its text says what to do)."""


class Terminated(BaseException):
    """SIGTERM, raised where the script is so that it ends as on Ctrl-C."""


class Stopped(Exception):
    """The measurement ended early (an error, Ctrl-C, SIGTERM); the instrument was made safe.
    ``line``: one line saying why and what was done; ``status``: the script's exit status."""

    def __init__(self, why: BaseException, done: str, kept: str = ""):
        what, self.status = reason(why)
        self.line = f"{what}; {done}" + (f"; {kept}" if kept else "")
        super().__init__(self.line)


def reason(why: BaseException) -> tuple[str, int]:
    """Why a measurement ended early, in words, and the exit status that goes with it."""
    if isinstance(why, KeyboardInterrupt):
        return "interrupted", 130
    if isinstance(why, Terminated):
        return "terminated (SIGTERM)", 143
    return f"error: {why}", 2


@contextlib.contextmanager
def measuring(lfa, stay: bool = False, keep=None):
    """The control lease for a measurement, as on a real LFA: the forces tared first if the tip
    is out of contact (the heads drift), and on every way out (the end, an error, Ctrl-C,
    SIGTERM) the stage stopped and the tip retracted (unless ``stay``) before the lease is given
    back.  Ended early, ``keep(why)`` (if given) saves what was measured, and :class:`Stopped`
    is raised with one line saying why, what was made safe and what was kept."""
    with lfa.control():
        if lfa.read("state") == "idle":
            lfa.tare()
        try:
            yield
        except BaseException as exc:  # noqa: BLE001 - every way out makes the instrument safe
            if isinstance(exc, (KeyboardInterrupt, Terminated)):
                handled()
            failed = _make_safe(lfa, stay)
            kept = _keep(keep, exc)
            raise Stopped(exc, _done(failed, stay), kept) from None
        failed = _make_safe(lfa, stay)
        if failed:
            print(f"warning: {_done(failed, stay)}", file=sys.stderr)


def _make_safe(lfa, stay: bool) -> list:
    if stay:
        try:
            if lfa.read("state") == "sliding":
                lfa.stop()
            return []
        except Exception as exc:  # noqa: BLE001 - tidying up on the way out: report, do not raise
            return [f"stop: {exc}"]
    return lfa.safe_stop()


def _done(failed: list, stay: bool) -> str:
    if failed:
        return "making the instrument safe failed: " + "; ".join(failed)
    if stay:
        return "the stage was stopped; the tip stays in contact (--stay)"
    return "the stage was stopped and the tip retracted"


def _keep(keep, why) -> str:
    if keep is None:
        return ""
    try:
        return keep(why) or ""
    except Exception as exc:  # noqa: BLE001 - what could not be kept is said, not raised
        return f"keeping what was measured failed: {exc}"


class _Signalled:
    """A signal seen, until the script takes its exception: a handler's exception raised inside
    a callback that swallows it (a weakref's, the garbage collector's) would be lost, so the
    signal is sent again every 50 ms until :func:`handled` is called."""

    pending = False
    done = threading.Event()


def _raiser(exc_type):
    def handler(signum, frame):
        if not _Signalled.pending:
            _Signalled.pending = True
            _Signalled.done.clear()

            def again():
                while not _Signalled.done.wait(0.05):
                    os.kill(os.getpid(), signum)

            threading.Thread(target=again, daemon=True).start()
        raise exc_type()

    return handler


def _unraisable(info, default=sys.unraisablehook):
    """A signal's exception swallowed by a callback is not printed: it is raised again (see
    :class:`_Signalled`); anything else is reported as Python would."""
    if isinstance(info.exc_value, (Terminated, KeyboardInterrupt)):
        return
    default(info)


def handled():
    """The signal's exception was taken: no more of it."""
    _Signalled.done.set()
    _Signalled.pending = False


def run(main) -> int:
    """A script's exit status: ``main()``'s, or, if it ended early, one line saying why and the
    status (2 an error, 130 Ctrl-C, 143 SIGTERM).  SIGTERM ends a script as Ctrl-C does."""

    signal.signal(signal.SIGTERM, _raiser(Terminated))
    signal.signal(signal.SIGINT, _raiser(KeyboardInterrupt))
    sys.unraisablehook = _unraisable
    try:
        return main()
    except Stopped as exc:
        print(exc.line, file=sys.stderr)
        return exc.status
    except Refused as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        handled()
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        handled()
        print("terminated (SIGTERM)", file=sys.stderr)
        return 143


def _note(entry, info: dict, extra: dict | None):
    """The entry's NXnote: the instrument's identity and what the script adds, as JSON; a
    record is ``complete`` unless ``extra`` says otherwise (and then its ``end`` says why)."""
    note = entry.create_group("note")
    note.attrs["NX_class"] = "NXnote"
    note.create_dataset("type", data="application/json")
    note.create_dataset(
        "data", data=json.dumps({"instrument": info, "complete": True, **(extra or {})}, default=float)
    )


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
    trace = TraceFile(path, units, info, title, signal)
    trace.add(data)
    trace.close(extra)


class TraceFile:
    """A trace written as it is acquired, in the layout :func:`write_nexus` writes: each part
    appended and flushed, so that a measurement ended early keeps what it recorded, whole; the
    note says whether the trace is complete, and if not, why it ended."""

    def __init__(self, path, units: dict, info: dict, title: str, signal="lateral_force"):
        import h5py

        self.f = h5py.File(path, "w")
        self.units, self.info, self.signal = dict(units), info, signal
        entry = _entry(self.f, title)
        self.inst = entry.create_group("instrument")
        self.inst.attrs["NX_class"] = "NXinstrument"
        sample = entry.create_group("sample")
        sample.attrs["NX_class"] = "NXsample"
        sample.create_dataset("name", data=str(info.get("scene", "sample")))
        self.t0 = None
        self.samples = 0

    def add(self, data: dict):
        """One acquisition's channels (and "time"), appended; Ctrl-C and SIGTERM wait until every
        channel has it (the file's channels always have one length)."""
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            self._append(data)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def _append(self, data: dict):
        t = np.asarray(data["time"], dtype=float)
        if self.t0 is None:
            self.t0 = float(t[0])
            for name, unit in list(self.units.items()):
                if name not in data:
                    del self.units[name]
                    continue
                log = self.inst.create_group(name)
                log.attrs["NX_class"] = "NXlog"
                dtype = np.asarray(data[name]).dtype
                v = log.create_dataset("value", shape=(0,), maxshape=(None,), dtype=dtype, chunks=(10_000,))
                v.attrs["units"] = unit
                tt = log.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(10_000,))
                tt.attrs["units"] = "s"
        n = t.size
        for name in self.units:
            log = self.inst[name]
            for key, values in (("value", np.asarray(data[name])), ("time", t - self.t0)):
                ds = log[key]
                ds.resize((self.samples + n,))
                ds[self.samples :] = values
        self.samples += n
        self.f.flush()

    def close(self, extra: dict | None = None, why: str = ""):
        """The NXdata and the note (``complete``, and ``end``: why it ended early), then closed."""
        entry = self.f["entry"]
        if self.samples and self.signal in self.units:
            nxdata = entry.create_group("data")
            nxdata.attrs["NX_class"] = "NXdata"
            nxdata.attrs["signal"] = self.signal
            nxdata.attrs["axes"] = "time"
            nxdata[self.signal] = self.inst[self.signal]["value"]
            nxdata["time"] = self.inst[self.signal]["time"]
        _note(entry, self.info, {"complete": not why, **({"end": why} if why else {}), **(extra or {})})
        self.f.close()


def ended(why) -> dict:
    """What a table written after an early end says of it (its note's ``complete``, ``end``)."""
    return {"complete": False, "end": reason(why)[0]}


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
        _note(entry, info, extra)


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


def record_into(trace: TraceFile, lfa, seconds: float, bar=None) -> dict:
    """``seconds`` of data acquired into ``trace`` block by block as they arrive, so that an
    early end keeps what came; the whole record returned as ``acquire`` returns it.  ``bar``
    moves one step per second recorded."""
    rate = float(lfa.identify()["sample_rate"])
    counts = [0, 0]  # samples written, seconds shown

    def add(part):
        trace.add(part)
        counts[0] += part["time"].size
        while bar is not None and counts[1] < counts[0] // rate:
            bar.update()
            counts[1] += 1

    data = lfa.acquire(seconds=seconds, on_block=add)
    data.pop("_seq", None)
    return data
