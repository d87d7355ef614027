"""The examples of a markdown page, read and run as a reader would run them.

A page's fenced blocks run in order, in a fresh folder:

- ``console``: each ``$ COMMAND`` runs in bash (a trailing ``\\`` continues it on the next line);
  the lines under it, up to the next ``$``, are what it prints. A command that ends in ``&`` is
  started in the background (a served instrument is waited for until it answers, a dask scheduler
  until its port is open) and stopped when the page ends; what it prints is not compared. A
  ``console`` block with no ``$`` right after a ``python`` block is what that block prints.
- ``python``: the block runs as a script of its own (``python -c``).

What a command prints is compared line by line with what the page shows: ``...`` alone on a line
stands for any number of lines, ``...`` inside a line for any text, and a number matches a number
within :data:`RELATIVE` of it (the noise of the heads and the moment a command lands in instrument
time move the last digits; a wrong number, a renamed field or a changed output does not pass).

The pages name the default endpoints (``127.0.0.1:5555``, ``:5556``, SECoP ``127.0.0.1:10767``,
a dask scheduler ``127.0.0.1:8786``); :func:`localize` puts free ports in their place, so that
the tests run beside each other, and gives ``lfa-sim serve``, ``lfa-sim ctl`` and the scripts in
``scripts/`` those ports (the scripts' default endpoint is ``localhost:5555``).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RELATIVE = 0.03
FENCE = re.compile(r"^(`{3,})([\w-]*)[^\n]*\n(.*?)^\1[ \t]*$", re.S | re.M)
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
DEFAULT_PORTS = {"5555": "command", "5556": "data", "10767": "secop", "8786": "dask"}


@dataclass
class Step:
    kind: str  # "command" or "python"
    text: str
    expected: list[str] | None = None  # None: not checked
    background: bool = False
    where: str = ""


def blocks(markdown: str) -> list[tuple[str, str, int]]:
    """``(language, body, line)`` of every fenced block."""
    return [
        (m.group(2), m.group(3), markdown.count("\n", 0, m.start()) + 1) for m in FENCE.finditer(markdown)
    ]


def steps(markdown: str, name: str = "") -> list[Step]:
    out: list[Step] = []
    for lang, body, line in blocks(markdown):
        where = f"{name}:{line}"
        if lang == "python":
            out.append(Step("python", body, None, where=where))
        elif lang == "console":
            lines = body.splitlines()
            if not any(ln.startswith("$ ") for ln in lines):
                if not out or out[-1].kind != "python":
                    raise ValueError(f"{where}: a console block of output follows no python block")
                out[-1].expected = lines
                continue
            i = 0
            while i < len(lines):
                if not lines[i].startswith("$ "):
                    raise ValueError(f"{where}: output before any command: {lines[i]!r}")
                cmd = lines[i][2:]
                while cmd.endswith("\\"):
                    i += 1
                    cmd = cmd[:-1] + " " + lines[i].strip()
                i += 1
                shown = []
                while i < len(lines) and not lines[i].startswith("$ "):
                    shown.append(lines[i])
                    i += 1
                background = cmd.rstrip().endswith("&")
                cmd = cmd.rstrip().rstrip("&").rstrip()
                out.append(Step("command", cmd, shown, background, where))
    return out


# -- comparing what was printed with what the page shows ---------------------------------------------


def _line_pattern(expected: str) -> tuple[re.Pattern, list[str]]:
    """A regex for a shown line (its numbers as groups), and the numbers it shows."""
    parts, numbers, pos = [], [], 0
    text = expected.rstrip()
    for m in re.finditer(r"\.\.\.|" + NUMBER.pattern, text):
        parts.append(re.escape(text[pos : m.start()]))
        if m.group() == "...":
            parts.append(".*?")
        else:
            parts.append(f"({NUMBER.pattern})")
            numbers.append(m.group())
        pos = m.end()
    parts.append(re.escape(text[pos:]))
    body = re.sub(r"(?:\\ )+", lambda m: r"\s+", "".join(parts))  # columns: any run of spaces
    return re.compile(r"^\s*" + body + r"\s*$"), numbers


def _close(shown: str, got: str) -> bool:
    a, b = float(shown), float(got)
    if a == b:
        return True
    # a number shown with few digits stands for its rounding; otherwise within RELATIVE
    digits = len(re.sub(r"[^0-9]", "", shown.split("e")[0].split("E")[0]).lstrip("0")) or 1
    return abs(a - b) <= max(RELATIVE * abs(a), 0.5 * 10 ** (_exponent(a) - digits + 1))


def _exponent(x: float) -> int:
    import math

    return int(math.floor(math.log10(abs(x)))) if x else 0


def line_matches(expected: str, actual: str) -> bool:
    pattern, numbers = _line_pattern(expected)
    m = pattern.match(actual.rstrip())
    return bool(m) and all(_close(s, g) for s, g in zip(numbers, m.groups(), strict=True))


def mismatch(expected: list[str], actual: list[str]) -> str | None:
    """None if ``actual`` is what the page shows; else a message saying where it differs."""

    def match(i: int, j: int) -> bool:
        if i == len(expected):
            return j == len(actual)
        if expected[i].strip() == "...":
            return any(match(i + 1, k) for k in range(j, len(actual) + 1))
        return j < len(actual) and line_matches(expected[i], actual[j]) and match(i + 1, j + 1)

    if match(0, 0):
        return None
    return "the page shows:\n  " + "\n  ".join(expected) + "\nthe command printed:\n  " + "\n  ".join(actual)


# -- running a page ------------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Page:
    """One page's examples, run in ``folder``; :meth:`close` stops what they left running."""

    folder: Path
    ports: dict = field(default_factory=lambda: {k: str(free_port()) for k in DEFAULT_PORTS})
    background: list = field(default_factory=list)

    def ports_in(self, text: str) -> str:
        for default, port in self.ports.items():
            text = re.sub(rf"(?:(?<=[:@])|(?<=--port )){default}\b", port, text)
        return text

    def localize(self, text: str) -> str:
        text = self.ports_in(text)
        text = re.sub(r"(?<![\w/])scripts/", str(ROOT / "scripts") + "/", text)
        if re.match(r"\s*lfa-sim serve\b", text) and "--bind" not in text:
            text += f" --bind tcp://127.0.0.1:{self.ports['5555']}"
        bind = re.search(r"--bind tcp://([^:]+):", text)
        if bind and re.match(r"\s*lfa-sim serve\b", text) and "--data-bind" not in text:
            text += f" --data-bind tcp://{bind.group(1)}:{self.ports['5556']}"  # (the next port may be taken)
        script = re.match(r"\s*python \S*scripts/\w+\.py\b", text) and "--help" not in text
        if (
            (script or re.match(r"\s*lfa-sim ctl\b", text))
            and "--endpoint" not in text
            and "--offline" not in text
        ):
            text += f" --endpoint tcp://127.0.0.1:{self.ports['5555']}"
        return text

    def env(self) -> dict:
        env = dict(os.environ)
        env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
        env["COLUMNS"] = "100"
        return env

    def run(self, step: Step) -> None:
        text = self.localize(step.text)
        if step.kind == "python":
            r = subprocess.run(
                [sys.executable, "-c", text], cwd=self.folder, env=self.env(), capture_output=True, text=True
            )
        elif step.background:
            # its output into a file (a pipe nobody reads would fill and stop it)
            log = open(self.folder / f".background-{len(self.background)}.log", "w+")  # noqa: SIM115
            proc = subprocess.Popen(
                ["bash", "-c", f"exec {text}"],
                cwd=self.folder,
                env=self.env(),
                stdout=log,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
            self.background.append((proc, log))
            self._wait_ready(text, proc, step)
            return
        else:
            r = subprocess.run(
                ["bash", "-c", text], cwd=self.folder, env=self.env(), capture_output=True, text=True
            )
        assert r.returncode == 0, (
            f"{step.where}: `{step.text}` exited with {r.returncode}:\n{r.stdout}{r.stderr}"
        )
        if step.expected is not None:
            problem = mismatch(
                [self.ports_in(x) for x in step.expected],
                r.stdout.rstrip("\n").splitlines() if r.stdout.strip() else [],
            )
            assert problem is None, f"{step.where}: `{step.text}`: {problem}"

    def _wait_ready(self, text: str, proc, step: Step) -> None:
        # a guard against a hang, not a time limit: a cold start compiles the tick loop
        deadline = time.monotonic() + 900
        if "lfa-sim serve" in text and "--server-key" not in text:  # (CurveZMQ: its port, below)
            from lfa_driver import LFA, LFAError

            endpoint = f"tcp://127.0.0.1:{self.ports['5555']}"
            while time.monotonic() < deadline:
                assert proc.poll() is None, f"{step.where}: `{step.text}` ended: {self._log_of(proc)}"
                try:
                    with LFA(endpoint, timeout=2) as lfa:
                        lfa.identify()
                    return
                except LFAError:
                    time.sleep(0.2)
        port = next((p for p in self.ports.values() if f":{p}" in text or f"--port {p}" in text), None)
        while port and time.monotonic() < deadline:
            assert proc.poll() is None, f"{step.where}: `{step.text}` ended: {self._log_of(proc)}"
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", int(port))) == 0:
                    return
            time.sleep(0.2)

    def _log_of(self, proc) -> str:
        log = next(log for p, log in self.background if p is proc)
        log.flush()
        log.seek(0)
        return log.read()[-3000:]

    def close(self) -> None:
        for proc, _ in reversed(self.background):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc, log in self.background:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            log.close()


def run_page(path: Path, folder: Path) -> int:
    """Every example of the page at ``path``, in order; the number of steps run."""
    page = Page(folder)
    todo = steps(path.read_text(), path.relative_to(ROOT).as_posix())
    try:
        for step in todo:
            page.run(step)
    finally:
        page.close()
    return len(todo)


__all__ = ["steps", "mismatch", "line_matches", "run_page", "Page"]
