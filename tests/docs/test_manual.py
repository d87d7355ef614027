"""The manual cannot drift from the code: it builds with warnings as errors, its generated
reference names every command, parameter and scene value, the README keeps to its page and its
numbers are the benchmark files', and the example checker itself tells a right output from a wrong
one."""

import argparse
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from lfa_sim.cli import build_parser
from lfa_sim.config import schema
from lfa_sim.device import COMMANDS, PARAMETERS

from . import examples

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))
import lfa_docs  # noqa: E402

sys.path.insert(0, str(ROOT / "tools"))
import docs_figures  # noqa: E402


class _Text(HTMLParser):
    def __init__(self):
        super().__init__()
        self.parts = []

    def handle_data(self, data):
        self.parts.append(data)


def text_of(html: Path) -> str:
    """A page's text, its whitespace collapsed, as typed (Sphinx's typographic quotes undone, the
    spaces its code highlighting puts around a hyphen taken out)."""
    p = _Text()
    p.feed(html.read_text())
    return typed(" ".join(p.parts))


def typed(text: str) -> str:
    """``text`` as :func:`text_of` reads a page (to compare a string with a page's text)."""
    text = re.sub(r"\s+", " ", text)
    text = text.translate(str.maketrans({"\u2019": "'", "\u2018": "'", "\u201c": '"', "\u201d": '"'}))
    return re.sub(r" ?- ?(?=[\w-])", "-", text)


def subcommands(parser: argparse.ArgumentParser, prefix=()) -> list[tuple[str, ...]]:
    """Every command path of the CLI (``("bench", "work-precision")``, ...), from the parsers."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append((*prefix, name))
                out += subcommands(sub, (*prefix, name))
    return out


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The README's build command, into a folder of the test's own."""
    out = tmp_path_factory.mktemp("manual")
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "-b", "html", "docs", str(out)], cwd=ROOT,
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    return out


def test_the_readme_names_the_build_command_the_test_runs():
    assert "python -m sphinx -W -b html docs docs/_build" in (ROOT / "README.md").read_text()


def test_every_cli_command_is_in_the_reference(built):
    text = text_of(built / "reference" / "cli.html")
    commands = subcommands(build_parser())
    assert len(commands) > 20  # the walk found the bench family and the rest
    for path in commands:
        # its usage line, and every long option of its parser
        assert re.search(r"lfa-sim " + " ".join(map(re.escape, path)) + r" \[-h ?\]", text), path
    parser = build_parser()
    for path in commands:
        p = parser
        for name in path:
            p = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
        for action in p._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt != "--help":
                    assert opt in text, (path, opt)


def test_every_device_parameter_and_command_is_in_the_reference(built):
    text = text_of(built / "reference" / "device.html")
    for name, p in PARAMETERS.items():
        assert re.search(rf"\b{re.escape(name)}\b", text), name
        if p.quantity.units not in ("", "1"):
            assert p.quantity.units in text, (name, p.quantity.units)
    for name in COMMANDS:
        assert name in text, name


def test_every_scene_value_is_in_the_reference_with_its_unit_and_range(built):
    text = text_of(built / "reference" / "scene.html")
    for section in schema.SECTIONS:
        assert f"[{section.name}]" in text or not any(
            v.section == section.name for v in schema.VALUES.values()
        )
    for v in schema.VALUES.values():
        row = re.search(rf"\b{re.escape(v.key)}\b(.{{0,400}})", text, re.S)
        assert row and typed(v.quantity.expected()) in text, v.path
    for name in schema.MODEL:
        assert name in text, name


def test_the_python_api_is_in_the_reference(built):
    text = text_of(built / "reference" / "python.html")
    for name in (
        "LFA",
        "AsyncLFA",
        "LFADevice",
        "regime",
        "settled",
        "simulate",
        "Engine",
        "acquire",
        "approach",
    ):
        assert re.search(rf"\b{name}\b", text), name


def test_every_benchmark_file_has_its_page_and_its_versions(built):
    text = text_of(built / "benchmarks" / "index.html")
    page = (DOCS / "benchmarks" / "index.md").read_text()
    files = sorted(p.stem for p in (DOCS / "benchmarks").glob("*.json"))
    assert set(files) == set(lfa_docs.RENDER), (
        "a benchmark file without a renderer, or a renderer without a file"
    )
    for name in files:
        env = lfa_docs.load(name).get("environment")
        assert env and env.get("cpu") and env.get("numba"), f"{name}.json: the versions and the machine"
        assert f"{{include}} ../_generated/bench-{name}.md" in page, f"{name}: its table is on no page"
    assert text.count("Measured with lfa_sim") == len(files)


def test_the_readme_is_a_page_and_its_numbers_are_the_benchmark_files():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    assert lfa_docs.headline_markdown() in readme, "README's headline table: rerender it from docs/benchmarks"


def test_the_readmes_set_up_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## Set-up \(two commands\)\n+```sh\n(.*?)```", readme, re.S).group(1).splitlines()
    assert len(block) == 2
    install, tests = block
    ci = (ROOT / ".ci" / "run").read_text()
    # CI runs the same two commands (quietly) in the venv it made
    assert install.startswith("python3 -m venv .venv && . .venv/bin/activate && ")
    assert install.split("&& ", 2)[2].replace("pip install ", "pip install --quiet ") in ci
    assert re.search(rf"^{re.escape(tests)}$", ci, re.M)


def test_every_figure_shown_is_made_by_the_figures_command():
    shown = set()
    for page in [ROOT / "README.md", *DOCS.rglob("*.md")]:
        if "_build" in page.parts or "_generated" in page.parts:
            continue
        shown |= {Path(m).name for m in re.findall(r"(?:\]\(|\{image\} )([^)\s]+\.png)", page.read_text())}
    assert shown, "no figure found: the pattern is wrong"
    assert shown <= set(docs_figures.FIGURES), shown - set(docs_figures.FIGURES)
    for name in shown:
        assert (DOCS / "figures" / name).stat().st_size > 10_000, name


# -- the example checker ------------------------------------------------------------------------------


def test_the_checker_passes_the_same_output_and_fails_a_different_one():
    shown = ["steady sliding at F_n = 0.0072 N", "  friction force      0.007953 N", "..."]
    printed = ["steady sliding at F_n = 0.0072 N", "  friction force   0.007953 N", "  more", "lines"]
    assert examples.mismatch(shown, printed) is None
    assert examples.mismatch(
        shown, ["steady sliding at F_n = 0.0072 N", "  friction force 0.0085 N"]
    )  # 7% off
    assert examples.mismatch(shown, ["steady sliding at F_n = 0.0072 N", "  friction coefficient 0.007953 N"])
    assert examples.mismatch(["a 1", "b 2"], ["a 1"])  # a line missing
    assert examples.mismatch(["a 1"], ["a 1", "b 2"])  # a line more, and no "..."


def test_the_checker_reads_numbers_at_their_precision_and_ellipses_as_anything():
    assert examples.line_matches("period 1.1 s", "period 1.14 s")  # shown to 2 digits: its rounding
    assert not examples.line_matches("period 1.1 s", "period 1.2 s")
    assert examples.line_matches("1.198+6.004i, -2.525e+06+0i", "1.198+6.004i, -2.525e+06+0i")
    assert not examples.line_matches("eigenvalues 1.198+6.004i", "eigenvalues -1.198+6.004i")
    assert examples.line_matches("solved in ... (930 steps)", "solved in 2.59 ms (930 steps)")
    assert examples.line_matches("  x ... um  k ... N/m", "  x 1.017 +- 0.0015 um  k 138.4 N/m")
    assert not examples.line_matches("wrote curve.h5", "wrote curve.h5 and more")


def test_the_checker_reads_commands_their_output_and_python_blocks():
    page = """text
```console
$ lfa-sim serve fig6 &
lfa-sim serving
$ lfa-sim sweep fig6 --grid a=1,2 \\
      --out s.nc
4 points
```

```python
print(1)
```

```console
1
```
"""
    s = examples.steps(page)
    assert [(x.kind, x.background) for x in s] == [("command", True), ("command", False), ("python", False)]
    assert s[1].text == "lfa-sim sweep fig6 --grid a=1,2  --out s.nc" and s[1].expected == ["4 points"]
    assert s[2].expected == ["1"]
    p = examples.Page(Path("."))
    local = p.localize("lfa-sim ctl status")
    assert f"--endpoint tcp://127.0.0.1:{p.ports['5555']}" in local
    assert p.ports["10767"] in p.localize('SecopClient("127.0.0.1:10767")')
    assert str(ROOT / "scripts") in p.localize("python scripts/record_trace.py")
