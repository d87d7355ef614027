"""The server's recording: every block into a NeXus file, begun by ``--record`` or by
``do record`` (lfa-zmq 1.1) and ended by ``do stop_recording``; a failure to write ends the
recording, never the server."""

from __future__ import annotations

import contextlib
import os

import lfa_protocol as P
from lfa_protocol import LFAError

from ...config.schema import units_of


class Recording:
    """The recording, as a part of :class:`~.serving.Server`: uses its ``o`` (options),
    ``device``, ``recorder`` and ``_log``."""

    def _start_recording(self, path):
        from ... import __version__
        from ...outputs.recording import About, Recorder

        dev = self.device
        info = dev.identify()
        about = About(f"lfa-sim {__version__}", P.VERSION, title=f"lfa-sim serve {dev.scene.name}")
        self.recorder = Recorder(
            path, info["sample_rate"], info["channels"], dev.scene.as_dict(), about,
            parameter_units=units_of, session=dev.session,
        )  # fmt: skip
        dev.recording = {"file": path, "entry": "entry", "error": ""}

    def _record_control(self, action: str, name: str | None) -> dict:
        """``do record`` and ``do stop_recording`` (1.1): a file NAME.h5 in the data folder."""
        dev = self.device
        if action == "stop":
            if not self.recorder:
                raise LFAError("IsBusy", "not recording", "name")
            if self.o.record and os.path.abspath(self.recorder.path) == os.path.abspath(self.o.record):
                raise LFAError(
                    "IsBusy", "the server records into its own --record file, which only the operator "
                    "ends (by stopping the server); do stop_recording ends a recording begun by do record",
                    "name",
                )  # fmt: skip
            rec = self.recorder
            t_start, samples = rec.t_start, int(rec.written + rec.n_pending)
            rec.close()
            out = {
                "file": os.path.basename(rec.path), "path": os.path.abspath(rec.path),
                "entries": list(rec.entries), "error": rec.error or "",
                # the last entry's first sample (instrument time, s) and its samples, for a client
                # that points others at the file (a Bluesky StreamResource)
                "t_start": t_start, "samples": samples,
            }  # fmt: skip
            self.recorder = None
            dev.recording = None
            return out
        if self.recorder and not self.recorder.error:
            raise LFAError("IsBusy", f"already recording to {os.path.basename(self.recorder.path)}", "name")
        path = os.path.join(self.o.data_dir, name + ".h5")
        if os.path.exists(path):
            raise LFAError("RangeError", f"{name}.h5 exists in the data folder: choose another name", "name")
        try:
            self._start_recording(path)
        except Exception as exc:  # noqa: BLE001 - h5py raises several kinds for a file it cannot write
            if self.recorder is not None:
                with contextlib.suppress(Exception):
                    self.recorder.f.close()
            self.recorder = None
            dev.recording = None
            with contextlib.suppress(OSError):
                os.remove(path)  # what the failed start left would take the name
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise LFAError("HardwareError", f"cannot record into the data folder: {why}", "name") from None
        self._log(f"lfa-sim: recording to {path}")
        return {"file": name + ".h5", "path": os.path.abspath(path), "entry": dev.recording["entry"]}

    def _record(self, blk: dict):
        """The block into the recording; a failure to write ends the recording, never the server
        (the file keeps what was written before it, and its state says why)."""
        dev, rec = self.device, self.recorder
        try:
            rec.add(blk["t0"], blk["channels"], session=dev.session, scene=dev.scene.as_dict())
        except Exception as exc:  # noqa: BLE001 - a writer's failure is the recording's, not the server's
            try:
                rec.f.close()  # what was flushed before stays a readable file
            except Exception:  # noqa: BLE001 - closing what can be closed; the first error is the one kept
                pass
            rec.error = f"recording to {rec.path} failed: {type(exc).__name__}: {exc}"[:300]
        if rec.error:
            self._log(f"lfa-sim: {rec.error}; serving goes on without it")
            if dev.recording is not None:
                dev.recording = dict(dev.recording, error=rec.error)
        elif dev.recording and rec.entries[-1] != dev.recording["entry"]:
            dev.recording = dict(dev.recording, entry=rec.entries[-1])
